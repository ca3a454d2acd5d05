#!/usr/bin/env bash
# build_deb.sh SOURCE_DIR WORK_DIR -> prints the path of magcal's .deb, built with
# dpkg-buildpackage from a copy of the tree. Cached as WORK_DIR/pkg/magcal-<hash>.deb, the hash
# being that of the tree without tests/, scripts/, .ci/ and the *.md documents below the top
# (none goes into the package; the top README.md does, as its doc), so editing a test, a CI
# script or an area's README does not rebuild it. The
# build goes through ccache when it is installed, and then reuses the objects of any build of the
# same sources with the same flags (CI's release stage, see scripts/test.sh).
set -euo pipefail
src=$(cd "${1:?usage: build_deb.sh SOURCE_DIR WORK_DIR}" && pwd)
work=${2:?usage: build_deb.sh SOURCE_DIR WORK_DIR}
mkdir -p "$work"
work=$(cd "$work" && pwd)

package_files() { (cd "$src" && git ls-files --cached --others --exclude-standard -z -- . ':!tests' ':!scripts' ':!.ci' ':!*/*.md'); }
tree_hash=$(cd "$src" && package_files | xargs -0 sha256sum 2>/dev/null | sha256sum | cut -c1-16)
pkg=$work/pkg
deb=$pkg/magcal-$tree_hash.deb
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
(cd "$pkg/magcal" &&
  CMAKE_CXX_COMPILER_LAUNCHER=$launcher CMAKE_C_COMPILER_LAUNCHER=$launcher \
    DEB_BUILD_OPTIONS="parallel=${MAGCAL_JOBS:-2} noautodbgsym" \
    dpkg-buildpackage -b -us -uc >"$pkg/build.log" 2>&1) ||
  { tail -n 40 "$pkg/build.log" >&2; echo "build_deb: dpkg-buildpackage failed (log: $pkg/build.log)" >&2; exit 1; }
built=$(ls "$pkg"/magcal_*.deb)
mv "$built" "$deb"
rm -rf "$pkg/magcal"
echo "$deb"
