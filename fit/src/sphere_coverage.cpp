// Verification sphere fit, equal-area coverage and the enum spellings.
#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <span>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "magcal/enum_names.hpp"
#include "magcal/fit/fit.hpp"
#include "scatter_sum.hpp"
#include "sphere_internal.hpp"

namespace magcal::fit {

using detail::Inliers;
using detail::SphereWithSpread;

namespace {

// The band of a direction whose z over its length is z_over_length (region_of_direction).
int band_of(double z_over_length) {
  const int band = static_cast<int>(std::floor((z_over_length + 1.0) / 2.0 * kCoverageBands));
  return std::clamp(band, 0, kCoverageBands - 1);
}

// The sector of longitude of a direction (region_of_direction).
int sector_of(const Eigen::Vector3d& direction) {
  const double longitude = std::atan2(direction.y(), direction.x());  // [-pi, pi]
  const int sector = static_cast<int>(
      std::floor((longitude + std::numbers::pi) / (2 * std::numbers::pi) * kCoverageSectors));
  return std::clamp(sector, 0, kCoverageSectors - 1);
}

// Regions hit so far, by region_of_direction's rule. A direction in a band whose sectors are
// all hit changes nothing, so its longitude (an atan2, the costliest part) is not computed:
// on a full sphere that is nearly every sample.
class CoverageCount {
 public:
  void add(const Eigen::Vector3d& direction) {
    const double length = direction.norm();
    if (!(length > 0) || !std::isfinite(length)) return;
    const int band = band_of(direction.z() / length);
    auto& hits = band_hits_[static_cast<std::size_t>(band)];
    if (hits == kCoverageSectors) return;
    const auto region = static_cast<std::size_t>(band * kCoverageSectors + sector_of(direction));
    if (!hit_[region]) {
      hit_[region] = true;
      ++hits;
    }
  }

  Coverage result() const {
    Coverage coverage;
    coverage.regions_total = kCoverageRegions;
    coverage.hit.assign(static_cast<std::size_t>(kCoverageRegions), false);
    for (std::size_t r = 0; r < hit_.size(); ++r) {
      if (hit_[r]) coverage.hit[r] = true;
    }
    coverage.regions_hit = static_cast<int>(std::count(hit_.begin(), hit_.end(), true));
    coverage.fraction = static_cast<double>(coverage.regions_hit) / kCoverageRegions;
    return coverage;
  }

 private:
  std::array<bool, kCoverageRegions> hit_{};
  std::array<int, kCoverageBands> band_hits_{};
};

// One sphere fit of p = K (m - b) in its three passes (mean; centred sums and the solve;
// distances), fed one sample at a time so that the verification's two fits and the coverage
// share each pass over the samples: a pass over 1e6 samples is bound by memory, not arithmetic.
// Each fit's sums see the same operations in the same order as when it runs alone.
// kIdentity: the fit of the raw samples (K = I, b = 0) without the product: I (m - 0) differs
// from m at most in the sign of a zero, which no sum below can keep (they start at +0, and
// +0 + -0 = +0), so the result is the same to the bit. A template parameter, so that each
// pass's loop is compiled for the fits it runs.
template <bool kIdentity>
class SpherePasses {
 public:
  SpherePasses(const Eigen::Matrix3d& K, const Eigen::Vector3d& b) : K_(K), b_(b) {}
  SpherePasses() requires kIdentity : K_(Eigen::Matrix3d::Identity()),
                                      b_(Eigen::Vector3d::Zero()) {}

  Eigen::Vector3d map(const Eigen::Vector3d& m) const {
    if constexpr (kIdentity) {
      return m;
    } else {
      return K_ * (m - b_);
    }
  }

  // Pass 1: p = map(m). The per-sample steps are always inlined: GCC left add_centred a call,
  // with every sum loaded and stored again per sample.
  [[gnu::always_inline]] void add_mapped(const Eigen::Vector3d& p) {
    mean_ += p;
    ++used_;
  }
  bool end_first_pass() {
    if (used_ < 4) return false;
    count_ = static_cast<double>(used_);
    mean_ /= count_;
    return true;
  }

  // Pass 2. Sums of x x^T, x and |x|^2 (x, |x|^2 x) in centred coordinates give the normal
  // equations of the linear fit |x|^2 = 2 c.x + k, k = r^2 - |c|^2 (rows (2x, 1)).
  [[gnu::always_inline]] void add_centred(const Eigen::Vector3d& m) {
    const Eigen::Vector3d x = map(m) - mean_;
    const double r2 = x.squaredNorm();
    xx_sum_.add(x);
    x_sum_ += x;
    x_r2_ += r2 * x;
    r2_sum_ += r2;
  }
  bool end_second_pass() {
    xx_ = xx_sum_.mirrored();
    const double scale = std::sqrt(r2_sum_ / count_);
    if (!(scale > 0) || !std::isfinite(scale)) return false;
    // Scale to O(1) so that the eigenvalue test below is scale-free.
    const double s1 = 1 / scale;
    const double s2 = s1 * s1;
    Eigen::Matrix4d normal;
    normal.topLeftCorner<3, 3>() = 4 * xx_ * s2;
    normal.topRightCorner<3, 1>() = 2 * x_sum_ * s1;
    normal.bottomLeftCorner<1, 3>() = 2 * x_sum_.transpose() * s1;
    normal(3, 3) = count_;
    Eigen::Vector4d rhs;
    rhs << 2 * x_r2_ * s2 * s1, r2_sum_ * s2;
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> solver(normal);
    if (solver.info() != Eigen::Success) return false;
    // Samples on a plane or a line leave the sphere undetermined.
    constexpr double kMinEigenRatio = 1e-10;
    if (!(solver.eigenvalues()(0) > kMinEigenRatio * solver.eigenvalues()(3))) return false;
    const Eigen::Vector4d solution = normal.ldlt().solve(rhs);
    const Eigen::Vector3d center_offset = scale * solution.head<3>();  // from the mean
    center_ = mean_ + center_offset;
    return true;
  }

  // Pass 3.
  [[gnu::always_inline]] void add_distance(const Eigen::Vector3d& m) {
    const double distance = (map(m) - center_).norm();
    distance_sum_ += distance;
    distance_sq_sum_ += distance * distance;
  }
  std::optional<SphereWithSpread> result() const {
    SphereWithSpread out;
    out.sphere.center = center_;
    out.sphere.radius = distance_sum_ / count_;
    out.sphere.radius_std =
        std::sqrt(std::max(0.0, distance_sq_sum_ / count_ - out.sphere.radius * out.sphere.radius));
    out.covariance = xx_ / count_;
    if (!out.sphere.center.allFinite() || !std::isfinite(out.sphere.radius) ||
        !std::isfinite(out.sphere.radius_std)) {
      return std::nullopt;
    }
    return out;
  }

 private:
  Eigen::Matrix3d K_;
  Eigen::Vector3d b_;
  std::size_t used_ = 0;
  double count_ = 0;
  Eigen::Vector3d mean_ = Eigen::Vector3d::Zero();
  detail::ScatterSum xx_sum_;
  Eigen::Matrix3d xx_ = Eigen::Matrix3d::Zero();
  Eigen::Vector3d x_sum_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d x_r2_ = Eigen::Vector3d::Zero();
  double r2_sum_ = 0;
  Eigen::Vector3d center_ = Eigen::Vector3d::Zero();
  double distance_sum_ = 0;
  double distance_sq_sum_ = 0;
};

// Runs the three passes of `first` and `rest` over the selected samples, counting the coverage
// of the first fit's mapped samples when `coverage` is not null. False when a selected sample is
// not finite or any fit fails.
template <typename First, typename... Rest>
bool run_sphere_passes(const SamplePasses& samples, const Inliers& selected,
                       CoverageCount* coverage, First& first, Rest&... rest) {
  bool finite = true;
  selected.for_each_in(samples, [&](std::size_t, const Eigen::Vector3d& m) {
    // A non-finite sample fails the fit whatever the sums hold, so the test need not stop them.
    finite = finite && m.allFinite();
    const Eigen::Vector3d p = first.map(m);
    first.add_mapped(p);
    if (coverage != nullptr) coverage->add(p);
    (rest.add_mapped(rest.map(m)), ...);
  });
  if (!finite || !first.end_first_pass() || !(rest.end_first_pass() && ...)) return false;
  selected.for_each_in(samples, [&](std::size_t, const Eigen::Vector3d& m) {
    first.add_centred(m);
    (rest.add_centred(m), ...);
  });
  if (!first.end_second_pass() || !(rest.end_second_pass() && ...)) return false;
  selected.for_each_in(samples, [&](std::size_t, const Eigen::Vector3d& m) {
    first.add_distance(m);
    (rest.add_distance(m), ...);
  });
  return true;
}

}  // namespace

namespace detail {

std::optional<SphereWithSpread> fit_sphere_of(const SamplePasses& samples, const Inliers& selected,
                                              const Eigen::Matrix3d& K, const Eigen::Vector3d& b) {
  SpherePasses<false> fit(K, b);
  if (!run_sphere_passes(samples, selected, nullptr, fit)) return std::nullopt;
  return fit.result();
}

std::optional<VerificationSpheres> verification_spheres(const SamplePasses& samples,
                                                        const Inliers& selected,
                                                        const Eigen::Matrix3d& K,
                                                        const Eigen::Vector3d& b) {
  SpherePasses<false> calibrated_fit(K, b);
  SpherePasses<true> raw_fit;
  CoverageCount coverage;
  if (!run_sphere_passes(samples, selected, &coverage, calibrated_fit, raw_fit)) {
    return std::nullopt;
  }
  auto calibrated = calibrated_fit.result();
  auto raw = raw_fit.result();
  if (!calibrated || !raw) return std::nullopt;
  return VerificationSpheres{*calibrated, *raw, coverage.result()};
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
