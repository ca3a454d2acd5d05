// Verification sphere fit, equal-area coverage and the enum spellings.
#include <algorithm>
#include <cmath>
#include <numbers>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "magcal/enum_names.hpp"
#include "magcal/fit/fit.hpp"
#include "sphere_internal.hpp"

namespace magcal::fit {

namespace detail {

std::optional<SphereWithSpread> fit_sphere_of(const std::vector<Eigen::Vector3d>& samples,
                                              const std::vector<bool>* selected,
                                              const Eigen::Matrix3d& K, const Eigen::Vector3d& b) {
  const auto chosen = [selected](std::size_t i) { return selected == nullptr || (*selected)[i]; };
  std::size_t used = 0;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < samples.size(); ++i) {
    if (!chosen(i)) continue;
    if (!samples[i].allFinite()) return std::nullopt;
    mean += K * (samples[i] - b);
    ++used;
  }
  if (used < 4) return std::nullopt;
  const double count = static_cast<double>(used);
  mean /= count;
  // Sums of x x^T, x and |x|^2 (x, |x|^2 x) in centred coordinates give the normal equations
  // of the linear fit |x|^2 = 2 c.x + k, k = r^2 - |c|^2 (rows (2x, 1)).
  Eigen::Matrix3d xx = Eigen::Matrix3d::Zero();
  Eigen::Vector3d x_sum = Eigen::Vector3d::Zero();
  Eigen::Vector3d x_r2 = Eigen::Vector3d::Zero();
  double r2_sum = 0;
  for (std::size_t i = 0; i < samples.size(); ++i) {
    if (!chosen(i)) continue;
    const Eigen::Vector3d x = K * (samples[i] - b) - mean;
    const double r2 = x.squaredNorm();
    xx.noalias() += x * x.transpose();
    x_sum += x;
    x_r2 += r2 * x;
    r2_sum += r2;
  }
  const double scale = std::sqrt(r2_sum / count);
  if (!(scale > 0) || !std::isfinite(scale)) return std::nullopt;
  // Scale to O(1) so that the eigenvalue test below is scale-free.
  const double s1 = 1 / scale;
  const double s2 = s1 * s1;
  Eigen::Matrix4d normal;
  normal.topLeftCorner<3, 3>() = 4 * xx * s2;
  normal.topRightCorner<3, 1>() = 2 * x_sum * s1;
  normal.bottomLeftCorner<1, 3>() = 2 * x_sum.transpose() * s1;
  normal(3, 3) = count;
  Eigen::Vector4d rhs;
  rhs << 2 * x_r2 * s2 * s1, r2_sum * s2;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> solver(normal);
  if (solver.info() != Eigen::Success) return std::nullopt;
  // Samples on a plane or a line leave the sphere undetermined.
  constexpr double kMinEigenRatio = 1e-10;
  if (!(solver.eigenvalues()(0) > kMinEigenRatio * solver.eigenvalues()(3))) return std::nullopt;
  const Eigen::Vector4d solution = normal.ldlt().solve(rhs);
  SphereWithSpread out;
  const Eigen::Vector3d center_offset = scale * solution.head<3>();  // from the mean
  out.sphere.center = mean + center_offset;
  double sum = 0;
  double sum_sq = 0;
  for (std::size_t i = 0; i < samples.size(); ++i) {
    if (!chosen(i)) continue;
    const double distance = (K * (samples[i] - b) - out.sphere.center).norm();
    sum += distance;
    sum_sq += distance * distance;
  }
  out.sphere.radius = sum / count;
  out.sphere.radius_std =
      std::sqrt(std::max(0.0, sum_sq / count - out.sphere.radius * out.sphere.radius));
  out.covariance = xx / count;
  if (!out.sphere.center.allFinite() || !std::isfinite(out.sphere.radius) ||
      !std::isfinite(out.sphere.radius_std)) {
    return std::nullopt;
  }
  return out;
}

Coverage coverage_of(const std::vector<Eigen::Vector3d>& samples, const std::vector<bool>* selected,
                     const Eigen::Vector3d& center, const Eigen::Matrix3d& K) {
  Coverage coverage;
  coverage.regions_total = kCoverageRegions;
  coverage.hit.assign(static_cast<std::size_t>(kCoverageRegions), false);
  for (std::size_t i = 0; i < samples.size(); ++i) {
    if (selected != nullptr && !(*selected)[i]) continue;
    const int region = region_of_direction(K * (samples[i] - center));
    if (region >= 0) coverage.hit[static_cast<std::size_t>(region)] = true;
  }
  coverage.regions_hit =
      static_cast<int>(std::count(coverage.hit.begin(), coverage.hit.end(), true));
  coverage.fraction = static_cast<double>(coverage.regions_hit) / kCoverageRegions;
  return coverage;
}

}  // namespace detail

std::optional<SphereFit> fit_sphere(const std::vector<Eigen::Vector3d>& samples) {
  const auto fit =
      detail::fit_sphere_of(samples, nullptr, Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero());
  if (!fit) return std::nullopt;
  return fit->sphere;
}

int region_of_direction(const Eigen::Vector3d& direction) {
  const double length = direction.norm();
  if (!(length > 0) || !std::isfinite(length)) return -1;
  const double z = direction.z() / length;
  int band = static_cast<int>(std::floor((z + 1.0) / 2.0 * kCoverageBands));
  band = std::clamp(band, 0, kCoverageBands - 1);
  const double longitude = std::atan2(direction.y(), direction.x());  // [-pi, pi]
  int sector = static_cast<int>(
      std::floor((longitude + std::numbers::pi) / (2 * std::numbers::pi) * kCoverageSectors));
  sector = std::clamp(sector, 0, kCoverageSectors - 1);
  return band * kCoverageSectors + sector;
}

Coverage compute_coverage(const std::vector<Eigen::Vector3d>& samples,
                          const Eigen::Vector3d& center, const Eigen::Matrix3d& K) {
  return detail::coverage_of(samples, nullptr, center, K);
}

// One table per enum; the first spelling of a value is the printed one (enum_names.hpp).
constexpr EnumName<Model> kModelNames[] = {{Model::offset, "offset"},
                                           {Model::diagonal, "diagonal"},
                                           {Model::full, "full"},
                                           {Model::automatic, "auto"},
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

}  // namespace magcal::fit
