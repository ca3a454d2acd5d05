# Command-line tools sharing the daemon's libraries.
#   magcal fit     (tools/fit_command.cpp)     offline calibration of a sample file
#   magcal decode  (tools/decode_command.cpp)  decode a bridge capture, like gpsdecode
#   magcal verify  (tools/verify_command.cpp)  a stored calibration judged on new samples
#   magcal run     (tools/run_command.cpp)     the rig client of magcald (cpp-httplib's client)
#   magcal-sim     (tools/magcal_sim.cpp)      play a bridge with a magnetometer inside
add_executable(magcal magcal_main.cpp fit_command.cpp decode_command.cpp verify_command.cpp
  accept_option.cpp run_command.cpp)
find_package(PkgConfig REQUIRED)
pkg_check_modules(MAGCAL_TOOLS_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
target_link_libraries(magcal PRIVATE magcal_report magcal_fit magcal_protocol magcal_warnings
  PkgConfig::MAGCAL_TOOLS_HTTPLIB Threads::Threads)
target_link_libraries(magcal PRIVATE magcal_version)

add_executable(magcal-sim magcal_sim.cpp)
target_link_libraries(magcal-sim PRIVATE magcal_sim magcal_protocol magcal_warnings)
target_link_libraries(magcal-sim PRIVATE magcal_version)

install(TARGETS magcal magcal-sim RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
