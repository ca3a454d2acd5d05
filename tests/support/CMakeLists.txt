# magcal_test_support: the harness end-to-end tests share (DaemonProcess, PtyPair, LinkedTty, HTTP
# helpers).
find_package(PkgConfig REQUIRED)
pkg_check_modules(MAGCAL_TEST_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)

# magcal_test_files: files for tests (whole files as strings, gzip, a UTF-8 check, a scratch
# directory, the Markdown docs' names, tables, sections and JSON sketches), for the tests that
# need no daemon.
find_package(ZLIB REQUIRED)
add_library(magcal_test_files STATIC text_files.cpp temp_dir.cpp markdown.cpp)
target_include_directories(magcal_test_files PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(magcal_test_files PRIVATE ZLIB::ZLIB magcal_warnings)

add_library(magcal_test_support STATIC daemon_harness.cpp process_run.cpp linked_tty.cpp)
target_include_directories(magcal_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(magcal_test_support
  PUBLIC magcal_test_files nlohmann_json::nlohmann_json PkgConfig::MAGCAL_TEST_HTTPLIB Threads::Threads
  PRIVATE magcal_warnings util)
target_compile_definitions(magcal_test_support PRIVATE MAGCALD_PATH="$<TARGET_FILE:magcald>")
add_dependencies(magcal_test_support magcald)
