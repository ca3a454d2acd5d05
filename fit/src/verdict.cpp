// The verdict rules as one table, row for row the table in fit/README.md, "Verdict".
#include "verdict.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>

#include "fit_internal.hpp"

namespace magcal::fit::detail {
namespace {

// Thresholds, with the reasons given in fit/README.md.
constexpr double kCoverageMarginal = 0.50;  // share of the 100 equal-area regions
constexpr double kCoveragePoor = 0.25;
constexpr double kPlanarityPoor = 0.10;  // thinnest / widest spread of calibrated samples
constexpr double kDeterminationPoor = 0.05;
constexpr double kOutliersMarginal = 0.10;  // outlier share
constexpr double kOutliersPoor = 0.25;
constexpr double kConditionMarginal = 3.0;  // ellipsoid axis ratio
// HIGH_RESIDUAL's kResidualMarginal and kResidualPoor (verification radius_std / target radius)
// are in fit.hpp, where verify's default limits read them too.
// Earth's field at the surface (fit.hpp, with its reason).
constexpr double kEarthFieldMinMicrotesla = kEarthFieldMicrotesla.min_ut;
constexpr double kEarthFieldMaxMicrotesla = kEarthFieldMicrotesla.max_ut;
// A threshold a rule does not have (no marginal or no poor level).
constexpr double kNever = std::numeric_limits<double>::max();

// One row: a measure where larger is worse, the levels at which it is marginal and poor
// (strictly above), and the sentence for a person.
struct Rule {
  IssueCode code;
  double (*measure)(const VerdictFacts&);
  double marginal_above;
  double poor_above;
  std::string (*message)(const VerdictFacts&);
};

// A replicate that gave no ellipsoid makes the determination poor whatever the spread.
double determination(const VerdictFacts& f) {
  return f.replicate_failures > 0 ? kNever : f.relative_stddev;
}

// How far outside Earth's range the field is, as a ratio (1 = at the edge); 0 when not known.
double field_excess(const VerdictFacts& f) {
  if (!f.field_ut) return 0;
  return std::max(kEarthFieldMinMicrotesla / *f.field_ut, *f.field_ut / kEarthFieldMaxMicrotesla);
}

// "the fitted field is 0.482 gauss, outside Earth's 0.22-0.67 gauss": the field and Earth's
// range in the fit's unit, the field to 0.1 uT's resolution in it. Only called with field_ut.
std::string field_range_message(const VerdictFacts& f) {
  const double ut_per_unit = microtesla_per_unit(f.units).value_or(1);
  const int decimals = std::max(0, static_cast<int>(std::lround(std::log10(ut_per_unit))) + 1);
  char range[64];
  std::snprintf(range, sizeof range, "%g-%g", kEarthFieldMinMicrotesla / ut_per_unit,
                kEarthFieldMaxMicrotesla / ut_per_unit);
  const std::string unit = magcal::to_string(f.units);
  return "the fitted field is " + fixed(f.field_ut.value_or(0) / ut_per_unit, decimals) + " " +
         unit + ", outside Earth's " + range + " " + unit + ": a wrong unit or a disturbed site";
}

// Smaller is worse for coverage and planarity, so the table holds their negatives.
const std::array<Rule, 7> kRules{{
    {IssueCode::low_coverage, [](const VerdictFacts& f) { return -f.coverage; }, -kCoverageMarginal,
     -kCoveragePoor,
     [](const VerdictFacts& f) {
       return "samples cover " + fixed(100 * f.coverage, 0) +
              " % of the sphere of directions; turn the sensor through more orientations";
     }},
    {IssueCode::near_planar, [](const VerdictFacts& f) { return -f.planarity; }, -kPlanarityPoor,
     -kPlanarityPoor,
     [](const VerdictFacts& f) {
       return "the calibrated samples are nearly flat (thickness " + fixed(f.planarity, 3) +
              " of their width): the sensor was turned about one axis only";
     }},
    {IssueCode::high_residual, [](const VerdictFacts& f) { return f.residual; }, kResidualMarginal,
     kResidualPoor,
     [](const VerdictFacts& f) {
       return "calibrated samples scatter by " + fixed(f.residual, 3) +
              " of the field radius around the sphere: noisy data or a field that changed "
              "during the capture";
     }},
    {IssueCode::weak_determination, determination, kDeterminationMarginal, kDeterminationPoor,
     [](const VerdictFacts& f) {
       if (f.replicate_failures > 0) {
         return std::to_string(f.replicate_failures) +
                " of the jackknife subsets give no ellipsoid: the samples only barely determine "
                "the calibration";
       }
       return "the calibration is uncertain by up to " + fixed(100 * f.relative_stddev, 1) +
              " % of its size (jackknife)";
     }},
    {IssueCode::many_outliers, [](const VerdictFacts& f) { return f.outlier_share; },
     kOutliersMarginal, kOutliersPoor,
     [](const VerdictFacts& f) {
       return fixed(100 * f.outlier_share, 1) +
              " % of the samples lie off the ellipsoid and were left out";
     }},
    {IssueCode::ill_conditioned, [](const VerdictFacts& f) { return f.condition_number; },
     kConditionMarginal, kNever,
     [](const VerdictFacts& f) {
       return "the ellipsoid's axes differ by a factor " + fixed(f.condition_number, 1) +
              ": soft iron this strong is unusual; check for magnetised parts next to the sensor";
     }},
    {IssueCode::field_out_of_range, field_excess, 1.0, kNever, field_range_message},
}};

}  // namespace

std::optional<double> microtesla_per_unit(FitOptions::Units units) {
  // The units table (magcal/units.hpp) has the factors; counts and unknown have none.
  return conversion_factor(units, Unit::microtesla);
}

void judge(const VerdictFacts& facts, FitResult& result) {
  result.verdict = Verdict::good;
  result.issues.clear();
  result.checks.clear();
  for (const Rule& rule : kRules) {
    const double value = rule.measure(facts);
    // The table holds the negatives of smaller-is-worse measures; the check states them as is.
    const bool smaller_is_worse = rule.marginal_above < 0;
    const double sign = smaller_is_worse ? -1.0 : 1.0;
    QualityCheck check{rule.code,    sign * value,     sign * rule.marginal_above,
                       std::nullopt, smaller_is_worse, !(value > rule.marginal_above)};
    if (rule.poor_above != kNever) check.poor = sign * rule.poor_above;
    if (value != kNever && !(rule.code == IssueCode::field_out_of_range && !facts.field_ut))
      result.checks.push_back(check);
    if (!(value > rule.marginal_above)) continue;
    const Verdict severity = value > rule.poor_above ? Verdict::poor : Verdict::marginal;
    if (static_cast<int>(severity) > static_cast<int>(result.verdict)) result.verdict = severity;
    result.issues.push_back({rule.code, rule.message(facts)});
  }
}

}  // namespace magcal::fit::detail
