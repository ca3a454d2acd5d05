// Test and benchmark helpers for the calibration engine: a known-truth sample generator, error
// measures, the plain algebraic (Li-Griffiths-style) baseline fit and a tiny capture loader.
#pragma once

#include <cmath>
#include <cstdint>
#include <fstream>
#include <numbers>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <Eigen/Dense>

namespace magcal::fit::testing {

// The thesis's calibration (upper-triangular K_m, counts) and hard-iron offset b_m (counts).
inline Eigen::Matrix3d thesis_K() {
  Eigen::Matrix3d K;
  K << 4.08e-3, 2.54e-5, 5.36e-4,  //
      0, 4.04e-3, -1.13e-4,        //
      0, 0, 4.77e-3;
  return K;
}
inline Eigen::Vector3d thesis_b() {
  return {-63.16, -209.61, -38.62};
}

// Where the true field directions come from.
struct DirectionSpec {
  double cap_half_angle_deg = 180;                      // 180 = the whole sphere
  Eigen::Vector3d cap_axis = Eigen::Vector3d::UnitZ();  // axis of the cap (need not be unit)
};

struct Truth {
  Eigen::Matrix3d K = thesis_K();  // calibration that maps raw samples onto the unit sphere
  Eigen::Vector3d b = thesis_b();  // hard-iron offset, raw units
};

// Three draws of `dist` as a vector, z drawn first. C++ leaves the order of function arguments
// open (GCC evaluates them right to left on x86-64, left to right on arm64), so
// Vector3d(d(rng), d(rng), d(rng)) gives another vector per architecture for the same seed.
// z first is the order the x86-64 builds always had, so the figures measured there stand.
template <class Distribution, class Rng>
Eigen::Vector3d draw_vector(Distribution& dist, Rng& rng) {
  const double z = dist(rng);
  const double y = dist(rng);
  const double x = dist(rng);
  return Eigen::Vector3d(x, y, z);
}

// Raw samples m = K^-1 u + b + noise with u uniform on the sphere (or on a cap of it) and
// isotropic Gaussian noise of `sigma` raw units per axis. A fixed seed gives fixed samples.
inline std::vector<Eigen::Vector3d> generate_samples(const Truth& truth, std::size_t count,
                                                     double sigma, std::uint64_t seed,
                                                     const DirectionSpec& directions = {}) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  const Eigen::Matrix3d K_inverse = truth.K.inverse();
  const Eigen::Vector3d axis = directions.cap_axis.normalized();
  // A rotation taking +z to the cap axis.
  const Eigen::Matrix3d to_axis =
      Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), axis).toRotationMatrix();
  const double z_min = std::cos(directions.cap_half_angle_deg * std::numbers::pi / 180.0);
  std::vector<Eigen::Vector3d> samples;
  samples.reserve(count);
  for (std::size_t i = 0; i < count; ++i) {
    // Archimedes: z uniform in [z_min, 1] and longitude uniform give uniform directions on the cap.
    const double z = z_min + (1.0 - z_min) * uniform(rng);
    const double phi = 2 * std::numbers::pi * uniform(rng);
    const double rho = std::sqrt(std::max(0.0, 1 - z * z));
    const Eigen::Vector3d u =
        to_axis * Eigen::Vector3d(rho * std::cos(phi), rho * std::sin(phi), z);
    const Eigen::Vector3d noise = draw_vector(normal, rng);
    samples.push_back(K_inverse * u + truth.b + sigma * noise);
  }
  return samples;
}

// Turns `share` of the samples into gross outliers: each is moved by 0.3 to 1.5 field radii in
// a random direction (a bumped cable, a screwdriver next to the sensor). The outliers are
// spread evenly through the capture; returns their indices.
inline std::vector<std::size_t> add_outliers(std::vector<Eigen::Vector3d>& samples, double share,
                                             double field_radius, std::uint64_t seed) {
  std::mt19937_64 rng(seed ^ 0xA5A5A5A5ULL);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  std::vector<std::size_t> indices;
  if (share <= 0) return indices;
  const double step = 1.0 / share;
  for (double position = step / 2; position < static_cast<double>(samples.size());
       position += step) {
    const auto index = static_cast<std::size_t>(position);
    const Eigen::Vector3d direction = draw_vector(normal, rng).normalized();
    samples[index] += (0.3 + 1.2 * uniform(rng)) * field_radius * direction;
    indices.push_back(index);
  }
  return indices;
}

// Samples of a sensor turned about one axis only (a wind vane): the field direction sweeps a
// cone of half-angle 90 deg - inclination about `axis`, in sensor coordinates.
inline std::vector<Eigen::Vector3d> generate_vane(const Truth& truth, std::size_t count,
                                                  double sigma, const Eigen::Vector3d& axis,
                                                  double inclination_deg, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  const Eigen::Matrix3d to_axis =
      Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), axis.normalized())
          .toRotationMatrix();
  const double z = std::sin(inclination_deg * std::numbers::pi / 180.0);
  const double rho = std::cos(inclination_deg * std::numbers::pi / 180.0);
  const Eigen::Matrix3d K_inverse = truth.K.inverse();
  std::vector<Eigen::Vector3d> samples;
  for (std::size_t i = 0; i < count; ++i) {
    const double angle = 2 * std::numbers::pi * static_cast<double>(i) / static_cast<double>(count);
    const Eigen::Vector3d u =
        to_axis * Eigen::Vector3d(rho * std::cos(angle), rho * std::sin(angle), z);
    samples.push_back(K_inverse * u + truth.b + sigma * draw_vector(normal, rng));
  }
  return samples;
}

// The symmetric (principal square root) form of a calibration with the same K^T K.
inline Eigen::Matrix3d symmetric_form(const Eigen::Matrix3d& K) {
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver(K.transpose() * K);
  return solver.eigenvectors() * solver.eigenvalues().cwiseSqrt().asDiagonal() *
         solver.eigenvectors().transpose();
}

// dQ: relative Frobenius error of K^T K (form-independent: both forms share K^T K).
inline double relative_q_error(const Eigen::Matrix3d& K, const Eigen::Matrix3d& K_true) {
  const Eigen::Matrix3d Q = K.transpose() * K;
  const Eigen::Matrix3d Q_true = K_true.transpose() * K_true;
  return (Q - Q_true).norm() / Q_true.norm();
}

// Plain algebraic least squares ellipsoid fit (no noise correction), as the Li-Griffiths-style
// baseline peers use: the quadric minimising sum q(m_i)^2 over |theta| = 1, in centred and scaled
// coordinates. Returns K (symmetric form) and b, or false when the quadric is no ellipsoid.
inline bool baseline_algebraic_fit(const std::vector<Eigen::Vector3d>& samples, Eigen::Matrix3d& K,
                                   Eigen::Vector3d& b) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& m : samples) mean += m;
  mean /= static_cast<double>(samples.size());
  double spread = 0;
  for (const auto& m : samples) spread += (m - mean).squaredNorm();
  const double scale = std::sqrt(spread / static_cast<double>(samples.size()));
  Eigen::Matrix<double, 10, 10> scatter = Eigen::Matrix<double, 10, 10>::Zero();
  for (const auto& m : samples) {
    const Eigen::Vector3d x = (m - mean) / scale;
    Eigen::Matrix<double, 10, 1> row;
    row << x.x() * x.x(), x.y() * x.y(), x.z() * x.z(), std::sqrt(2.0) * x.x() * x.y(),
        std::sqrt(2.0) * x.x() * x.z(), std::sqrt(2.0) * x.y() * x.z(), x.x(), x.y(), x.z(), 1;
    scatter.selfadjointView<Eigen::Lower>().rankUpdate(row);
  }
  scatter = scatter.selfadjointView<Eigen::Lower>();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 10, 10>> solver(scatter);
  Eigen::Matrix<double, 10, 1> t = solver.eigenvectors().col(0);
  const double r2 = 1 / std::sqrt(2.0);
  Eigen::Matrix3d A;
  A << t(0), t(3) * r2, t(4) * r2, t(3) * r2, t(1), t(5) * r2, t(4) * r2, t(5) * r2, t(2);
  Eigen::Vector3d beta(t(6), t(7), t(8));
  double d = t(9);
  if (A.trace() < 0) {
    A = -A;
    beta = -beta;
    d = -d;
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> a_solver(A);
  if (!(a_solver.eigenvalues()(0) > 0)) return false;
  const Eigen::Vector3d center = -0.5 * A.inverse() * beta;
  const double level = center.dot(A * center) - d;
  if (!(level > 0)) return false;
  const Eigen::Matrix3d A_input = A / level / (scale * scale);
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> input_solver(A_input);
  K = input_solver.eigenvectors() * input_solver.eigenvalues().cwiseSqrt().asDiagonal() *
      input_solver.eigenvectors().transpose();
  b = mean + scale * center;
  return true;
}

// Reads three columns of a numeric text capture (whitespace or comma separated; lines that do
// not parse, like a header, are skipped). Columns are 0-based.
inline std::vector<Eigen::Vector3d> load_capture(const std::string& path, int column_x) {
  std::ifstream file(path);
  std::vector<Eigen::Vector3d> samples;
  std::string line;
  while (std::getline(file, line)) {
    for (char& c : line) {
      if (c == ',') c = ' ';
    }
    std::istringstream fields(line);
    std::vector<double> values;
    double value = 0;
    while (fields >> value) values.push_back(value);
    if (!fields.eof() || static_cast<int>(values.size()) < column_x + 3) continue;
    const auto first = static_cast<std::size_t>(column_x);
    samples.emplace_back(values[first], values[first + 1], values[first + 2]);
  }
  return samples;
}

}  // namespace magcal::fit::testing
