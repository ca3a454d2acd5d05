# scripts/ tests: the shell scripts run as a user runs them, against real sockets.
add_executable(scripts_tests demo_test.cpp)
target_link_libraries(scripts_tests PRIVATE magcal_test_support GTest::gtest_main magcal_warnings)
target_compile_definitions(scripts_tests PRIVATE
  MAGCAL_DEMO_SH="${PROJECT_SOURCE_DIR}/scripts/demo.sh")
gtest_discover_tests(scripts_tests TEST_PREFIX "scripts.")

# debian/man-page.sh (debian/rules' man pages) over the built programs.
add_executable(man_page_test man_page_test.cpp)
target_link_libraries(man_page_test PRIVATE magcal_test_support GTest::gtest_main magcal_warnings)
target_compile_definitions(man_page_test PRIVATE
  MAGCAL_MAN_PAGE_SH="${PROJECT_SOURCE_DIR}/debian/man-page.sh" MAGCAL_PATH="$<TARGET_FILE:magcal>"
  MAGCALD_BIN="$<TARGET_FILE:magcald>" MAGCAL_SIM_PATH="$<TARGET_FILE:magcal-sim>")
add_dependencies(man_page_test magcal magcald magcal-sim)
gtest_discover_tests(man_page_test TEST_PREFIX "scripts.")
