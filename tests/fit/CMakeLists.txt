# Calibration engine tests. fit_test is the fast set; fit_accuracy_test checks the accuracy
# targets at N = 1e5 and the honesty of the reported standard deviations over many seeds.
# Also runs under qemu-user in CI's arm64 stage (scripts/arm64-stage.sh selects label arm64).
set_property(DIRECTORY APPEND PROPERTY LABELS arm64)
add_executable(fit_test
  fit_basics_test.cpp
  fit_recovery_test.cpp
  fit_refusal_test.cpp
  fit_captures_test.cpp
  fit_passes_test.cpp
  fit_prior_test.cpp
  fit_gross_outliers_test.cpp)
target_link_libraries(fit_test PRIVATE magcal_fit GTest::gtest_main magcal_warnings)
target_compile_definitions(fit_test PRIVATE MAGCAL_TESTDATA_DIR="${MAGCAL_TESTDATA_DIR}")
gtest_discover_tests(fit_test DISCOVERY_TIMEOUT 60)

add_executable(fit_accuracy_test fit_accuracy_test.cpp)
target_link_libraries(fit_accuracy_test PRIVATE magcal_fit GTest::gtest_main magcal_warnings)
# ~40 fits at N = 1e5 and ~700 smaller ones: seconds when optimised (CI's sanitizer build is
# optimised too, -O2 with ASan/UBSan).
gtest_discover_tests(fit_accuracy_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600 LABELS slow)

# Not in the arm64 subset (label not_arm64): ~500 fits, 54 of them at N = 1e5, ~4 s natively and
# minutes under qemu-user, through the same arithmetic whose figures the arm64 stage compares with
# amd64's (fit_accuracy_test's [accuracy] and [honesty] lines).
add_executable(fit_model_choice_test fit_model_choice_test.cpp)
target_link_libraries(fit_model_choice_test PRIVATE magcal_fit GTest::gtest_main magcal_warnings)
# One label only: gtest_discover_tests flattens a list-valued property, and a second label would be
# read as a property name.
gtest_discover_tests(fit_model_choice_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600
  LABELS not_arm64)

# The loops' instruction-set versions, internal to magcal_fit: its src/ is included.
add_executable(fit_kernels_test kernels_test.cpp)
target_include_directories(fit_kernels_test PRIVATE ${PROJECT_SOURCE_DIR}/fit/src)
target_link_libraries(fit_kernels_test PRIVATE magcal_fit GTest::gtest_main magcal_warnings)
# Its one-sample-at-a-time references are magcal_fit's inline steps, compiled here: with
# magcal_fit's floating-point flags, or GCC fuses their multiply-adds on arm64 (FMA in the base
# ISA) and they round otherwise than the library's own.
target_compile_options(fit_kernels_test PRIVATE -fno-math-errno -fno-trapping-math
                                                -ffp-contract=off)
gtest_discover_tests(fit_kernels_test DISCOVERY_TIMEOUT 60)
