# Also runs under qemu-user in CI's arm64 stage (scripts/arm64-stage.sh selects label arm64).
set_property(DIRECTORY APPEND PROPERTY LABELS arm64)
add_executable(cli_option_table_test option_table_test.cpp)
target_link_libraries(cli_option_table_test PRIVATE magcal_cli magcal_warnings GTest::gtest_main)
gtest_discover_tests(cli_option_table_test)

# Each program's --help lists the options its table holds, and it accepts each of them as listed.
set(_help_check ${CMAKE_CURRENT_SOURCE_DIR}/help_lists_every_option.sh)
add_test(NAME Cli.MagcalFitHelpListsEveryOption COMMAND sh ${_help_check} $<TARGET_FILE:magcal> fit)
add_test(NAME Cli.MagcalDecodeHelpListsEveryOption
         COMMAND sh ${_help_check} $<TARGET_FILE:magcal> decode)
add_test(NAME Cli.MagcalVerifyHelpListsEveryOption
         COMMAND sh ${_help_check} $<TARGET_FILE:magcal> verify)
add_test(NAME Cli.MagcalVerifyDaemonHelpListsEveryOption
         COMMAND sh ${_help_check} $<TARGET_FILE:magcal> verify --daemon=http://127.0.0.1:1)
add_test(NAME Cli.MagcalRunHelpListsEveryOption COMMAND sh ${_help_check} $<TARGET_FILE:magcal> run)
add_test(NAME Cli.MagcaldHelpListsEveryOption COMMAND sh ${_help_check} $<TARGET_FILE:magcald>)
add_test(NAME Cli.MagcalSimHelpListsEveryOption COMMAND sh ${_help_check} $<TARGET_FILE:magcal-sim>)
