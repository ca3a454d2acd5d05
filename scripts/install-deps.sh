#!/usr/bin/env bash
# Installs, from Debian's packages, everything magcal needs to build, run and test.
# Idempotent: skips apt when everything is already there.
set -euo pipefail
packages=(
  build-essential cmake pkg-config git
  libboost-dev libboost-system-dev libeigen3-dev nlohmann-json3-dev libcpp-httplib-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  clang clang-format libclang-rt-14-dev
  socat curl procps python3 jq
  gcc-avr avr-libc binutils-avr arduino-core-avr libsimavr-dev libelf-dev
  zlib1g-dev
  debootstrap debhelper help2man man-db ccache
)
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
# would pull a systemd upgrade onto the host along with it.
if ! dpkg-query -W -f='${Status}' systemd-container 2>/dev/null | grep -q "install ok installed"; then
  host_systemd=$(dpkg-query -W -f='${Version}' systemd)
  echo "install-deps: installing systemd-container=$host_systemd" >&2
  apt_install "systemd-container=$host_systemd"
fi
if [[ "${MAGCAL_WITH_BROWSER:-0}" == 1 ]] && ! command -v npm >/dev/null; then
  echo "install-deps: installing npm" >&2
  apt_install npm
fi
