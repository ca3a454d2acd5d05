# Google Benchmark of fit_calibration at N = 1e3 ... 1e6 (not run by ctest).
add_executable(bench_fit bench_fit.cpp)
target_include_directories(bench_fit PRIVATE ${PROJECT_SOURCE_DIR}/tests/fit)
target_link_libraries(bench_fit PRIVATE magcal_fit benchmark::benchmark magcal_warnings)
