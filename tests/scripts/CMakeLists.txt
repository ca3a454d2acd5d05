# scripts/ tests: the shell scripts run as a user runs them, against real sockets.
add_executable(scripts_tests demo_test.cpp)
target_link_libraries(scripts_tests PRIVATE magcal_test_support GTest::gtest_main magcal_warnings)
target_compile_definitions(scripts_tests PRIVATE
  MAGCAL_DEMO_SH="${PROJECT_SOURCE_DIR}/scripts/demo.sh")
gtest_discover_tests(scripts_tests TEST_PREFIX "scripts.")
