// The Bazhin capture (testdata/bazhin-ellipsoid, see its SOURCE.txt) and its fit, shared by the
// tests that check the capture itself and those that compare a changed capture with it.
// Apart from fit_test_support.hpp because it needs MAGCAL_TESTDATA_DIR, which the benchmarks
// that use that header do not define.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include <Eigen/Dense>

#include "fit_test_support.hpp"
#include "magcal/fit/fit.hpp"

namespace magcal::fit::testing {

// The capture's sample count: a changed file or loader shows up here first.
constexpr std::size_t kBazhinSamples = 347;

// Raw counts, in file order.
inline std::vector<Eigen::Vector3d> bazhin_capture() {
  return load_capture(std::string(MAGCAL_TESTDATA_DIR) + "/bazhin-ellipsoid/mag_out.txt", 0);
}

struct CaptureFit {
  std::vector<Eigen::Vector3d> samples;
  FitOptions options;  // the options `outcome` was fitted with
  FitOutcome outcome;
};

// The capture fitted with the default options in counts (its units: no field is assumed).
inline CaptureFit bazhin_capture_fit() {
  CaptureFit fit;
  fit.samples = bazhin_capture();
  fit.options.units = FitOptions::Units::counts;
  fit.outcome = fit_calibration(fit.samples, fit.options);
  return fit;
}

}  // namespace magcal::fit::testing
