#!/usr/bin/env bash
# CI's arm64 stage: cross-builds magcal for arm64 (Raspberry Pi OS 64-bit = Debian 12 arm64) and
# runs the tests labelled `arm64` under qemu-user, then builds and checks the arm64 .deb.
#   scripts/arm64-stage.sh [BUILD_DIR]        (default build/arm64)
# The sysroot of :arm64 packages is cached in BUILD_DIR/sysroot (see scripts/arm64-sysroot.sh).
# Which tests run is decided by their label, set in tests/<area>/CMakeLists.txt; the areas left
# out say why next to their tests, and a test of a labelled area kept out is labelled not_arm64.
set -euo pipefail
cd "$(dirname "$0")/.."
build=$(realpath -m "${1:-build/arm64}")
jobs=${MAGCAL_JOBS:-$(nproc)}

MAGCAL_WITH_ARM64=1 scripts/install-deps.sh
scripts/arm64-sysroot.sh "$build/sysroot"
sysroot=$build/sysroot/root

# No benchmarks (not run under emulation) and no libFuzzer targets; everything else is built, so
# the stage also shows the whole project compiles for arm64 with -Werror.
# Through ccache when it is there: a cached stage then recompiles only what changed.
launcher=()
if command -v ccache >/dev/null; then
  launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache)
fi
# -O2 as in RelWithDebInfo but without -g: nobody debugs these binaries, writing the debug info
# is a large part of compiling Eigen, Asio and httplib, and -g never changes the code GCC makes.
# (The tests add line tables, -g1: tests/CMakeLists.txt.)
# Debian's arm64 build flags, as the package's (debian/rules: its hardening options, -g taken
# out) and its prefix (--help names the doc dir under it): the tests run the programs the .deb
# ships, and its build finds these objects in ccache.
rule() { sed -n "s/^export $1 = //p" debian/rules; }
deb_flags() {
  DEB_BUILD_MAINT_OPTIONS=$(rule DEB_BUILD_MAINT_OPTIONS) \
    DEB_CFLAGS_MAINT_STRIP=$(rule DEB_CFLAGS_MAINT_STRIP) \
    DEB_CXXFLAGS_MAINT_STRIP=$(rule DEB_CXXFLAGS_MAINT_STRIP) \
    dpkg-architecture -a arm64 -c dpkg-buildflags --get "$1" 2>/dev/null
}
cmake -S . -B "$build" -DCMAKE_TOOLCHAIN_FILE="$PWD/cmake/aarch64-linux-gnu.cmake" \
  -DMAGCAL_ARM64_SYSROOT="$sysroot" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DMAGCAL_WERROR=ON \
  -DCMAKE_INSTALL_PREFIX=/usr \
  "-DCMAKE_C_FLAGS=$(deb_flags CFLAGS) $(deb_flags CPPFLAGS)" \
  "-DCMAKE_CXX_FLAGS=$(deb_flags CXXFLAGS) $(deb_flags CPPFLAGS)" \
  "-DCMAKE_EXE_LINKER_FLAGS=$(deb_flags LDFLAGS)" \
  "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O2 -DNDEBUG" "-DCMAKE_C_FLAGS_RELWITHDEBINFO=-O2 -DNDEBUG" \
  -DMAGCAL_BUILD_BENCH=OFF -DMAGCAL_FUZZ=OFF "${launcher[@]}" >/dev/null
began=$SECONDS
cmake --build "$build" -j "$jobs"
echo "arm64: cross-build $((SECONDS - began)) s"

# Emulation is ~5-20x slower than native: one test at a time per core, generous timeouts.
began=$SECONDS
scripts/qemu-arm64-run.sh "$sysroot" \
  ctest --test-dir "$build" --output-on-failure -j "$jobs" --timeout 900 -L arm64 -LE not_arm64
echo "arm64: tests under qemu $((SECONDS - began)) s"

# The fit must give the same figures on arm64: the [accuracy] and [honesty] lines that
# fit_accuracy_test printed under qemu (kept in ctest's log) against a native run of the same test.
# The native one comes from MAGCAL_ARM64_HOST_BUILD (CI passes its release tree, already built)
# or from a small native build of its own.
host=${MAGCAL_ARM64_HOST_BUILD:-$build/host}
if [[ ! -f $host/CMakeCache.txt ]]; then
  cmake -S . -B "$host" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DMAGCAL_WERROR=ON \
    -DMAGCAL_BUILD_BENCH=OFF "${launcher[@]}" >/dev/null
fi
cmake --build "$host" -j "$jobs" --target fit_accuracy_test
figures() { grep -ohE '\[(accuracy|honesty)\].*' "$@" | sort; }
figures "$build/Testing/Temporary/LastTest.log" >"$build/fit-figures-arm64.txt"
"$host/tests/fit/fit_accuracy_test" >"$build/fit-figures-amd64.log"
figures "$build/fit-figures-amd64.log" >"$build/fit-figures-amd64.txt"
if [[ ! -s $build/fit-figures-arm64.txt ]]; then
  echo "arm64: fit_accuracy_test printed no figures under qemu" >&2
  exit 1
fi
if ! diff -u "$build/fit-figures-amd64.txt" "$build/fit-figures-arm64.txt"; then
  echo "arm64: the fit's accuracy figures differ from amd64's (above)" >&2
  exit 1
fi
echo "arm64: $(wc -l <"$build/fit-figures-arm64.txt") accuracy/honesty figures identical to amd64's"

# The arm64 .deb, from these objects (ccache), and its checks (scripts/arm64-deb.sh says which).
began=$SECONDS
scripts/arm64-deb.sh "$build"
echo "arm64: the .deb built and checked in $((SECONDS - began)) s"
