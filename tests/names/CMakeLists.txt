# Also runs under qemu-user in CI's arm64 stage (scripts/arm64-stage.sh selects label arm64).
set_property(DIRECTORY APPEND PROPERTY LABELS arm64)
add_executable(enum_names_test enum_names_test.cpp)
target_link_libraries(enum_names_test PRIVATE magcald_core magcal_report magcal_fit magcal_protocol
  magcal_warnings GTest::gtest_main)
gtest_discover_tests(enum_names_test)

# The docs' lists of refusal codes and result fields against the codes' tables and a result.
add_executable(codes_doc_test codes_doc_test.cpp)
target_link_libraries(codes_doc_test PRIVATE magcal_report magcal_fit magcal_warnings
  nlohmann_json::nlohmann_json GTest::gtest_main)
target_compile_definitions(codes_doc_test PRIVATE
  MAGCAL_FIT_README="${PROJECT_SOURCE_DIR}/fit/README.md" MAGCAL_README="${PROJECT_SOURCE_DIR}/README.md")
gtest_discover_tests(codes_doc_test)
