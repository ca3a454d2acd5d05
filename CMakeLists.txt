cmake_minimum_required(VERSION 3.20)
project(magcal VERSION 0.1.0 LANGUAGES C CXX)

# The data's way: serial port -> protocol (framer) -> session -> fit -> report (JSON).
# fit/ and protocol/ are libraries with no I/O and no dependency on each other;
# Boost.Asio is used in daemon/ only and cpp-httplib in web/ only.

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "" FORCE)
endif()

option(MAGCAL_WERROR "Treat warnings as errors" OFF)
option(MAGCAL_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(MAGCAL_FUZZ "Build libFuzzer targets (needs clang)" OFF)
option(MAGCAL_BUILD_TESTS "Build the test suite" ON)
option(MAGCAL_BUILD_BENCH "Build the Google Benchmark programs" ON)
# The magcal command as a static PIE where libc.a, libstdc++.a and libz.a are there (the
# sanitizer builds, whose runtimes need the dynamic loader, keep it dynamic): a `magcal fit` of a
# small file spent half its time in the dynamic loader (fit/README.md, "Speed"). A distribution
# package turns it off (debian/rules), so that a zlib or glibc update reaches the program.
option(MAGCAL_STATIC_CLI "Link the magcal command as a static PIE where it can be" ON)

include(GNUInstallDirs)

# The version the programs print and /status reports, defined once: link magcal_version.
add_library(magcal_version INTERFACE)
target_compile_definitions(magcal_version INTERFACE MAGCAL_VERSION="${PROJECT_VERSION}")

# One strict warning set for every target of ours.
add_library(magcal_warnings INTERFACE)
target_compile_options(magcal_warnings INTERFACE
  -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wsign-conversion -Wnon-virtual-dtor
  -Wold-style-cast -Wcast-align -Woverloaded-virtual -Wnull-dereference -Wdouble-promotion
  -Wformat=2 -Wimplicit-fallthrough)
if(MAGCAL_WERROR)
  target_compile_options(magcal_warnings INTERFACE -Werror)
endif()
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  # At -O3 (Release) GCC 12 warns inside the headers of others: of an overlapping memcpy in
  # libstdc++'s std::string when a literal and a string are added (a false positive, GCC bug
  # 105329; three files of ours) and of a null dereference in nlohmann::json's value() (one
  # test). A -Werror Release build stopped on them; -O2 builds (CI's, the package's) keep both.
  target_compile_options(magcal_warnings INTERFACE
    $<$<CONFIG:Release>:-Wno-restrict -Wno-null-dereference>)
endif()
if(MAGCAL_SANITIZE AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  # GCC 12's -Wmaybe-uninitialized misfires inside libstdc++ (std::regex, std::function) once
  # ASan instruments the code; the optimised build without sanitizers keeps the warning.
  target_compile_options(magcal_warnings INTERFACE -Wno-maybe-uninitialized)
endif()

option(MAGCAL_TSAN "Build with ThreadSanitizer (CI builds only the web and daemon tests so)" OFF)
if(MAGCAL_TSAN AND MAGCAL_SANITIZE)
  message(FATAL_ERROR "MAGCAL_TSAN and MAGCAL_SANITIZE cannot be combined (TSan excludes ASan)")
endif()
if(MAGCAL_TSAN)
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer)
  add_link_options(-fsanitize=thread)
endif()

if(MAGCAL_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined -fno-sanitize-recover=all)
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(Threads REQUIRED)

add_subdirectory(units)
add_subdirectory(cli)
add_subdirectory(fit)
add_subdirectory(protocol)
add_subdirectory(report)
add_subdirectory(input)
add_subdirectory(sim)
add_subdirectory(daemon)
add_subdirectory(web)
add_subdirectory(programs)

if(MAGCAL_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()
if(MAGCAL_BUILD_BENCH)
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    add_subdirectory(bench)
  endif()
endif()
# fuzz/ always builds its corpus-replay programs (as tests); the libFuzzer targets need MAGCAL_FUZZ.
add_subdirectory(fuzz)

