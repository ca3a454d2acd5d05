# input/: the sample-file reader, fed text, streams, real files and gzip files.
# Also runs under qemu-user in CI's arm64 stage (scripts/arm64-stage.sh selects label arm64).
set_property(DIRECTORY APPEND PROPERTY LABELS arm64)
add_executable(input_test sample_file_test.cpp line_stream_test.cpp sample_scan_test.cpp)
target_link_libraries(input_test
  PRIVATE magcal_input magcal_test_files GTest::gtest_main Threads::Threads magcal_warnings)
gtest_discover_tests(input_test)
