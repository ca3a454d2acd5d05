# Cross build for 64-bit ARM Linux (Raspberry Pi OS 64-bit = Debian 12 arm64) with Debian's cross
# compiler (g++-aarch64-linux-gnu) against a Debian arm64 sysroot:
#   scripts/arm64-sysroot.sh build/arm64/sysroot
#   cmake -S . -B build/arm64 -DCMAKE_TOOLCHAIN_FILE=cmake/aarch64-linux-gnu.cmake \
#         -DMAGCAL_ARM64_SYSROOT=$PWD/build/arm64/sysroot/root
# Programs built here run on this machine through qemu-user (CMAKE_CROSSCOMPILING_EMULATOR, used
# by ctest and by gtest_discover_tests); scripts/arm64-stage.sh runs the arm64 test subset.
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(MAGCAL_ARM64_TRIPLE aarch64-linux-gnu)

set(CMAKE_C_COMPILER ${MAGCAL_ARM64_TRIPLE}-gcc)
set(CMAKE_CXX_COMPILER ${MAGCAL_ARM64_TRIPLE}-g++)

# The sysroot holds the :arm64 -dev packages (headers, libraries, CMake and pkg-config files).
# It is read from the cache, or the environment for try_compile's nested projects.
if(NOT MAGCAL_ARM64_SYSROOT AND DEFINED ENV{MAGCAL_ARM64_SYSROOT})
  set(MAGCAL_ARM64_SYSROOT "$ENV{MAGCAL_ARM64_SYSROOT}")
endif()
if(NOT MAGCAL_ARM64_SYSROOT OR NOT EXISTS "${MAGCAL_ARM64_SYSROOT}/usr/include")
  message(FATAL_ERROR "MAGCAL_ARM64_SYSROOT='${MAGCAL_ARM64_SYSROOT}' is not an arm64 sysroot; "
                      "make one with scripts/arm64-sysroot.sh DIR and pass -DMAGCAL_ARM64_SYSROOT=DIR/root")
endif()
set(ENV{MAGCAL_ARM64_SYSROOT} "${MAGCAL_ARM64_SYSROOT}")
list(APPEND CMAKE_TRY_COMPILE_PLATFORM_VARIABLES MAGCAL_ARM64_SYSROOT)
# Debian's cross g++ keeps its own libc and libstdc++ headers (same versions as the sysroot's)
# first and searches --sysroot's /usr/include/<triple> and /usr/include after them.
set(CMAKE_SYSROOT "${MAGCAL_ARM64_SYSROOT}")
set(CMAKE_FIND_ROOT_PATH "${MAGCAL_ARM64_SYSROOT}")
set(CMAKE_LIBRARY_ARCHITECTURE ${MAGCAL_ARM64_TRIPLE})
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)  # cmake, git, ... are the host's
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)

# The host's pkg-config reads the sysroot's .pc files and prefixes their paths with it.
set(ENV{PKG_CONFIG_LIBDIR}
    "${MAGCAL_ARM64_SYSROOT}/usr/lib/${MAGCAL_ARM64_TRIPLE}/pkgconfig:${MAGCAL_ARM64_SYSROOT}/usr/share/pkgconfig")
set(ENV{PKG_CONFIG_SYSROOT_DIR} "${MAGCAL_ARM64_SYSROOT}")
set(ENV{PKG_CONFIG_PATH} "")

# The shared libraries (cpp-httplib, OpenSSL, ...) come from the sysroot at run time too.
find_program(MAGCAL_QEMU_AARCH64 NAMES qemu-aarch64-static qemu-aarch64 REQUIRED)
set(CMAKE_CROSSCOMPILING_EMULATOR "${MAGCAL_QEMU_AARCH64};-L;${MAGCAL_ARM64_SYSROOT}")
