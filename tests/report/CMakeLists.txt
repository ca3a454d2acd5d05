# report/: the result JSON, the exports, and `magcal fit` as a process.
# Also runs under qemu-user in CI's arm64 stage (scripts/arm64-stage.sh selects label arm64).
set_property(DIRECTORY APPEND PROPERTY LABELS arm64)
add_executable(report_test
  result_json_test.cpp
  exports_test.cpp)
target_link_libraries(report_test PRIVATE magcal_report magcal_test_files GTest::gtest_main
  magcal_warnings)
# The docs that list the export refusal codes, checked against the table.
target_compile_definitions(report_test PRIVATE MAGCAL_API_MD="${PROJECT_SOURCE_DIR}/web/API.md"
  MAGCAL_README_MD="${PROJECT_SOURCE_DIR}/README.md")
gtest_discover_tests(report_test)

# Runs the real `magcal` binary on real files.
add_executable(fit_command_test fit_command_test.cpp)
target_link_libraries(fit_command_test PRIVATE magcal_report magcal_test_files GTest::gtest_main
  nlohmann_json::nlohmann_json magcal_warnings)
target_compile_definitions(fit_command_test PRIVATE
  MAGCAL_TESTDATA_DIR="${PROJECT_SOURCE_DIR}/testdata"
  MAGCAL_PATH="$<TARGET_FILE:magcal>"
  MAGCAL_C_COMPILER="${CMAKE_C_COMPILER}")  # compiles the C export in a test
add_dependencies(fit_command_test magcal)
gtest_discover_tests(fit_command_test)

# FileSamples (programs/file_samples.hpp) against files changed under it.
add_executable(file_samples_test file_samples_test.cpp)
target_link_libraries(file_samples_test
  PRIVATE magcal_file_samples magcal_test_files GTest::gtest_main magcal_warnings)
gtest_discover_tests(file_samples_test)

# The autopilot exports applied the way ArduPilot's and PX4's sources apply them, to raw
# simulator frames decoded by the real decoder.
add_executable(autopilot_pipeline_test autopilot_pipeline_test.cpp)
target_link_libraries(autopilot_pipeline_test
  PRIVATE magcal_report magcal_sim magcal_protocol GTest::gtest_main magcal_warnings)
gtest_discover_tests(autopilot_pipeline_test)
