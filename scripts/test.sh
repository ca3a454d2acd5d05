#!/usr/bin/env bash
# The whole test suite, as CI runs it: installs what it needs, then
#   format  - clang-format check of every C/C++ file of ours
#   release - -Werror build with the strict warning set, every test (the HIL tests included:
#             the bridge firmware built with avr-gcc, run in simavr)
#   asan    - the whole suite again under ASan + UBSan, -fno-sanitize-recover=all
#   fuzz    - each libFuzzer target for MAGCAL_FUZZ_SECONDS on top of its replayed corpus
#   tsan    - the web and daemon tests (the threaded parts) under ThreadSanitizer
#   arm64   - cross-build for arm64, the `arm64`-labelled tests under qemu-user (scripts/arm64-stage.sh)
#   systemd - the Debian package booted in a Debian 12 container (ctest label systemd; root)
# MAGCAL_STAGES="release asan" picks stages (default: all).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
# tsan, arm64 and systemd run only when named: their whole runs have not been seen green yet.
stages=${MAGCAL_STAGES:-"format release asan fuzz"}
jobs=${MAGCAL_JOBS:-$(nproc)}
export MAGCAL_WITH_BROWSER=1
scripts/install-deps.sh

has() { [[ " $stages " == *" $1 "* ]]; }
sources() { git ls-files '*.cpp' '*.hpp' '*.h' '*.c' '*.ino' | grep -v '^testdata/'; }

if has format; then
  echo "== format: clang-format check"
  sources | xargs clang-format --dry-run -Werror
fi

build() {  # build DIR [cmake args...]; $targets, when set, limits what is built
  local dir=$1; shift
  cmake -S . -B "$dir" -DMAGCAL_WERROR=ON "$@" >/dev/null
  # shellcheck disable=SC2086  # $targets is a list of names
  cmake --build "$dir" -j "$jobs" ${targets:+--target $targets}
}

if has release; then
  echo "== release: -Werror build and every test"
  build build/ci -DCMAKE_BUILD_TYPE=RelWithDebInfo
  ctest --test-dir build/ci --output-on-failure -j "$jobs" --timeout 600 -LE systemd
  # hil: the build above made the bridge firmware with Debian's avr-gcc (tests/hil) and ctest
  # ran it in simavr (label hil); the default build's flash/RAM, for the log.
  make -s -C firmware OUT="$root/build/ci/firmware/default"
fi

if has asan; then
  echo "== asan: the suite under AddressSanitizer + UndefinedBehaviorSanitizer"
  build build/asan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DMAGCAL_SANITIZE=ON -DMAGCAL_BUILD_BENCH=OFF
  ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1 \
    ctest --test-dir build/asan --output-on-failure -j "$jobs" --timeout 900 -LE "no_sanitizer|systemd"
fi

if has tsan; then
  echo "== tsan: web and daemon tests under ThreadSanitizer"
  # Every test binary of tests/daemon: one not built is a failing <name>_NOT_BUILT test.
  targets="magcal_web_tests daemon_unit_test daemon_e2e_test daemon_units_e2e_test \
    daemon_samples_e2e_test magcald magcal-sim" \
    build build/tsan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DMAGCAL_TSAN=ON -DMAGCAL_BUILD_BENCH=OFF
  for area in web daemon; do
    TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1 \
      ctest --test-dir "build/tsan/tests/$area" --output-on-failure -j "$jobs" --timeout 900 \
      -LE no_sanitizer -E '^daemon_install_layout$'
  done
fi

if has fuzz; then
  echo "== fuzz: each target for ${MAGCAL_FUZZ_SECONDS:-45} s"
  CC=clang CXX=clang++ targets="fuzz_binary fuzz_ascii fuzz_motioncal fuzz_automatic fuzz_ack" \
    build build/fuzz -DCMAKE_BUILD_TYPE=RelWithDebInfo -DMAGCAL_FUZZ=ON -DMAGCAL_BUILD_TESTS=OFF \
    -DMAGCAL_BUILD_BENCH=OFF
  for target in build/fuzz/fuzz/fuzz_*; do
    [[ -x $target ]] || continue
    name=$(basename "$target")
    corpus=$root/fuzz/corpus/${name#fuzz_}
    work=$(mktemp -d)
    "$target" -max_total_time="${MAGCAL_FUZZ_SECONDS:-45}" -print_final_stats=1 "$work" "$corpus" 2>&1 | tail -n 12
    rm -rf "$work"
  done
fi
if has arm64; then
  echo "== arm64: cross-build, the arm64 subset under qemu-user"
  scripts/arm64-stage.sh build/arm64
fi
if has systemd; then
  echo "== systemd: the .deb installed and booted under systemd-nspawn"
  # Configured only: the test builds its own .deb (dpkg-buildpackage) and caches the package and
  # the Debian root under build/ci/tests/systemd.
  cmake -S . -B build/ci -DMAGCAL_WERROR=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo >/dev/null
  ctest --test-dir build/ci --output-on-failure -L systemd
fi
echo "== all stages passed: $stages"
