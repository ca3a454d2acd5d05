# sim/ tests: the simulator through the real decoders, and the real magcal-sim / magcal decode
# binaries (files, a pty read back through a tty, signals).
# Also runs under qemu-user in CI's arm64 stage (scripts/arm64-stage.sh selects label arm64).
set_property(DIRECTORY APPEND PROPERTY LABELS arm64)
add_executable(sim_tests sim_test.cpp sim_command_test.cpp)
target_link_libraries(sim_tests PRIVATE magcal_sim magcal_protocol GTest::gtest_main magcal_warnings)
gtest_discover_tests(sim_tests TEST_PREFIX "sim.")

if(TARGET magcal AND TARGET magcal-sim)
  add_executable(sim_process_tests sim_process_test.cpp)
  target_link_libraries(sim_process_tests PRIVATE magcal_sim magcal_protocol magcal_test_files
    GTest::gtest_main magcal_warnings nlohmann_json::nlohmann_json)
  target_compile_definitions(sim_process_tests PRIVATE
    MAGCAL_SIM_EXE="$<TARGET_FILE:magcal-sim>" MAGCAL_EXE="$<TARGET_FILE:magcal>")
  add_dependencies(sim_process_tests magcal magcal-sim)
  gtest_discover_tests(sim_process_tests TEST_PREFIX "sim.")
endif()
