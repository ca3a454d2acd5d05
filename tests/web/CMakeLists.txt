# The HTTP layer (web/) over real sockets on a free loopback port.
# Also runs under qemu-user in CI's arm64 stage (scripts/arm64-stage.sh selects label arm64).
set_property(DIRECTORY APPEND PROPERTY LABELS arm64)
add_executable(magcal_web_tests http_server_test.cpp http_abuse_test.cpp http_strict_test.cpp
                                http_bulk_test.cpp http_query_test.cpp http_edges_test.cpp)
target_link_libraries(magcal_web_tests PRIVATE magcal_web magcal_test_files GTest::gtest_main
                                               Threads::Threads magcal_warnings)
target_compile_definitions(magcal_web_tests PRIVATE
  MAGCAL_WEB_STATIC_DIR="${PROJECT_SOURCE_DIR}/web/static"
  MAGCAL_API_MD="${PROJECT_SOURCE_DIR}/web/API.md")
gtest_discover_tests(magcal_web_tests PROPERTIES LABELS "web" TIMEOUT 60)
