# Rig integration: acceptance limits, verification on a second rotation, and both through the
# real `magcal` and `magcald` binaries (the daemon's built-in simulated bridge).
# Also runs under qemu-user in CI's arm64 stage (scripts/arm64-stage.sh selects label arm64).
set_property(DIRECTORY APPEND PROPERTY LABELS arm64)
add_executable(rig_unit_test acceptance_test.cpp verify_test.cpp)
target_link_libraries(rig_unit_test PRIVATE magcal_report magcal_fit magcal_sim
  GTest::gtest_main magcal_warnings)
gtest_discover_tests(rig_unit_test)

add_executable(rig_e2e_test rig_e2e_test.cpp)
# magcal_sim and magcal_protocol: the tests that play the bridge themselves (sim_bridge.hpp).
target_link_libraries(rig_e2e_test PRIVATE magcal_test_support magcal_sim magcal_protocol
  GTest::gtest_main magcal_warnings)
target_compile_definitions(rig_e2e_test PRIVATE
  MAGCAL_PATH="$<TARGET_FILE:magcal>"
  MAGCAL_SIM_PATH="$<TARGET_FILE:magcal-sim>"
  MAGCAL_DAEMON_README="${PROJECT_SOURCE_DIR}/daemon/README.md"
  MAGCAL_TESTDATA_DIR="${PROJECT_SOURCE_DIR}/testdata")
add_dependencies(rig_e2e_test magcal magcal-sim)
gtest_discover_tests(rig_e2e_test DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 180)

add_executable(rig_device_identity_test device_identity_test.cpp)
target_link_libraries(rig_device_identity_test PRIVATE magcald_core magcal_test_support
  GTest::gtest_main magcal_warnings)
gtest_discover_tests(rig_device_identity_test)

add_executable(rig_fleet_e2e_test rig_fleet_e2e_test.cpp)
target_link_libraries(rig_fleet_e2e_test PRIVATE magcal_test_support GTest::gtest_main
  magcal_warnings)
target_compile_definitions(rig_fleet_e2e_test PRIVATE MAGCAL_PATH="$<TARGET_FILE:magcal>")
add_dependencies(rig_fleet_e2e_test magcal)
gtest_discover_tests(rig_fleet_e2e_test DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 300)

set(magcal_elf -DBIN=$<TARGET_FILE:magcal>
  -DSTATIC=$<BOOL:$<TARGET_PROPERTY:magcal,MAGCAL_STATIC>>)
add_test(NAME Tools.MagcalFitLoadsNoHttpLibrary
  COMMAND ${CMAKE_COMMAND} ${magcal_elf} -DCHECK=no_http_libraries
          -P ${CMAKE_CURRENT_SOURCE_DIR}/check_elf.cmake)
add_test(NAME Tools.MagcalConstructsNoStandardStreams
  COMMAND ${CMAKE_COMMAND} ${magcal_elf} -DCHECK=no_iostream_init
          -P ${CMAKE_CURRENT_SOURCE_DIR}/check_elf.cmake)
add_test(NAME Tools.MagcalIsLinkedAsBuilt
  COMMAND ${CMAKE_COMMAND} ${magcal_elf} -DCHECK=linkage
          -DFIRST=$<TARGET_PROPERTY:magcal,MAGCAL_FIRST_NEEDED>
          -P ${CMAKE_CURRENT_SOURCE_DIR}/check_elf.cmake)
