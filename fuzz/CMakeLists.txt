# One fuzz target per decoder (fuzz_decoder.cpp with MAGCAL_FUZZ_FORMAT set), one for the ack
# parser (fuzz_ack.cpp, name `ack`) and one for the command parsers, the host's and the bridge
# firmware's (fuzz_command.cpp, name `command`); seed corpus in fuzz/corpus/<name>/.
#  - MAGCAL_FUZZ=ON (clang): libFuzzer programs ${CMAKE_BINARY_DIR}/fuzz/fuzz_<name>, built with
#    -fsanitize=fuzzer,address,undefined over their own instrumented copy of the decoders.
#    Run: build/fuzz/fuzz/fuzz_<name> -max_total_time=45 WORKDIR fuzz/corpus/<name>
#  - MAGCAL_BUILD_TESTS=ON: plain programs fuzz/replay/fuzz_<name>_replay that replay the corpus
#    (the target with replay_main.cpp in place of libFuzzer's main), registered as ctest tests
#    fuzz.replay.<name>.
set(MAGCAL_FUZZ_NAMES binary ascii motioncal automatic)
file(GLOB MAGCAL_PROTOCOL_SOURCES "${CMAKE_CURRENT_SOURCE_DIR}/../protocol/src/*.cpp")
# The bridge's command parser, built for the host beside the protocol's own.
set(MAGCAL_FIRMWARE_PARSER_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../firmware/hmc5883-bridge")

if(MAGCAL_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "MAGCAL_FUZZ needs clang (CC=clang CXX=clang++)")
  endif()
  set(_fuzz_sanitizers -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
  add_library(magcal_protocol_fuzz STATIC ${MAGCAL_PROTOCOL_SOURCES})
  target_include_directories(magcal_protocol_fuzz PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/../protocol/include)
  target_compile_options(magcal_protocol_fuzz PRIVATE -fsanitize=fuzzer-no-link ${_fuzz_sanitizers})
  target_link_libraries(magcal_protocol_fuzz PUBLIC magcal_units PRIVATE magcal_warnings)
  foreach(name IN LISTS MAGCAL_FUZZ_NAMES)
    add_executable(fuzz_${name} fuzz_decoder.cpp)
    target_compile_definitions(fuzz_${name} PRIVATE MAGCAL_FUZZ_FORMAT=${name})
    target_compile_options(fuzz_${name} PRIVATE -fsanitize=fuzzer ${_fuzz_sanitizers})
    target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer ${_fuzz_sanitizers})
    target_link_libraries(fuzz_${name} PRIVATE magcal_protocol_fuzz magcal_warnings)
    set_target_properties(fuzz_${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
  endforeach()
  # The ack parser (command.hpp): its own target, seed corpus fuzz/corpus/ack/.
  add_executable(fuzz_ack fuzz_ack.cpp)
  target_compile_options(fuzz_ack PRIVATE -fsanitize=fuzzer ${_fuzz_sanitizers})
  target_link_options(fuzz_ack PRIVATE -fsanitize=fuzzer ${_fuzz_sanitizers})
  target_link_libraries(fuzz_ack PRIVATE magcal_protocol_fuzz magcal_warnings)
  set_target_properties(fuzz_ack PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
  add_executable(fuzz_command fuzz_command.cpp ${MAGCAL_FIRMWARE_PARSER_DIR}/command_parser.cpp)
  target_include_directories(fuzz_command PRIVATE ${MAGCAL_FIRMWARE_PARSER_DIR})
  target_compile_options(fuzz_command PRIVATE -fsanitize=fuzzer ${_fuzz_sanitizers})
  target_link_options(fuzz_command PRIVATE -fsanitize=fuzzer ${_fuzz_sanitizers})
  target_link_libraries(fuzz_command PRIVATE magcal_protocol_fuzz magcal_warnings)
  set_target_properties(fuzz_command PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
endif()

if(MAGCAL_BUILD_TESTS)
  # The replays also run under qemu-user in CI's arm64 stage: the decoders on every corpus file.
  set_property(DIRECTORY APPEND PROPERTY LABELS arm64)
  foreach(name IN LISTS MAGCAL_FUZZ_NAMES)
    add_executable(fuzz_${name}_replay fuzz_decoder.cpp replay_main.cpp)
    target_compile_definitions(fuzz_${name}_replay PRIVATE MAGCAL_FUZZ_FORMAT=${name})
    target_link_libraries(fuzz_${name}_replay PRIVATE magcal_protocol magcal_warnings)
    set_target_properties(fuzz_${name}_replay PROPERTIES
      RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz/replay)
    add_test(NAME fuzz.replay.${name}
             COMMAND fuzz_${name}_replay ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
  endforeach()
  add_executable(fuzz_ack_replay fuzz_ack.cpp replay_main.cpp)
  target_link_libraries(fuzz_ack_replay PRIVATE magcal_protocol magcal_warnings)
  set_target_properties(fuzz_ack_replay PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz/replay)
  add_test(NAME fuzz.replay.ack COMMAND fuzz_ack_replay ${CMAKE_CURRENT_SOURCE_DIR}/corpus/ack)
  add_executable(fuzz_command_replay fuzz_command.cpp replay_main.cpp
    ${MAGCAL_FIRMWARE_PARSER_DIR}/command_parser.cpp)
  target_include_directories(fuzz_command_replay PRIVATE ${MAGCAL_FIRMWARE_PARSER_DIR})
  target_link_libraries(fuzz_command_replay PRIVATE magcal_protocol magcal_warnings)
  set_target_properties(fuzz_command_replay PROPERTIES
    RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz/replay)
  add_test(NAME fuzz.replay.command
           COMMAND fuzz_command_replay ${CMAKE_CURRENT_SOURCE_DIR}/corpus/command)
endif()
