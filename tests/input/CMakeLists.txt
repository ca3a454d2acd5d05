# input/: the sample-file reader, fed text, streams, real files and gzip files; the token-file
# reader on byte-order marks.
# Also runs under qemu-user in CI's arm64 stage (scripts/arm64-stage.sh selects label arm64).
set_property(DIRECTORY APPEND PROPERTY LABELS arm64)
add_executable(input_test sample_file_test.cpp line_stream_test.cpp sample_scan_test.cpp
  small_file_test.cpp regular_file_test.cpp byte_order_mark_test.cpp)
target_link_libraries(input_test
  PRIVATE magcal_input magcal_test_files GTest::gtest_main Threads::Threads magcal_warnings)
# A permission is only refused to an unprivileged user (CI runs as root): the EACCES cases run
# only as nobody, in their own ctest below. Not under qemu-user (arm64 stage).
set(_unprivileged SmallFile.AnUnreadableFileIsAnErrorWithItsErrno)
string(APPEND _unprivileged ":RegularFile.AnUnreadableFileIsAnErrorWithItsErrno")
gtest_discover_tests(input_test TEST_FILTER -${_unprivileged})
if(NOT CMAKE_CROSSCOMPILING)
  find_program(SETPRIV setpriv REQUIRED)
  add_test(NAME input_small_file_unprivileged
    COMMAND ${SETPRIV} --reuid=65534 --regid=65534 --clear-groups
            $<TARGET_FILE:input_test>
            --gtest_filter=${_unprivileged})
  set_tests_properties(input_small_file_unprivileged PROPERTIES ENVIRONMENT "TMPDIR=/tmp")
endif()
