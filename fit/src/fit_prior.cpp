// fit_with_prior: b and the field scale under an earlier calibration's K (fit/README.md,
// "Prior"). The samples are mapped by the prior's K onto what should be a sphere; the sphere's
// centre and radius are fitted with the offset model's machinery (robust loop, jackknife), and
// mapped back. The prior's own stddev is carried into b by its sensitivity.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <optional>
#include <string>
#include <utility>

#include <Eigen/Dense>

#include "fit_internal.hpp"
#include "magcal/fit/fit.hpp"
#include "magcal/fit/verify.hpp"
#include "sphere_internal.hpp"
#include "verdict.hpp"

namespace magcal::fit {
namespace {

// The samples mapped by the prior need at most this much more noise than the earlier fit had
// (in input units) before the prior is called stale: the same sensor in the same place keeps its
// noise, a changed soft iron shows up as misfit far above it (1.5: noise estimates of small
// caps scatter by ~10-20 %).
constexpr double kPriorNoiseRatio = 1.5;

bool is_upper_triangular(const Eigen::Matrix3d& K) {
  return K(1, 0) == 0 && K(2, 0) == 0 && K(2, 1) == 0;
}

bool is_diagonal(const Eigen::Matrix3d& K) {
  return K(0, 1) == 0 && K(0, 2) == 0 && K(1, 0) == 0 && K(1, 2) == 0 && K(2, 0) == 0 &&
         K(2, 1) == 0;
}

bool is_symmetric(const Eigen::Matrix3d& K) {
  return (K - K.transpose()).cwiseAbs().maxCoeff() <= 1e-9 * K.cwiseAbs().maxCoeff();
}

std::optional<FitRefusal> check_prior(const Prior& prior) {
  const auto invalid = [](std::string why) {
    return FitRefusal{RefusalCode::invalid_option, "the prior " + std::move(why)};
  };
  if (!prior.K.allFinite() || !prior.K_stddev.allFinite() || !std::isfinite(prior.target_field) ||
      !std::isfinite(prior.noise_sigma)) {
    return invalid("holds a number that is not finite");
  }
  if (!(prior.target_field > 0)) return invalid("has a target field that is not positive");
  if ((prior.K_stddev.array() < 0).any() || prior.noise_sigma < 0) {
    return invalid("has a negative stddev");
  }
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(prior.K);
  const Eigen::Vector3d singular = svd.singularValues();
  if (!(singular(2) > 1e-12 * singular(0)) || !(singular(0) > 0)) {
    return invalid("K is singular");
  }
  return std::nullopt;
}

// Linear least-squares sphere centre of L m over the inliers, mapped back to input units:
// the quantity whose sensitivity to the prior's K is taken (the same estimator on both sides of
// a difference, so only the K perturbation shows).
std::optional<Eigen::Vector3d> centre_under(const SamplePasses& samples,
                                            const detail::Inliers& inlier,
                                            const Eigen::Matrix3d& L) {
  const auto sphere = detail::fit_sphere_of(samples, inlier, L, Eigen::Vector3d::Zero());
  if (!sphere) return std::nullopt;
  return L.inverse() * sphere->sphere.center;
}

// Stddev of b caused by the prior's K stddev: b's change when each independent entry of K moves
// by its stddev, added in quadrature (entries taken as independent).
Eigen::Vector3d prior_b_stddev(const std::vector<Eigen::Vector3d>& held,
                               const std::vector<bool>& mask, const Prior& prior) {
  const SampleVector samples(held);
  const detail::Inliers inlier = detail::Inliers::of_mask(mask);
  const Eigen::Matrix3d L = prior.K / prior.target_field;
  const auto base = centre_under(samples, inlier, L);
  Eigen::Vector3d variance = Eigen::Vector3d::Zero();
  if (!base) return variance;
  const bool symmetric = is_symmetric(prior.K);
  for (int row = 0; row < 3; ++row) {
    for (int col = symmetric ? row : 0; col < 3; ++col) {
      const double step = prior.K_stddev(row, col);
      if (!(step > 0)) continue;
      Eigen::Matrix3d K = prior.K;
      K(row, col) += step;
      if (symmetric) K(col, row) = K(row, col);
      const auto moved = centre_under(samples, inlier, K / prior.target_field);
      if (moved) variance += (*moved - *base).cwiseAbs2();
    }
  }
  return variance.cwiseSqrt();
}

// The offset model's options for the sphere in the prior's mapped coordinates: no target field
// and no units (the mapped samples are in the prior's calibrated units, 1 = unchanged).
FitOptions sphere_options_of(const FitOptions& options) {
  FitOptions sphere_options = options;
  sphere_options.field.reset();
  sphere_options.units = FitOptions::Units::unknown;
  sphere_options.form = Form::symmetric;
  return sphere_options;
}

// The calibration the sphere `y` fitted to L m means in input units: the prior's K scaled by
// the sphere's radius, b mapped back. Stddevs, verification and verdict are not set.
FitResult result_from_sphere(const FitResult& y, const Prior& prior, double target,
                             std::size_t samples_total) {
  const double scale = y.field_radius;  // s, in the prior's calibrated units (1 = unchanged)
  const Eigen::Matrix3d L = prior.K / prior.target_field;
  FitResult r;
  // K is the prior's scaled, so it keeps the prior's shape: diagonal stays diagonal.
  r.model = is_diagonal(prior.K) ? Model::diagonal : Model::full;
  r.form = is_upper_triangular(prior.K) && !is_symmetric(prior.K) ? Form::upper : Form::symmetric;
  r.K = prior.K * (target / (prior.target_field * scale));
  r.b = L.inverse() * y.b;
  r.target_field = target;
  r.inlier = y.inlier;
  r.samples_total = samples_total;
  r.samples_used = y.samples_used;
  r.outliers = y.outliers;
  r.jackknife_groups = y.jackknife_groups;
  const Eigen::Matrix3d A = r.K.transpose() * r.K / (target * target);
  r.field_radius = std::pow(A.determinant(), -1.0 / 6.0);
  // One unit of y is field_radius / scale input units (the mean semi-axis).
  const double input_per_y = r.field_radius / scale;
  r.noise_sigma = y.noise_sigma * input_per_y;
  return r;
}

// Stddevs: the sphere fit's jackknife mapped back (entries taken as independent), and the
// prior's own, in quadrature.
void prior_stddevs(const FitResult& y, const std::vector<Eigen::Vector3d>& samples,
                   const Prior& prior, FitResult& r) {
  const double scale = y.field_radius;
  const double target = r.target_field;
  const Eigen::Matrix3d L_inverse = (prior.K / prior.target_field).inverse();
  const Eigen::Vector3d data_b = (L_inverse.cwiseAbs2() * y.b_stddev.cwiseAbs2()).cwiseSqrt();
  const Eigen::Vector3d from_prior = prior_b_stddev(samples, r.inlier, prior);
  r.b_stddev = (data_b.cwiseAbs2() + from_prior.cwiseAbs2()).cwiseSqrt();
  const double scale_share = y.field_radius_stddev / scale;
  const double k_factor = target / (prior.target_field * scale);
  r.K_stddev =
      ((prior.K_stddev * k_factor).cwiseAbs2() + (r.K * scale_share).cwiseAbs2()).cwiseSqrt();
  r.field_radius_stddev = r.field_radius * scale_share;
}

// Is the prior's shape still right? The noise the sphere needs against the earlier fit's, and
// a free ellipsoid in the mapped coordinates against the sphere (the nested-model test). The
// reason it is not, or nullopt.
// The spread the prior's own error gives the shape of the mapped samples, per entry of the
// free ellipsoid's K there: with the prior's K = K0 + E, the samples mapped by it lie on
// c (I - E K0^-1) to first order (c = 1 / the sphere's radius), whose symmetric root's entries
// are -c (F + F^T) / 2 with F = E K^-1. The prior's entries taken as independent, F(i,j) has the
// stddev sqrt(sum_k S(i,k)^2 K^-1(k,j)^2) (S: the prior's K_stddev), and (F(i,j) + F(j,i)) / 2
// at most the mean of its two terms' (their correlation unknown). A prior from a session as
// short as the re-check has an error as large as the free fit's stddev: without it, the test
// called an unchanged unit's prior stale in 3 of 25 fits (1500 samples each, full spheres).
Eigen::Matrix3d prior_shape_stddev(const Prior& prior, double sphere_radius) {
  const Eigen::Matrix3d K_inverse = prior.K.inverse();
  Eigen::Matrix3d F_stddev;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      double variance = 0;
      for (int k = 0; k < 3; ++k) {
        variance += std::pow(prior.K_stddev(i, k) * K_inverse(k, j), 2);
      }
      F_stddev(i, j) = std::sqrt(variance);
    }
  }
  return (F_stddev + F_stddev.transpose()) / (2 * sphere_radius);
}

// A free ellipsoid of the mapped samples: the fit these samples get without the prior (in the
// prior's coordinates, a linear map of the samples' own). nullopt when it cannot be made.
std::optional<detail::ModelFit> free_fit_of(const std::vector<Eigen::Vector3d>& mapped,
                                            const FitOptions& sphere_options) {
  if (mapped.size() < min_samples(Model::full)) return std::nullopt;
  FitRefusal ignored;
  return detail::fit_single_model(mapped, Model::full, sphere_options, ignored);
}

// Why the prior no longer fits, and what that asks for.
struct Staleness {
  std::string reason;
  PriorRemedy remedy = PriorRemedy::full_rotation;
  double coverage = 0;  // the free fit's (the prior fit's when there is none), for the message
  bool planar = false;  // the free fit is NEAR_PLANAR
};

// Do the samples cover enough of the sphere to fit K on their own? As the verdict judges the
// free fit, by verdict.cpp's levels: neither LOW_COVERAGE nor NEAR_PLANAR. Samples that cannot
// make a free fit at all do not.
void remedy_of(const std::optional<detail::ModelFit>& free, const FitResult& r, Staleness& s) {
  s.coverage = free ? free->result.coverage.fraction : r.coverage.fraction;
  if (!free) return;
  bool low = false;
  for (const Issue& issue : free->result.issues) {
    low = low || issue.code == IssueCode::low_coverage;
    s.planar = s.planar || issue.code == IssueCode::near_planar;
  }
  s.remedy = low || s.planar ? PriorRemedy::full_rotation : PriorRemedy::fit_without_prior;
}

std::optional<Staleness> prior_staleness(const FitResult& r, const FitResult& y, const Prior& prior,
                                         const std::vector<Eigen::Vector3d>& mapped,
                                         const FitOptions& sphere_options) {
  const auto free = free_fit_of(mapped, sphere_options);
  Staleness stale;
  if (prior.noise_sigma > 0 && r.noise_sigma > kPriorNoiseRatio * prior.noise_sigma) {
    stale.reason = "the samples scatter about the prior's shape with noise " +
                   std::to_string(r.noise_sigma) + " against the earlier " +
                   std::to_string(prior.noise_sigma);
  } else if (free) {
    const double distance =
        detail::nested_distance(y, free->result, prior_shape_stddev(prior, y.field_radius));
    if (!(distance > detail::nested_limit())) return std::nullopt;
    stale.reason = "a free ellipsoid differs from the prior's shape by " +
                   std::to_string(distance) + " of its stddevs";
  } else {
    return std::nullopt;
  }
  remedy_of(free, r, stale);
  return stale;
}

// The PRIOR_MISMATCH sentence for a changed soft iron: why, and what the remedy asks.
std::string stale_message(const Staleness& stale) {
  const std::string covered =
      "these samples cover " + detail::fixed(100 * stale.coverage, 0) + " % of the sphere";
  if (stale.remedy == PriorRemedy::fit_without_prior) {
    return stale.reason + ": the soft iron has changed since the prior; " + covered +
           ", enough to fit K on their own: fit them again without the prior";
  }
  return stale.reason + ": the soft iron has changed since the prior; " + covered +
         (stale.planar ? ", nearly in one plane" : "") +
         ", too little to fit K on their own: calibrate again from a full rotation";
}

}  // namespace

FitOutcome fit_with_prior(const std::vector<Eigen::Vector3d>& samples, const Prior& prior,
                          const FitOptions& options) {
  FitOutcome outcome;
  auto refusal = detail::check_target_field(options);
  if (!refusal) refusal = check_prior(prior);
  if (!refusal) refusal = detail::check_input(samples, Model::offset, options.reject_outliers);
  if (refusal) {
    outcome.refusal = std::move(refusal);
    return outcome;
  }
  // y = L m lies on a sphere of radius s around L b when the prior's shape still holds.
  const Eigen::Matrix3d L = prior.K / prior.target_field;
  std::vector<Eigen::Vector3d> mapped(samples.size());
  for (std::size_t i = 0; i < samples.size(); ++i) mapped[i] = L * samples[i];
  const FitOptions sphere_options = sphere_options_of(options);
  FitRefusal sphere_refusal;
  const auto sphere =
      detail::fit_single_model(mapped, Model::offset, sphere_options, sphere_refusal);
  if (!sphere) {
    outcome.refusal = sphere_refusal;
    return outcome;
  }
  const FitResult& y = sphere->result;
  FitResult r = result_from_sphere(y, prior, options.field.value_or(1.0), samples.size());
  prior_stddevs(y, samples, prior, r);
  detail::shape_of(r);
  const std::optional<double> planarity = detail::verify(samples, r);
  if (!planarity) {
    outcome.refusal =
        FitRefusal{RefusalCode::numerical_failure, "the verification sphere fit failed"};
    return outcome;
  }
  const detail::VerdictFacts facts =
      detail::facts_of(r, *planarity, sphere->facts.replicate_failures, options.units);
  detail::judge(facts, r);
  // A field scale a unit's factor off (100 for uT samples under a prior in gauss) is samples
  // in another unit, as verify's field mismatch: their noise is then in that unit too, so the
  // staleness test below would call the soft iron changed.
  if (!within_field_factor(y.field_radius)) {
    char text[240];
    std::snprintf(text, sizeof text,
                  "the samples' field is %.4g times the prior's, more than %g times off: the "
                  "samples are most likely in another unit than the prior; give their unit "
                  "(--units) and they are converted to the prior's",
                  y.field_radius, kFieldMismatchFactor);
    r.verdict = Verdict::poor;
    r.issues.push_back({IssueCode::prior_mismatch, text});
    r.prior_remedy = PriorRemedy::give_units;
  } else if (const auto stale = prior_staleness(r, y, prior, mapped, sphere_options)) {
    r.verdict = Verdict::poor;
    r.issues.push_back({IssueCode::prior_mismatch, stale_message(*stale)});
    r.prior_remedy = stale->remedy;
  }
  if (!detail::result_is_finite(r)) {
    outcome.refusal =
        FitRefusal{RefusalCode::numerical_failure, "the fit produced a non-finite number"};
    return outcome;
  }
  outcome.result = std::move(r);
  return outcome;
}

}  // namespace magcal::fit
