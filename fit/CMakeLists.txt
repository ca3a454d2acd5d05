# Calibration engine: Eigen only, no I/O (see fit/README.md for the method).
add_library(magcal_fit STATIC
  src/ellipsoid_als.cpp
  src/codes.cpp
  src/fit_calibration.cpp
  src/fit_prior.cpp
  src/inliers.cpp
  src/sphere_coverage.cpp
  src/verdict.cpp
  src/verify_calibration.cpp
  src/kernels.cpp)
target_include_directories(magcal_fit PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
                                      PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
# errno from sqrt/pow is never read; without it the compiler can inline sqrt in the O(N) loops.
# -O3 (after the build type's -O2): a 1e6-line `magcal fit` took ~4 % less CPU in paired runs.
# Floating-point exception flags are never read either; without traps the compiler may compute
# both sides of a select, which lets it vectorise the outlier rounds' residuals (two at a time).
# None of it changes a result: no fast-math. A multiply and an add are never fused into one FMA
# (-ffp-contract=off): aarch64 has FMA in its base ISA and GCC fuses there by default, so the
# vectorised residual loop and the per-sample residual of samples read again rounded apart.
target_compile_options(magcal_fit PRIVATE -fno-math-errno -fno-trapping-math -ffp-contract=off -O3)
target_link_libraries(magcal_fit PUBLIC Eigen3::Eigen magcal_units PRIVATE magcal_warnings)
