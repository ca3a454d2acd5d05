# Command-line tools sharing the daemon's libraries.
#   magcal fit     (programs/fit_command.cpp)     offline calibration of a sample file
#   magcal decode  (programs/decode_command.cpp)  decode a bridge capture, like gpsdecode
#   magcal verify  (programs/verify_command.cpp)  a stored calibration judged on new samples
#   magcal run     (programs/run_command.cpp)     the rig client of magcald (web/'s DaemonClient)
#   magcal-sim     (programs/magcal_sim.cpp)      play a bridge with a magnetometer inside
# `magcal run` and `magcal verify --daemon` run in magcal-client, the only tool linking
# cpp-httplib, through web/'s magcal_web_client (Debian's brings OpenSSL and brotli, whose
# loading every `magcal fit` would pay; programs/client_exec.cpp). It is installed in libexec, magcal finds it there or next to itself.
include(GNUInstallDirs)
set(MAGCAL_CLIENT_DIR "${CMAKE_INSTALL_FULL_LIBEXECDIR}/magcal")
file(RELATIVE_PATH MAGCAL_CLIENT_FROM_BINDIR "${CMAKE_INSTALL_FULL_BINDIR}" "${MAGCAL_CLIENT_DIR}")

# FileSamples (`magcal fit --low-memory`) is a library of its own so that its test can link it.
add_library(magcal_file_samples STATIC file_samples.cpp)
target_include_directories(magcal_file_samples PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(magcal_file_samples PUBLIC magcal_input magcal_fit magcal_cli
  PRIVATE magcal_warnings)

# magcal as a static PIE (MAGCAL_STATIC_CLI): no dynamic loader, no symbol lookups, a dozen
# fewer pages touched; ASLR kept. Tried first: a toolchain without the static libraries, or
# objects not compiled as PIE, leave it dynamic.
set(MAGCAL_CLI_STATIC OFF)
if(MAGCAL_STATIC_CLI AND MAGCAL_ZLIB_ARCHIVE AND NOT MAGCAL_SANITIZE AND NOT MAGCAL_TSAN)
  include(CheckCXXSourceCompiles)
  set(CMAKE_REQUIRED_LINK_OPTIONS -static-pie)
  set(CMAKE_REQUIRED_LIBRARIES ${MAGCAL_ZLIB_ARCHIVE})
  check_cxx_source_compiles([[
    #include <string>
    #include <zlib.h>
    int main() { return std::string(zlibVersion()).empty() ? 1 : 0; }]] MAGCAL_LINKS_STATIC_PIE)
  unset(CMAKE_REQUIRED_LINK_OPTIONS)
  unset(CMAKE_REQUIRED_LIBRARIES)
  if(MAGCAL_LINKS_STATIC_PIE)
    set(MAGCAL_CLI_STATIC ON)
  else()
    message(STATUS "magcal is linked dynamically: no static PIE links here")
  endif()
endif()

# Linked dynamically, libstdc++ first in magcal's DT_NEEDED list. The dynamic loader looks a
# symbol up in the program, then in each library in that order; libstdc++'s start-up binds ~1700
# symbols of its own, and with zlib ahead of it each lookup first went through zlib's hash
# table: 4 % of `magcal --version`'s instructions. (magcald and magcal-client, whose cpp-httplib
# brings OpenSSL, measured 1 % more instructions so, and keep the driver's order.) The
# sanitizers' runtimes must come first themselves, so those builds keep it too.
set(MAGCAL_CXX_RUNTIME_FIRST "")
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND NOT MAGCAL_CLI_STATIC AND NOT MAGCAL_SANITIZE
   AND NOT MAGCAL_TSAN)
  set(MAGCAL_CXX_RUNTIME_FIRST stdc++)
endif()
add_executable(magcal magcal_main.cpp fit_command.cpp decode_command.cpp verify_command.cpp
  verify_options.cpp sample_chip.cpp sample_input.cpp
  accept_option.cpp client_exec.cpp stdin_stream.cpp)
target_link_libraries(magcal PRIVATE ${MAGCAL_CXX_RUNTIME_FIRST} magcal_report magcal_input
  magcal_fit magcal_protocol magcal_file_samples magcal_warnings)
target_link_libraries(magcal PRIVATE magcal_cli)
target_link_libraries(magcal PRIVATE magcal_version)
# What tests/rig's Tools.MagcalIsLinkedAsBuilt holds the link to (empty: no order kept).
if(MAGCAL_CLI_STATIC)
  set_target_properties(magcal PROPERTIES MAGCAL_STATIC ON)
  target_link_options(magcal PRIVATE -static-pie)
elseif(MAGCAL_CXX_RUNTIME_FIRST)
  set_target_properties(magcal PROPERTIES MAGCAL_FIRST_NEEDED libstdc++)
endif()
target_compile_definitions(magcal PRIVATE MAGCAL_CLIENT_FROM_BINDIR="${MAGCAL_CLIENT_FROM_BINDIR}")

add_executable(magcal-client client_main.cpp run_command.cpp verify_daemon_command.cpp
  daemon_client.cpp accept_option.cpp verify_options.cpp)
# magcal_protocol: the --chip row of `magcal verify` (sample_chip.hpp), refused with --daemon.
target_link_libraries(magcal-client PRIVATE magcal_cli magcal_version magcal_input magcal_protocol)
target_link_libraries(magcal-client PRIVATE magcal_report magcal_web_json magcal_web_client
  magcal_warnings Threads::Threads)
# magcal runs it: building magcal builds it too.
add_dependencies(magcal magcal-client)

add_executable(magcal-sim magcal_sim.cpp)
target_link_libraries(magcal-sim PRIVATE magcal_sim magcal_protocol magcal_warnings)
target_link_libraries(magcal-sim PRIVATE magcal_version)
target_link_libraries(magcal-sim PRIVATE magcal_cli)
# magcal_input: the chip line --samples-out writes, as the reader reads it.
target_link_libraries(magcal-sim PRIVATE magcal_input)

install(TARGETS magcal magcal-sim RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS magcal-client RUNTIME DESTINATION "${CMAKE_INSTALL_LIBEXECDIR}/magcal")
