# protocol/ tests: golden byte vectors per format, chunking, hostile input.
add_executable(protocol_tests binary_test.cpp text_test.cpp auto_test.cpp)
target_link_libraries(protocol_tests PRIVATE magcal_protocol GTest::gtest_main magcal_warnings)
gtest_discover_tests(protocol_tests TEST_PREFIX "protocol.")

# Separate binary: alloc_counter.cpp replaces operator new to watch the decoders' memory.
add_executable(protocol_hostile_tests hostile_test.cpp alloc_counter.cpp)
target_link_libraries(protocol_hostile_tests PRIVATE magcal_protocol GTest::gtest_main magcal_warnings)
gtest_discover_tests(protocol_hostile_tests TEST_PREFIX "protocol.")
