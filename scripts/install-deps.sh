#!/usr/bin/env bash
# Installs, from Debian's packages, what magcal needs: `install-deps.sh demo` only what builds and
# runs magcald and magcal (scripts/demo.sh), no argument (or `all`) everything the test suite
# needs too (scripts/test.sh), plus the MAGCAL_WITH_* sets below.
# Idempotent: skips apt when everything is already there.
set -euo pipefail
# One list per purpose.
# Building the daemon and the programs.
build=(build-essential cmake pkg-config
  libboost-dev libboost-system-dev libeigen3-dev nlohmann-json3-dev libcpp-httplib-dev zlib1g-dev)
# Talking to magcald: curl over HTTP, python3 for its JSON (the demo, and the tests as well).
run=(curl python3)
# The test suite: GoogleTest and the benchmarks, the format check and the sanitizers' runtime,
# the end-to-end tests' tools, ccache for every CI build.
test=(git libgtest-dev libgmock-dev libbenchmark-dev clang clang-format libclang-rt-14-dev
  socat procps jq ccache)
# tests/hil: the bridge firmware built with avr-gcc and run in simavr.
hil=(gcc-avr avr-libc binutils-avr arduino-core-avr libsimavr-dev libelf-dev)
# The Debian package with its man pages, and tests/systemd's Debian root.
package=(debhelper help2man man-db debootstrap)
set=${1:-all}
case $set in
  demo) packages=("${build[@]}" "${run[@]}") ;;
  all) packages=("${build[@]}" "${run[@]}" "${test[@]}" "${hil[@]}" "${package[@]}") ;;
  *)
    echo "usage: install-deps.sh [demo|all]" >&2
    exit 2
    ;;
esac
# bench/: the whole-process comparisons (hyperfine, the numpy reference script).
if [[ "${MAGCAL_WITH_BENCH:-0}" == 1 ]]; then
  packages+=(hyperfine python3-numpy)
fi
if [[ "${MAGCAL_WITH_BROWSER:-0}" == 1 ]]; then
  packages+=(chromium nodejs)
fi
# The arm64 stage: Debian's cross compiler and qemu-user (the :arm64 libraries go into a sysroot
# under the build dir, scripts/arm64-sysroot.sh, never onto this machine). Not the whole
# crossbuild-essential-arm64: its dpkg-cross would upgrade the host's perl.
if [[ "${MAGCAL_WITH_ARM64:-0}" == 1 ]]; then
  packages+=(g++-aarch64-linux-gnu qemu-user-static)
fi
# Every apt-get goes through here: sudo when not root (apt's lock and dpkg need root).
SUDO=""
[[ $(id -u) -ne 0 ]] && SUDO=sudo
apt_install() {
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "$@" >/dev/null
}
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "install-deps: installing ${missing[*]}" >&2
  $SUDO apt-get update -qq
  apt_install "${missing[@]}"
fi
# systemd-nspawn for tests/systemd, at exactly the host's systemd version: the newer candidate
# would pull a systemd upgrade onto the host along with it. A host behind the archive's point
# release finds that version gone: the rest is installed all the same, and only the systemd
# test, which says systemd-nspawn is missing, cannot run until systemd is upgraded.
if [[ $set == all ]] &&
  ! dpkg-query -W -f='${Status}' systemd-container 2>/dev/null | grep -q "install ok installed"; then
  host_systemd=$(dpkg-query -W -f='${Version}' systemd)
  # (apt-cache show PKG=VERSION succeeds, silent, for a version it does not have.)
  offered=$(apt-cache madison systemd-container | cut -d '|' -f 2 | tr -d ' ')
  if grep -qxF "$host_systemd" <<<"$offered"; then
    echo "install-deps: installing systemd-container=$host_systemd" >&2
    apt_install "systemd-container=$host_systemd"
  else
    echo "install-deps: not installing systemd-container: the archive no longer has the host's" \
      "version $host_systemd, and a newer one would upgrade the host's systemd with it. Only" \
      "the systemd test (tests/systemd) needs it: upgrade systemd first" \
      "($SUDO apt-get install systemd systemd-container), then run this again." >&2
  fi
fi
if [[ "${MAGCAL_WITH_BROWSER:-0}" == 1 ]] && ! command -v npm >/dev/null; then
  echo "install-deps: installing npm" >&2
  apt_install npm
fi
