// Verification sphere fit, equal-area coverage and the enum spellings.
#include <algorithm>
#include <cmath>
#include <numbers>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "magcal/fit/fit.hpp"

namespace magcal::fit {

std::optional<SphereFit> fit_sphere(const std::vector<Eigen::Vector3d>& samples) {
  if (samples.size() < 4) return std::nullopt;
  const double count = static_cast<double>(samples.size());
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& m : samples) {
    if (!m.allFinite()) return std::nullopt;
    mean += m;
  }
  mean /= count;
  double mean_square = 0;
  for (const auto& m : samples) mean_square += (m - mean).squaredNorm();
  const double scale = std::sqrt(mean_square / count);
  if (!(scale > 0) || !std::isfinite(scale)) return std::nullopt;

  // Linear least squares in centred, scaled coordinates x: |x|^2 = 2 c.x + k, k = r^2 - |c|^2.
  Eigen::Matrix4d normal = Eigen::Matrix4d::Zero();
  Eigen::Vector4d rhs = Eigen::Vector4d::Zero();
  for (const auto& m : samples) {
    const Eigen::Vector3d x = (m - mean) / scale;
    const Eigen::Vector4d row(2 * x.x(), 2 * x.y(), 2 * x.z(), 1);
    normal.selfadjointView<Eigen::Lower>().rankUpdate(row);
    rhs += row * x.squaredNorm();
  }
  normal = normal.selfadjointView<Eigen::Lower>();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> solver(normal);
  if (solver.info() != Eigen::Success) return std::nullopt;
  // Samples on a plane or a line leave the sphere undetermined.
  constexpr double kMinEigenRatio = 1e-10;
  if (!(solver.eigenvalues()(0) > kMinEigenRatio * solver.eigenvalues()(3))) return std::nullopt;
  const Eigen::Vector4d solution = normal.ldlt().solve(rhs);
  SphereFit fit;
  fit.center = mean + scale * solution.head<3>();
  double sum = 0;
  for (const auto& m : samples) sum += (m - fit.center).norm();
  fit.radius = sum / count;
  double spread = 0;
  for (const auto& m : samples) {
    const double deviation = (m - fit.center).norm() - fit.radius;
    spread += deviation * deviation;
  }
  fit.radius_std = std::sqrt(spread / count);
  if (!fit.center.allFinite() || !std::isfinite(fit.radius) || !std::isfinite(fit.radius_std)) {
    return std::nullopt;
  }
  return fit;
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
  Coverage coverage;
  coverage.regions_total = kCoverageRegions;
  coverage.hit.assign(static_cast<std::size_t>(kCoverageRegions), false);
  for (const auto& m : samples) {
    const int region = region_of_direction(K * (m - center));
    if (region >= 0) coverage.hit[static_cast<std::size_t>(region)] = true;
  }
  coverage.regions_hit =
      static_cast<int>(std::count(coverage.hit.begin(), coverage.hit.end(), true));
  coverage.fraction = static_cast<double>(coverage.regions_hit) / kCoverageRegions;
  return coverage;
}

const char* to_string(Model model) {
  switch (model) {
    case Model::offset:
      return "offset";
    case Model::diagonal:
      return "diagonal";
    case Model::full:
      return "full";
    case Model::automatic:
      return "auto";
  }
  return "unknown";
}

const char* to_string(Form form) {
  switch (form) {
    case Form::symmetric:
      return "symmetric";
    case Form::upper:
      return "upper";
  }
  return "unknown";
}

const char* to_string(Verdict verdict) {
  switch (verdict) {
    case Verdict::good:
      return "good";
    case Verdict::marginal:
      return "marginal";
    case Verdict::poor:
      return "poor";
  }
  return "unknown";
}

std::optional<Model> parse_model(const std::string& text) {
  if (text == "offset") return Model::offset;
  if (text == "diagonal") return Model::diagonal;
  if (text == "full") return Model::full;
  if (text == "auto" || text == "automatic") return Model::automatic;
  return std::nullopt;
}

std::optional<Form> parse_form(const std::string& text) {
  if (text == "symmetric") return Form::symmetric;
  if (text == "upper") return Form::upper;
  return std::nullopt;
}

}  // namespace magcal::fit
