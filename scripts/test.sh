#!/usr/bin/env bash
# The whole test suite, as CI runs it: installs what it needs, then, in this order,
#   format  - clang-format check of every C/C++ file of ours
#   release - -Werror build with the strict warning set and Debian's build flags (those of the
#             package), every test (the HIL tests included: the bridge firmware built with
#             avr-gcc, run in simavr)
#   systemd - the Debian package (from the release build's objects, through ccache) booted in a
#             Debian 12 container (ctest label systemd; root)
#   asan    - the whole suite again under ASan + UBSan, -fno-sanitize-recover=all
#   fuzz    - each libFuzzer target for MAGCAL_FUZZ_SECONDS (30) on top of its replayed corpus
#   arm64   - cross-build for arm64, the `arm64`-labelled tests under qemu-user, the arm64 .deb
#             built and checked (scripts/arm64-stage.sh)
#   tsan    - the web and daemon tests (the threaded parts) under ThreadSanitizer
# MAGCAL_STAGES="release asan" picks stages (default: all but tsan); they run in the
# order above whatever the order named. Cheap before dear, so that a failure shows early: the
# package and the container cost little once the release build has filled ccache; arm64, the
# dearest uncached (a second whole build, then emulation), comes last, so that its failure hides
# no other stage's result. The two downloads (the container's Debian root, the arm64 sysroot)
# run in the background from the start, beside the compiles, and their stages wait for them.
# Each stage prints its wall time ("== NAME: N s").
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
# tsan only when named: its whole run has not been seen green yet.
stages=${MAGCAL_STAGES:-"format release systemd asan fuzz arm64"}
jobs=${MAGCAL_JOBS:-$(nproc)}
export MAGCAL_WITH_BROWSER=1

has() { [[ " $stages " == *" $1 "* ]]; }
sources() { git ls-files '*.cpp' '*.hpp' '*.h' '*.c' '*.ino' | grep -v '^testdata/'; }

# Every package of every named stage in one apt run, before the background downloads start.
has arm64 && export MAGCAL_WITH_ARM64=1
scripts/install-deps.sh

mkdir -p build/logs
bg_pids=()
# A failed stage ends the run: the downloads still going are stopped with it. Each kill may find
# its job long finished: `|| true`, since under set -e a failed command in the trap would make
# the exit status of a run whose stages all passed 1.
trap 'for pid in "${bg_pids[@]}"; do kill "$pid" 2>/dev/null || true; done' EXIT
background() {  # background NAME COMMAND...: runs it now, output in build/logs/NAME.log
  local name=$1; shift
  "$@" >"build/logs/$name.log" 2>&1 &
  printf -v "bg_$name" %s "$!"
  bg_pids+=("$!")
}
await() {  # await NAME: waits for a background job, its log shown if it failed
  local pid_var="bg_$1" began=$SECONDS
  wait "${!pid_var}" || { cat "build/logs/$1.log" >&2; echo "== $1 (background) failed" >&2; exit 1; }
  echo "== waited $((SECONDS - began)) s for $1 (background)"
}
has systemd && background rootfs tests/systemd/make_rootfs.sh "$root/build/ci/tests/systemd/cache"
has arm64 && background sysroot scripts/arm64-sysroot.sh "$root/build/arm64/sysroot"

stage_began=0
stage() { stage_began=$SECONDS; echo "== $*"; }
stage_done() { echo "== $1: $((SECONDS - stage_began)) s"; }

# ccache for every build: a rerun recompiles only what changed, and the package build (systemd
# stage) reuses the release build's objects. Paths under the tree are hashed relative to each
# build dir, and -Werror is left out of the hash: the release build (with it) comes first, so
# every object the package build (without it) finds there compiled without a warning.
launcher=()
if command -v ccache >/dev/null; then
  launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache)
  export CCACHE_BASEDIR=$root CCACHE_NOHASHDIR=1 CCACHE_IGNOREOPTIONS=-Werror
fi
# The package's build flags (dpkg-buildflags with debian/rules' DEB_BUILD_MAINT_OPTIONS; dh's
# CMake build adds CPPFLAGS to CFLAGS and CXXFLAGS), so that the release stage tests programs
# compiled as the .deb's are and the package build finds them in ccache.
deb_flags() {
  local options
  options=$(sed -n 's/^export DEB_BUILD_MAINT_OPTIONS = //p' debian/rules)
  DEB_BUILD_MAINT_OPTIONS=$options dpkg-buildflags --get "$1"
}
# And its prefix: magcald --help names the doc dir under it.
release_flags=(-DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_INSTALL_PREFIX=/usr
  "-DCMAKE_C_FLAGS=$(deb_flags CFLAGS) $(deb_flags CPPFLAGS)"
  "-DCMAKE_CXX_FLAGS=$(deb_flags CXXFLAGS) $(deb_flags CPPFLAGS)"
  "-DCMAKE_EXE_LINKER_FLAGS=$(deb_flags LDFLAGS)")

if has format; then
  stage "format: clang-format check"
  sources | xargs clang-format --dry-run -Werror
  stage_done format
fi

build() {  # build DIR [cmake args...]; $targets, when set, limits what is built
  local dir=$1; shift
  cmake -S . -B "$dir" -DMAGCAL_WERROR=ON "${launcher[@]}" "$@" >/dev/null
  # shellcheck disable=SC2086  # $targets is a list of names
  cmake --build "$dir" -j "$jobs" ${targets:+--target $targets}
}

if has release; then
  stage "release: -Werror build and every test"
  build build/ci "${release_flags[@]}"
  echo "== release: built in $((SECONDS - stage_began)) s"
  ctest --test-dir build/ci --output-on-failure -j "$jobs" --timeout 600 -LE systemd
  # hil: the build above made the bridge firmware with Debian's avr-gcc (tests/hil) and ctest
  # ran it in simavr (label hil); the default build's flash/RAM, for the log.
  make -s -C firmware OUT="$root/build/ci/firmware/default"
  stage_done release
fi

if has systemd; then
  stage "systemd: the .deb installed and booted under systemd-nspawn"
  # Configured only: the test builds its own .deb (dpkg-buildpackage, its compiles found in
  # ccache after the release stage) and caches the package and the Debian root under
  # build/ci/tests/systemd.
  cmake -S . -B build/ci -DMAGCAL_WERROR=ON "${launcher[@]}" "${release_flags[@]}" >/dev/null
  await rootfs
  ctest --test-dir build/ci --output-on-failure -L systemd
  stage_done systemd
fi

if has asan; then
  stage "asan: the suite under AddressSanitizer + UndefinedBehaviorSanitizer"
  # -g1: the reports need file and line, not variables, and full debug info costs ~40 % of a
  # compile's CPU here (measured on a test file, see tests/CMakeLists.txt).
  build build/asan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DMAGCAL_SANITIZE=ON -DMAGCAL_BUILD_BENCH=OFF \
    "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O2 -g1 -DNDEBUG" "-DCMAKE_C_FLAGS_RELWITHDEBINFO=-O2 -g1 -DNDEBUG"
  ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1 \
    ctest --test-dir build/asan --output-on-failure -j "$jobs" --timeout 900 -LE "no_sanitizer|systemd"
  stage_done asan
fi

if has fuzz; then
  stage "fuzz: each target for ${MAGCAL_FUZZ_SECONDS:-30} s"
  CC=clang CXX=clang++ \
    targets="fuzz_binary fuzz_ascii fuzz_motioncal fuzz_automatic fuzz_ack fuzz_command" \
    build build/fuzz -DCMAKE_BUILD_TYPE=RelWithDebInfo -DMAGCAL_FUZZ=ON -DMAGCAL_BUILD_TESTS=OFF \
    -DMAGCAL_BUILD_BENCH=OFF
  for target in build/fuzz/fuzz/fuzz_*; do
    [[ -x $target ]] || continue
    name=$(basename "$target")
    corpus=$root/fuzz/corpus/${name#fuzz_}
    work=$(mktemp -d)
    "$target" -max_total_time="${MAGCAL_FUZZ_SECONDS:-30}" -print_final_stats=1 "$work" "$corpus" 2>&1 | tail -n 12
    rm -rf "$work"
  done
  stage_done fuzz
fi

if has arm64; then
  stage "arm64: cross-build, the arm64 subset under qemu-user"
  await sysroot
  # The fit figures' native side from the release tree when it was built.
  if has release; then export MAGCAL_ARM64_HOST_BUILD=$root/build/ci; fi
  scripts/arm64-stage.sh build/arm64
  stage_done arm64
fi

if has tsan; then
  stage "tsan: web and daemon tests under ThreadSanitizer"
  # Every test binary of tests/daemon: one not built is a failing <name>_NOT_BUILT test.
  targets="magcal_web_tests daemon_unit_test daemon_e2e_test daemon_units_e2e_test \
    daemon_samples_e2e_test magcald magcal-sim" \
    build build/tsan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DMAGCAL_TSAN=ON -DMAGCAL_BUILD_BENCH=OFF
  for area in web daemon; do
    TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1 \
      ctest --test-dir "build/tsan/tests/$area" --output-on-failure -j "$jobs" --timeout 900 \
      -LE no_sanitizer -E '^daemon_install_layout$'
  done
  stage_done tsan
fi
echo "== all stages passed: $stages ($SECONDS s)"
