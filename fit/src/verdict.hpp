// The verdict of a fit: what was measured about it (VerdictFacts) and the rules that turn those
// measurements into issues (verdict.cpp, one table mirroring fit/README.md, "Verdict").
#pragma once

#include <optional>

#include "magcal/fit/fit.hpp"

namespace magcal::fit::detail {

// relative_stddev above this is WEAK_DETERMINATION (marginal); the automatic model also calls a
// model "supported" only at or below it.
constexpr double kDeterminationMarginal = 0.01;

// Everything the verdict rules look at, taken from one fitted model.
struct VerdictFacts {
  double coverage = 0;         // share of the equal-area regions hit
  double planarity = 1;        // thinnest / widest spread of the calibrated samples
  double residual = 0;         // verification radius_std / target radius
  int replicate_failures = 0;  // jackknife replicates that gave no ellipsoid
  double relative_stddev = 0;  // FitResult::relative_stddev
  double outlier_share = 0;    // outliers / samples
  double condition_number = 1;
  std::optional<double> field_ut;  // fitted field in microtesla, when the unit says so
  FitOptions::Units units = FitOptions::Units::unknown;  // the fit's, in which messages speak
};

// Microtesla per input unit, or nullopt when the unit is not a field unit (counts, unknown).
std::optional<double> microtesla_per_unit(FitOptions::Units units);

// Replaces result.verdict and result.issues with what the rules say about the facts.
void judge(const VerdictFacts& facts, FitResult& result);

}  // namespace magcal::fit::detail
