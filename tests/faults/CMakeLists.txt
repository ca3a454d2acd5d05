# Fault tests of magcald: the real daemon binary on real ptys and a real state dir,
# driven over real HTTP (tests/support's harness). Each gtest runs as its own ctest test, so in
# its own process (the storage tests unshare a private mount namespace).
set_property(DIRECTORY PROPERTY LABELS faults)  # every test of this directory
# Not in the arm64 subset: these bound the daemon's RSS (under qemu-user that is the emulator's,
# translation cache included) and race device events against the daemon's housekeeping ticks,
# windows that emulation stretches by an unknown factor. So not built there either.
if(CMAKE_CROSSCOMPILING)
  return()
endif()

function(magcal_fault_test target)
  add_executable(${target} ${ARGN})
  target_link_libraries(${target} PRIVATE magcal_test_support magcal_sim magcal_protocol
    GTest::gtest_main Threads::Threads magcal_warnings)
endfunction()

# A few seconds each.
magcal_fault_test(magcal_fault_tests
  device_faults_test.cpp corrupt_state_test.cpp storage_faults_test.cpp
  hostile_state_test.cpp harness_children_test.cpp older_samples_test.cpp
  state_order_test.cpp
  state_files_test.cpp)
gtest_discover_tests(magcal_fault_tests DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 120)
# Steps a daemon's wall clock (state_order_test.cpp): LD_PRELOAD'd into magcald.
add_library(magcal_clock_shim MODULE clock_shim.c)
target_link_libraries(magcal_clock_shim PRIVATE ${CMAKE_DL_LIBS})
add_dependencies(magcal_fault_tests magcal_clock_shim)
target_compile_definitions(magcal_fault_tests PRIVATE
  MAGCAL_CLOCK_SHIM="$<TARGET_FILE:magcal_clock_shim>")
# The child test process HarnessChildren.DieWithAKilledTestProcess kills; not a ctest test.
add_executable(magcal_harness_child harness_child.cpp)
target_link_libraries(magcal_harness_child PRIVATE magcal_test_support magcal_sim
  magcal_protocol GTest::gtest Threads::Threads magcal_warnings)
add_dependencies(magcal_fault_tests magcal_harness_child)
target_compile_definitions(magcal_fault_tests PRIVATE
  MAGCAL_HARNESS_CHILD="$<TARGET_FILE:magcal_harness_child>")
# 100 replugs and 20 kill -9 rounds: 15-60 s each.
magcal_fault_test(magcal_fault_slow_tests replug_test.cpp kill9_test.cpp)
gtest_discover_tests(magcal_fault_slow_tests DISCOVERY_TIMEOUT 30
  PROPERTIES LABELS slow TIMEOUT 300)

# Permission faults: only an unprivileged user gets EACCES, so the whole binary runs as nobody
# (CI runs as root). One ctest test; the gtest filter lists each case in the output.
magcal_fault_test(magcal_unprivileged_tests unprivileged_test.cpp)
find_program(SETPRIV setpriv REQUIRED)
add_test(NAME unprivileged_state_dir
  COMMAND ${SETPRIV} --reuid=65534 --regid=65534 --clear-groups
          $<TARGET_FILE:magcal_unprivileged_tests>)
set_tests_properties(unprivileged_state_dir PROPERTIES TIMEOUT 180 ENVIRONMENT "TMPDIR=/tmp")
