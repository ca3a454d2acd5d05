#!/usr/bin/env bash
# build_deb.sh SOURCE_DIR WORK_DIR [arm64] -> prints the path of magcal's .deb, built with
# dpkg-buildpackage from a copy of the tree. With arm64: cross-built (dpkg-buildpackage -a arm64)
# against the sysroot MAGCAL_ARM64_SYSROOT names (DIR/root of scripts/arm64-sysroot.sh), run
# under scripts/qemu-arm64-run.sh so that help2man can run the arm64 programs.
# Cached as WORK_DIR/pkg/magcal-<hash>.deb (pkg-arm64/magcal-<hash>_arm64.deb), the hash being
# that of the tree without tests/, scripts/, .ci/ and the *.md documents below the top but
# daemon/README.md (the package ships that one as magcald.md, and the top README.md) and the
# documents they link to (daemon/shipped-docs.txt), so editing a test, a CI script or a README
# the package does not ship does not rebuild it. The
# build goes through ccache when it is installed, and then reuses the objects of any build of the
# same sources with the same flags (CI's release stage, see scripts/test.sh).
set -euo pipefail
src=$(cd "${1:?usage: build_deb.sh SOURCE_DIR WORK_DIR}" && pwd)
work=${2:?usage: build_deb.sh SOURCE_DIR WORK_DIR [arm64]}
arch=${3:-}
if [[ -n $arch && ($arch != arm64 || -z ${MAGCAL_ARM64_SYSROOT:-}) ]]; then
  echo "build_deb: only arm64 is cross-built, and it needs MAGCAL_ARM64_SYSROOT" >&2
  exit 1
fi
mkdir -p "$work"
work=$(cd "$work" && pwd)

package_files() {
  (cd "$src" &&
    git ls-files --cached --others --exclude-standard -z -- . ':!tests' ':!scripts' ':!.ci' ':!*/*.md'
    grep -v '^#' daemon/shipped-docs.txt | { mapfile -t shipped
      git ls-files --cached --others --exclude-standard -z -- daemon/README.md "${shipped[@]}"; })
}
# An arm64 package's Depends come from the sysroot: its package list is part of the hash.
tree_hash=$( (cd "$src" && package_files | xargs -0 sha256sum 2>/dev/null
  [[ -z $arch ]] || cat "$MAGCAL_ARM64_SYSROOT/.packages") | sha256sum | cut -c1-16)
pkg=$work/pkg${arch:+-$arch}
deb=$pkg/magcal-$tree_hash${arch:+_$arch}.deb
if [[ -s $deb ]]; then
  echo "$deb"
  exit 0
fi
rm -rf "$pkg"
mkdir -p "$pkg/magcal"
(cd "$src" && package_files |
  while IFS= read -r -d '' f; do [[ -e $f ]] && printf '%s\0' "$f"; done |
  tar --null -T - -cf -) | tar -C "$pkg/magcal" -xf -
echo "build_deb: dpkg-buildpackage (log: $pkg/build.log)" >&2
launcher=$(command -v ccache || true)
if [[ -n $launcher ]]; then
  # debhelper (compat 13) points HOME at a directory inside the copy, which ccache would take
  # for its cache and which is deleted below: name the real cache, so that a rebuild hits it.
  CCACHE_DIR=$(ccache --get-config cache_dir)
  # Any directory holding both trees: paths under it are hashed relative to the build dir, so
  # the copy's objects match the release tree's (same depth, see debian/rules).
  CCACHE_BASEDIR=$(python3 -c 'import os, sys; print(os.path.commonpath(sys.argv[1:]))' "$src" "$pkg")
  # The release stage compiles with -Werror, the package without: an object that built there
  # without a warning is the same object here (CI's builds ignore it in the hash too).
  export CCACHE_DIR CCACHE_BASEDIR CCACHE_NOHASHDIR=1 CCACHE_IGNOREOPTIONS=-Werror
fi
buildpackage=(dpkg-buildpackage -b -us -uc)
if [[ -n $arch ]]; then
  # The arm64 stage compiles in BUILD/ with its sysroot at BUILD/sysroot. The sysroot, mounted at
  # the same place in the package's build dir (in qemu-arm64-run.sh's own mount namespace), gives
  # its compiles the same relative paths (ccache's base dir), so they are the stage's objects. A
  # symlink would not do: CMake would not know the path as the compiler's own and would add
  # -isystem ahead of libstdc++'s headers. Not cleaned first, which would remove the mount point.
  sysroot_dir=$(realpath "$MAGCAL_ARM64_SYSROOT/..")
  sysroot_name=${MAGCAL_ARM64_SYSROOT##*/}
  mkdir -p "$pkg/magcal/build/deb/sysroot"
  # shellcheck disable=SC2016  # expanded by the inner bash
  buildpackage=("$src/scripts/qemu-arm64-run.sh" "$MAGCAL_ARM64_SYSROOT"
    bash -c 'mount --bind "$0" build/deb/sysroot && exec "$@"' "$sysroot_dir"
    dpkg-buildpackage -a "$arch" -d --no-pre-clean -b -us -uc)
  # Its dpkg database names the files where it was made (scripts/arm64-sysroot.sh).
  export MAGCAL_ARM64_SYSROOT_LISTED=$sysroot_dir/$sysroot_name
  export MAGCAL_ARM64_SYSROOT=$pkg/magcal/build/deb/sysroot/$sysroot_name
fi
launcher_env=("CMAKE_CXX_COMPILER_LAUNCHER=$launcher" "CMAKE_C_COMPILER_LAUNCHER=$launcher")
[[ -z $arch ]] || launcher_env=("MAGCAL_COMPILER_LAUNCHER=$launcher")  # debian/rules says why
(cd "$pkg/magcal" &&
  env "${launcher_env[@]}" \
    DEB_BUILD_OPTIONS="parallel=${MAGCAL_JOBS:-2} noautodbgsym" \
    "${buildpackage[@]}" >"$pkg/build.log" 2>&1) ||
  { tail -n 40 "$pkg/build.log" >&2; echo "build_deb: dpkg-buildpackage failed (log: $pkg/build.log)" >&2; exit 1; }
built=$(ls "$pkg"/magcal_*.deb)
mv "$built" "$deb"
# Fails (and so keeps everything) if the sysroot were still mounted there.
[[ -z $arch ]] || rmdir "$pkg/magcal/build/deb/sysroot"
rm -rf "$pkg/magcal"
echo "$deb"
