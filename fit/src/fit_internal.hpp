// Steps of fit_calibration shared with the prior fit (fit_prior.cpp). Internal to magcal_fit.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "inliers.hpp"
#include "magcal/fit/fit.hpp"
#include "magcal/fit/sample_passes.hpp"
#include "verdict.hpp"

namespace magcal::fit::detail {

// One fitted model with what its verdict was made from.
struct ModelFit {
  FitResult result;
  VerdictFacts facts;
};

// Robust fit, jackknife, verification and verdict of one model (not automatic); nullopt with
// `refusal` set when it cannot be made.
std::optional<ModelFit> fit_single_model(const std::vector<Eigen::Vector3d>& samples, Model model,
                                         const FitOptions& options, FitRefusal& refusal);

// condition_number and relative_stddev of a result whose K, K_stddev, b_stddev and
// field_radius are set.
void shape_of(FitResult& r);

// verification, uncalibrated and coverage of the samples of r.inlier under r.K, r.b; returns
// the planarity (thinnest / widest spread of the calibrated samples), nullopt when the sphere
// fit fails.
std::optional<double> verify(const std::vector<Eigen::Vector3d>& samples, FitResult& r);

// Geometric mean semi-axis of (m - b)^T A (m - b) = 1.
double mean_radius(const Eigen::Matrix3d& A);

// K with K^T K = A * target^2, in the requested form; nullopt if A is not positive definite.
std::optional<Eigen::Matrix3d> k_from_a(const Eigen::Matrix3d& A, Form form, double target);

VerdictFacts facts_of(const FitResult& r, double planarity, int replicate_failures,
                      FitOptions::Units units);

// The input checks of fit_calibration: too few samples, NaN/Inf, a line or a plane; with
// `trim`, the last ones over the samples the robust start keeps (fit/README.md, "Outliers").
std::optional<FitRefusal> check_input(const std::vector<Eigen::Vector3d>& samples, Model model,
                                      bool trim);

// Nested-model test: the largest distance, in the reference's jackknife stddevs, between a
// simpler model's b, K and field_radius and the reference's. `more_K_stddev`: a spread of the
// difference in K that the reference's jackknife does not see (a prior's own error), added to
// its K_stddev in quadrature.
double nested_distance(const FitResult& simpler, const FitResult& reference,
                       const Eigen::Matrix3d& more_K_stddev = Eigen::Matrix3d::Zero());

// The automatic model's nested-test limit (kNestedZ), also used for a prior's shape.
double nested_limit();

// No NaN or Inf anywhere in the result.
bool result_is_finite(const FitResult& r);

// A number with `decimals` digits after the point, for messages.
std::string fixed(double value, int decimals);

// The refusal of a target field (--field) that is not a positive finite number; nullopt when
// it is one or none is given.
std::optional<FitRefusal> check_target_field(const FitOptions& options);

}  // namespace magcal::fit::detail
