#!/usr/bin/env bash
# Lays out an arm64 Debian sysroot for the cross build, without touching the host's packages:
#   scripts/arm64-sysroot.sh DIR
# A private apt (its own state, cache and an empty dpkg status, the host's sources and keys)
# resolves the arm64 packages below with their dependencies, downloads them into DIR/debs and
# unpacks them with dpkg-deb -x into DIR/root. cmake/aarch64-linux-gnu.cmake compiles against
# DIR/root and qemu-aarch64-static runs the tests with it as library root (-L DIR/root).
# It also gets a dpkg database of its own, DIR/root/var/lib/dpkg (scripts/arm64-deb.sh gives it
# to dpkg-shlibdeps with --admindir, so the arm64 .deb's Depends come from these packages).
# The result is cached: DIR/root/.packages holds the list it was made from (and the layout), and
# a second run with the same list does nothing. Needs network only on the first run.
set -euo pipefail
dir=$(realpath -m "${1:?usage: arm64-sysroot.sh DIR}")

# The :arm64 twins of scripts/install-deps.sh's libraries, plus the C/C++ runtime the tests load
# under qemu. Eigen, nlohmann-json and Boost's headers are the same on every architecture, but
# come from here too, so the sysroot alone is what the build sees. No simavr: tests/hil is not
# built for arm64 (tests/hil/CMakeLists.txt says why).
packages=(
  libc6 libstdc++6 libc6-dev libstdc++-12-dev
  libboost-dev libboost-system-dev libeigen3-dev nlohmann-json3-dev libcpp-httplib-dev
  libgtest-dev libgmock-dev
  zlib1g-dev
)
stamp="$dir/root/.packages"
# The database names files by their path on this machine (below), so the stamp names the
# directory too: a moved sysroot is made again.
want=$(printf '%s\n' "${packages[@]}" "dpkg database for $dir/root")
if [[ -f $stamp && "$(cat "$stamp")" == "$want" ]]; then
  echo "arm64-sysroot: $dir/root is up to date" >&2
  exit 0
fi

apt_dir="$dir/apt"
# The debs too: every .deb left in DIR/debs is unpacked below, and one from an older list
# (libsimavr-dev once) must not come back.
rm -rf "$apt_dir" "$dir/root" "$dir/debs"
mkdir -p "$apt_dir"/{state/lists/partial,cache/archives/partial,etc/apt.conf.d,etc/preferences.d} \
  "$dir/debs" "$dir/root"
: >"$apt_dir/state/status"
# The host's sources (the same Debian 12 mirror the amd64 packages come from) and keys.
mkdir -p "$apt_dir/etc/sources.list.d"
[[ -f /etc/apt/sources.list ]] && cp /etc/apt/sources.list "$apt_dir/etc/"
for f in /etc/apt/sources.list.d/*.list /etc/apt/sources.list.d/*.sources; do
  [[ -f $f ]] && cp "$f" "$apt_dir/etc/sources.list.d/"
done
cat >"$apt_dir/etc/apt.conf" <<EOF
APT::Architecture "arm64";
APT::Architectures { "arm64"; };
APT::Install-Recommends "false";
APT::Get::Download-Only "true";
Dir::State "$apt_dir/state";
Dir::State::status "$apt_dir/state/status";
Dir::Cache "$apt_dir/cache";
Dir::Cache::archives "$dir/debs";
Dir::Etc "$apt_dir/etc";
Dir::Etc::TrustedParts "/etc/apt/trusted.gpg.d";
Dir::Etc::Trusted "/etc/apt/trusted.gpg";
Debug::NoLocking "true";
EOF
export APT_CONFIG="$apt_dir/etc/apt.conf"
echo "arm64-sysroot: resolving ${packages[*]}" >&2
apt-get update -qq
# With an empty status every dependency is "missing", so this downloads the whole closure.
apt-get install -y -qq "${packages[@]}" >/dev/null

# usrmerge layout, as on a Debian 12 / Raspberry Pi OS system: /lib is /usr/lib.
mkdir -p "$dir/root/usr/lib" "$dir/root/usr/bin" "$dir/root/usr/sbin"
ln -s usr/lib "$dir/root/lib"
ln -s usr/bin "$dir/root/bin"
ln -s usr/sbin "$dir/root/sbin"
# The dpkg database, as dpkg would have written it had it installed these packages into
# DIR/root: status from each package's control file, info/ from its control archive (shlibs,
# symbols, md5sums...) and its file list. dpkg-shlibdeps looks up the library it finds with
# dpkg-query --search, which compares whole paths: it finds them under DIR/root on this machine,
# so each .list names its files with that prefix. Like a usrmerged Debian 12's database, the
# lists keep each package's own path (./lib/... for libc6); /lib is the link made above.
admin=$dir/root/var/lib/dpkg
mkdir -p "$admin"/{info,updates,triggers}
echo 1 >"$admin/info/format"  # the multiarch layout: pkg:arch.list for Multi-Arch: same
: >"$admin/status"
: >"$admin/available"
echo arm64 >"$admin/arch"
ctrl=$(mktemp -d)
for deb in "$dir"/debs/*.deb; do
  # --keep-directory-symlink: a package's ./lib/ must go through the usrmerge link above.
  dpkg-deb --fsys-tarfile "$deb" | tar -x -C "$dir/root" --keep-directory-symlink
  pkg=$(dpkg-deb -f "$deb" Package)
  # dpkg names a Multi-Arch: same package's files pkg:arch.*, any other's pkg.*.
  info=$pkg
  [[ $(dpkg-deb -f "$deb" Multi-Arch) == same ]] && info=$pkg:$(dpkg-deb -f "$deb" Architecture)
  dpkg-deb -f "$deb" | sed '1a Status: install ok installed' >>"$admin/status"
  echo >>"$admin/status"
  rm -rf "${ctrl:?}"/*
  dpkg-deb --control "$deb" "$ctrl"
  for f in "$ctrl"/*; do
    [[ ${f##*/} == control ]] || cp "$f" "$admin/info/$info.${f##*/}"
  done
  # ./usr/lib/x/ -> DIR/root/usr/lib/x; the package's "./" itself is no file of its own here.
  dpkg-deb --fsys-tarfile "$deb" | tar -t | sed -n -e 's|/$||' -e "s|^\./|$dir/root/|p" \
    >"$admin/info/$info.list"
done
rm -rf "$ctrl"
# Absolute symlinks (e.g. libfoo.so -> /lib/aarch64-linux-gnu/libfoo.so.1) would point into
# the host; make them relative to the sysroot.
find "$dir/root" -type l -lname '/*' -print0 | while IFS= read -r -d '' link; do
  target=$(readlink "$link")
  ln -sfn "$(realpath -m --relative-to="$(dirname "$link")" "$dir/root$target")" "$link"
done
printf '%s\n' "$want" >"$stamp"
echo "arm64-sysroot: $(ls "$dir"/debs/*.deb | wc -l) packages unpacked into $dir/root" >&2
