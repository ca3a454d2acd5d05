# Google Benchmark of fit_calibration at N = 1e3 ... 1e6 (not run by ctest).
add_executable(bench_fit bench_fit.cpp)
target_include_directories(bench_fit PRIVATE ${PROJECT_SOURCE_DIR}/tests/fit)
target_link_libraries(bench_fit PRIVATE magcal_fit benchmark::benchmark magcal_warnings)

# The plain C peer of bench/fit/paired.sh, which builds it again with the system's `cc -O2` as
# its user would; built here too so that CI compiles it with warnings and it cannot rot.
add_executable(plain_lsq plain_lsq.c)
target_compile_options(plain_lsq PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
  $<$<BOOL:${MAGCAL_WERROR}>:-Werror>)
target_link_libraries(plain_lsq PRIVATE m)
set_target_properties(plain_lsq PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
