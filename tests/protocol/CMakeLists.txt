# protocol/ tests: golden byte vectors per format, chunking, hostile input.
# Also runs under qemu-user in CI's arm64 stage (scripts/arm64-stage.sh selects label arm64).
set_property(DIRECTORY APPEND PROPERTY LABELS arm64)
add_executable(protocol_tests binary_test.cpp text_test.cpp auto_test.cpp command_test.cpp)
target_link_libraries(protocol_tests PRIVATE magcal_protocol GTest::gtest_main magcal_warnings)
gtest_discover_tests(protocol_tests TEST_PREFIX "protocol.")

# Separate binary: alloc_counter.cpp replaces operator new to watch the decoders' memory.
add_executable(protocol_hostile_tests hostile_test.cpp alloc_counter.cpp)
target_link_libraries(protocol_hostile_tests PRIVATE magcal_protocol GTest::gtest_main magcal_warnings)
gtest_discover_tests(protocol_hostile_tests TEST_PREFIX "protocol.")

# frame.h compiled as plain C99 (the firmware's view of it), strict C warnings.
add_executable(protocol_frame_c_test frame_c_test.c)
target_include_directories(protocol_frame_c_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../../protocol/include)
set_target_properties(protocol_frame_c_test PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
target_compile_options(protocol_frame_c_test PRIVATE -Wall -Wextra -Wpedantic -Wconversion -Wsign-conversion
  $<$<BOOL:${MAGCAL_WERROR}>:-Werror>)
add_test(NAME protocol.frame_h_as_c99 COMMAND protocol_frame_c_test)
