# Also runs under qemu-user in CI's arm64 stage (scripts/arm64-stage.sh selects label arm64).
set_property(DIRECTORY APPEND PROPERTY LABELS arm64)
add_executable(enum_names_test enum_names_test.cpp)
target_link_libraries(enum_names_test PRIVATE magcald_core magcal_report magcal_fit magcal_protocol
  magcal_warnings GTest::gtest_main)
gtest_discover_tests(enum_names_test)
