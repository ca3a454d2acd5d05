# firmware/ tests on the host: the bridge's parts that do no I/O (its command parser), compiled
# for the host from the sketch's own sources and held against the host's protocol/ twin. What
# needs the AVR (timing, the UART, I2C) is in tests/hil.
set_property(DIRECTORY APPEND PROPERTY LABELS arm64)
add_executable(firmware_tests command_parser_test.cpp
  ${PROJECT_SOURCE_DIR}/firmware/hmc5883-bridge/command_parser.cpp)
target_include_directories(firmware_tests PRIVATE ${PROJECT_SOURCE_DIR}/firmware/hmc5883-bridge)
target_link_libraries(firmware_tests PRIVATE magcal_protocol GTest::gtest_main magcal_warnings)
gtest_discover_tests(firmware_tests TEST_PREFIX "firmware.")
