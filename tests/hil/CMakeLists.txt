# Hardware in the loop without hardware: the bridge firmware, built with Debian's AVR toolchain
# (firmware/Makefile), runs on a simulated ATmega328P (simavr) against datasheet models of the
# HMC5883L and QMC5883L, and the real magcald reads its UART through a pty.
set_property(DIRECTORY PROPERTY LABELS hil)
# Not in the arm64 subset: what these check (the AVR firmware, the chip models) is the same on
# every host, and an AVR simulated by simavr under qemu-user, two emulators deep, is the
# slowest way to run it. So not built there either.
if(CMAKE_CROSSCOMPILING)
  return()
endif()

find_package(PkgConfig REQUIRED)
pkg_check_modules(SIMAVR REQUIRED IMPORTED_TARGET simavr)
find_program(MAGCAL_AVR_GXX avr-g++ REQUIRED)
find_program(MAGCAL_MAKE NAMES make gmake REQUIRED)

# One firmware per pair of rates (the rate is a build setting of the sketch):
# HMC5883L Hz - QMC5883L Hz.
set(_variants 15-10 75-50 160-100 160-200)
file(GLOB _firmware_sources CONFIGURE_DEPENDS
  "${PROJECT_SOURCE_DIR}/firmware/hmc5883-bridge/*"
  "${PROJECT_SOURCE_DIR}/firmware/Makefile")
set(_elfs)
foreach(variant IN LISTS _variants)
  string(REPLACE "-" ";" _rates "${variant}")
  list(GET _rates 0 _hmc)
  list(GET _rates 1 _qmc)
  set(_out "${CMAKE_CURRENT_BINARY_DIR}/firmware/${_hmc}hz-${_qmc}hz")
  add_custom_command(
    OUTPUT "${_out}/hmc5883-bridge.elf"
    COMMAND "${MAGCAL_MAKE}" -s -C "${PROJECT_SOURCE_DIR}/firmware" "OUT=${_out}"
            "HMC_RATE_HZ=${_hmc}" "QMC_ODR_HZ=${_qmc}"
    DEPENDS ${_firmware_sources} "${PROJECT_SOURCE_DIR}/protocol/include/magcal/protocol/frame.h"
    COMMENT "bridge firmware, HMC5883L ${_hmc} Hz / QMC5883L ${_qmc} Hz (avr-g++)"
    VERBATIM)
  list(APPEND _elfs "${_out}/hmc5883-bridge.elf")
endforeach()
add_custom_target(hil_firmware ALL DEPENDS ${_elfs})

add_library(magcal_hil_rig STATIC avr_rig.cpp chip_model.cpp field.cpp hmc5883l_model.cpp
  qmc5883l_model.cpp)
target_link_libraries(magcal_hil_rig PUBLIC PkgConfig::SIMAVR PRIVATE magcal_warnings)

add_executable(magcal_hil_tests hil_test.cpp command_hil_test.cpp)
target_link_libraries(magcal_hil_tests PRIVATE magcal_hil_rig magcal_test_support magcal_protocol
  GTest::gtest_main Threads::Threads magcal_warnings)
target_compile_definitions(magcal_hil_tests PRIVATE
  MAGCAL_HIL_FIRMWARE_DIR="${CMAKE_CURRENT_BINARY_DIR}/firmware"
  MAGCAL_PATH="$<TARGET_FILE:magcal>")
add_dependencies(magcal_hil_tests hil_firmware magcal)
# The suppression names libsimavr only: a leak of ours in the rig or the models still fails.
gtest_discover_tests(magcal_hil_tests TEST_PREFIX "hil." DISCOVERY_TIMEOUT 30
  PROPERTIES TIMEOUT 300 ENVIRONMENT "LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan.supp")
