// Verification sphere fit, equal-area coverage and the enum spellings.
#include <algorithm>
#include <cmath>

#include "magcal/enum_names.hpp"
#include "magcal/fit/fit.hpp"
#include "sphere_internal.hpp"

namespace magcal::fit {

using detail::band_of;
using detail::CoverageCount;
using detail::Inliers;
using detail::sector_of;
using detail::SphereSums;
using detail::SphereWithSpread;

namespace {

// Runs fit's pass of sums and its pass of distances over the selected samples. False when a
// selected sample is not finite or the fit fails.
template <bool kIdentity>
bool run_sphere(const SamplePasses& samples, const Inliers& selected, SphereSums<kIdentity>& fit) {
  bool finite = true;
  selected.for_each_in(samples, [&](std::size_t, const Eigen::Vector3d& m) {
    finite = finite && m.allFinite();
    fit.add(fit.map(m));
  });
  if (!finite || !fit.solve()) return false;
  selected.for_each_in(samples,
                       [&](std::size_t, const Eigen::Vector3d& m) { fit.add_distance(m); });
  return true;
}

}  // namespace

namespace detail {

std::optional<SphereWithSpread> fit_sphere_of(const SamplePasses& samples, const Inliers& selected,
                                              const Eigen::Matrix3d& K, const Eigen::Vector3d& b) {
  // Without a point near the mapped samples' mean at hand, one pass finds the mean.
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  std::size_t used = 0;
  selected.for_each_in(samples, [&](std::size_t, const Eigen::Vector3d& m) {
    sum += K * (m - b);
    ++used;
  });
  if (used == 0) return std::nullopt;
  SphereSums<false> fit(K, b, sum / static_cast<double>(used));
  if (!run_sphere(samples, selected, fit)) return std::nullopt;
  return fit.result();
}

std::optional<VerificationSpheres> VerificationGather::finish(const SamplePasses& samples,
                                                              const Inliers& selected) {
  if (!calibrated_.solve() || !raw_.solve()) return std::nullopt;
  selected.for_each_in(samples, [&](std::size_t, const Eigen::Vector3d& m) {
    calibrated_.add_distance(m);
    raw_.add_distance(m);
  });
  auto calibrated = calibrated_.result();
  auto raw = raw_.result();
  if (!calibrated || !raw) return std::nullopt;
  return VerificationSpheres{*calibrated, *raw, coverage_.result()};
}

std::optional<VerificationSpheres> verification_spheres(const SamplePasses& samples,
                                                        const Inliers& selected,
                                                        const Eigen::Matrix3d& K,
                                                        const Eigen::Vector3d& b,
                                                        const Eigen::Vector3d& near) {
  VerificationGather gather(K, b, near);
  bool finite = true;
  selected.for_each_in(samples, [&](std::size_t, const Eigen::Vector3d& m) {
    // A non-finite sample fails the fit whatever the sums hold, so the test need not stop them.
    finite = finite && m.allFinite();
    gather.add(m);
  });
  if (!finite) return std::nullopt;
  return gather.finish(samples, selected);
}

std::optional<VerificationSpheres> verification_of_sums(
    const SamplePasses& samples, const Inliers& selected, const Eigen::Matrix3d& K,
    const Eigen::Vector3d& b, const Eigen::Vector3d& near, const SphereMoments& calibrated,
    const SphereMoments& raw) {
  SphereSums<false> calibrated_fit(K, b, K * (near - b));
  SphereSums<true> raw_fit(K, b, near);
  if (!calibrated_fit.solve(calibrated) || !raw_fit.solve(raw)) return std::nullopt;
  CoverageCount coverage;
  selected.for_each_in(samples, [&](std::size_t, const Eigen::Vector3d& m) {
    coverage.add(calibrated_fit.add_distance(m));
    raw_fit.add_distance(m);
  });
  auto calibrated_result = calibrated_fit.result();
  auto raw_result = raw_fit.result();
  if (!calibrated_result || !raw_result) return std::nullopt;
  return VerificationSpheres{*calibrated_result, *raw_result, coverage.result()};
}

Coverage coverage_of(const SamplePasses& samples, const Inliers& selected,
                     const Eigen::Vector3d& center, const Eigen::Matrix3d& K) {
  CoverageCount coverage;
  selected.for_each_in(
      samples, [&](std::size_t, const Eigen::Vector3d& m) { coverage.add(K * (m - center)); });
  return coverage.result();
}

}  // namespace detail

std::optional<SphereFit> fit_sphere(const std::vector<Eigen::Vector3d>& samples) {
  const auto fit = detail::fit_sphere_of(SampleVector(samples), detail::Inliers::all(),
                                         Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero());
  if (!fit) return std::nullopt;
  return fit->sphere;
}

int region_of_direction(const Eigen::Vector3d& direction) {
  const double length = direction.norm();
  if (!(length > 0) || !std::isfinite(length)) return -1;
  return band_of(direction.z() / length) * kCoverageSectors + sector_of(direction);
}

int coverage_region(const Eigen::Vector3d& sample, const Eigen::Matrix3d& K,
                    const Eigen::Vector3d& b) {
  return region_of_direction(K * (sample - b));
}

Coverage compute_coverage(const std::vector<Eigen::Vector3d>& samples,
                          const Eigen::Vector3d& center, const Eigen::Matrix3d& K) {
  return detail::coverage_of(SampleVector(samples), detail::Inliers::all(), center, K);
}

// One table per enum; the first spelling of a value is the printed one (enum_names.hpp).
constexpr EnumName<Model> kModelNames[] = {{Model::automatic, "auto"},
                                           {Model::offset, "offset"},
                                           {Model::diagonal, "diagonal"},
                                           {Model::full, "full"},
                                           {Model::automatic, "automatic"}};
constexpr EnumName<Form> kFormNames[] = {{Form::symmetric, "symmetric"}, {Form::upper, "upper"}};
constexpr EnumName<Verdict> kVerdictNames[] = {
    {Verdict::good, "good"}, {Verdict::marginal, "marginal"}, {Verdict::poor, "poor"}};

const char* to_string(Model model) {
  return name_of(kModelNames, model, "unknown");
}

const char* to_string(Form form) {
  return name_of(kFormNames, form, "unknown");
}

const char* to_string(Verdict verdict) {
  return name_of(kVerdictNames, verdict, "unknown");
}

std::optional<Model> parse_model(const std::string& text) {
  return parse_name(kModelNames, text);
}

std::optional<Form> parse_form(const std::string& text) {
  return parse_name(kFormNames, text);
}

std::string model_names() {
  return spellings(kModelNames);
}

std::string form_names() {
  return spellings(kFormNames);
}

}  // namespace magcal::fit
