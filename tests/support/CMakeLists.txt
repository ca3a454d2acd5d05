# magcal_test_support: the harness end-to-end tests share (DaemonProcess, PtyPair, HTTP helpers).
find_package(PkgConfig REQUIRED)
pkg_check_modules(MAGCAL_TEST_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)

add_library(magcal_test_support STATIC daemon_harness.cpp process_run.cpp text_files.cpp)
target_include_directories(magcal_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(magcal_test_support
  PUBLIC nlohmann_json::nlohmann_json PkgConfig::MAGCAL_TEST_HTTPLIB Threads::Threads
  PRIVATE magcal_warnings util)
target_compile_definitions(magcal_test_support PRIVATE MAGCALD_PATH="$<TARGET_FILE:magcald>")
add_dependencies(magcal_test_support magcald)
