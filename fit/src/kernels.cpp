#include "kernels.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

namespace magcal::fit::detail {
namespace {

// The bodies, inlined into each version and so compiled for its instructions.

[[gnu::always_inline]] inline void within_words_body(const ResidualOf& residual,
                                                     const Eigen::Vector3d* m, std::size_t n,
                                                     double limit, std::uint64_t* words) {
  for (std::size_t begin = 0; begin < n; begin += 64) {
    *words++ = residual.within_bits(m + begin, std::min<std::size_t>(64, n - begin), limit);
  }
}

// Written out in the order Eigen's products and norms take for these fixed sizes (rows 0 and 1
// of a product left to right, row 2 as a sum split in halves; a norm's squares left to right),
// as ResidualOf::norm_of_product is, so that the compiler vectorises over samples and the bits
// are Eigen's.
[[gnu::always_inline]] inline void distances_body(const DistanceMaps& maps,
                                                  const Eigen::Vector3d* m, std::size_t n,
                                                  double* calibrated, double* raw) {
  const Eigen::Matrix3d& K = maps.K;
  const Eigen::Vector3d& b = maps.b;
  const Eigen::Vector3d& c = maps.calibrated_centre;
  const Eigen::Vector3d& r = maps.raw_centre;
  for (std::size_t j = 0; j < n; ++j) {
    const double d0 = m[j][0] - b[0];
    const double d1 = m[j][1] - b[1];
    const double d2 = m[j][2] - b[2];
    const double e0 = (K(0, 0) * d0 + K(0, 1) * d1 + K(0, 2) * d2) - c[0];
    const double e1 = (K(1, 0) * d0 + K(1, 1) * d1 + K(1, 2) * d2) - c[1];
    const double e2 = (K(2, 0) * d0 + (K(2, 1) * d1 + K(2, 2) * d2)) - c[2];
    calibrated[j] = std::sqrt(e0 * e0 + e1 * e1 + e2 * e2);
    const double f0 = m[j][0] - r[0];
    const double f1 = m[j][1] - r[1];
    const double f2 = m[j][2] - r[2];
    raw[j] = std::sqrt(f0 * f0 + f1 * f1 + f2 * f2);
  }
}

// Into copies the compiler sees are local, so that it keeps what sums it can in registers.
template <bool kScatter>
[[gnu::always_inline]] inline void moment_run_of(MomentSums& sums, ScatterSum* scatter,
                                                 const Eigen::Vector3d* m, std::size_t n,
                                                 const Eigen::Vector3d& centre, double scale) {
  MomentSums local = sums;
  ScatterSum s = kScatter ? *scatter : ScatterSum{};
  const double inverse = 1 / scale;
  for (std::size_t j = 0; j < n; ++j) {
    const Eigen::Vector3d x = (m[j] - centre) * inverse;
    if constexpr (kScatter) s.add(x);
    local.add_here(x);
  }
  sums = local;
  if constexpr (kScatter) *scatter = s;
}

[[gnu::always_inline]] inline void moment_run_body(MomentSums& sums, ScatterSum* scatter,
                                                   const Eigen::Vector3d* m, std::size_t n,
                                                   const Eigen::Vector3d& centre, double scale) {
  if (scatter != nullptr) {
    moment_run_of<true>(sums, scatter, m, n, centre, scale);
  } else {
    moment_run_of<false>(sums, scatter, m, n, centre, scale);
  }
}

// One version: each kernel's body under the function attributes ATTRIBUTES.
#define MAGCAL_KERNEL_VERSION(NAME, ATTRIBUTES)                                             \
  ATTRIBUTES void NAME##_within_words(const ResidualOf& residual, const Eigen::Vector3d* m, \
                                      std::size_t n, double limit, std::uint64_t* words) {  \
    within_words_body(residual, m, n, limit, words);                                        \
  }                                                                                         \
  ATTRIBUTES void NAME##_moment_run(MomentSums& sums, ScatterSum* scatter,                  \
                                    const Eigen::Vector3d* m, std::size_t n,                \
                                    const Eigen::Vector3d& centre, double scale) {          \
    moment_run_body(sums, scatter, m, n, centre, scale);                                    \
  }                                                                                         \
  ATTRIBUTES void NAME##_distances(const DistanceMaps& maps, const Eigen::Vector3d* m,      \
                                   std::size_t n, double* calibrated, double* raw) {        \
    distances_body(maps, m, n, calibrated, raw);                                            \
  }                                                                                         \
  constexpr Kernels NAME##_kernels{NAME##_within_words, NAME##_moment_run, NAME##_distances};

MAGCAL_KERNEL_VERSION(baseline, )
#if defined(__x86_64__) && defined(__GNUC__)
#define MAGCAL_KERNELS_X86 1
MAGCAL_KERNEL_VERSION(avx2, [[gnu::target("avx2")]])
MAGCAL_KERNEL_VERSION(avx512, [[gnu::target("avx512f,avx512vl,avx512dq")]])
#endif
#undef MAGCAL_KERNEL_VERSION

std::vector<KernelVersion> detect() {
  std::vector<KernelVersion> versions{{"baseline", baseline_kernels, true}};
#if defined(MAGCAL_KERNELS_X86)
  __builtin_cpu_init();
  versions.push_back({"avx2", avx2_kernels, __builtin_cpu_supports("avx2") != 0});
  versions.push_back({"avx512", avx512_kernels,
                      __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") &&
                          __builtin_cpu_supports("avx512dq")});
#endif
  return versions;
}

}  // namespace

std::span<const KernelVersion> kernel_versions() {
  static const std::vector<KernelVersion> versions = detect();
  return versions;
}

const Kernels& kernels() {
  static const Kernels best = [] {
    Kernels chosen = baseline_kernels;
    for (const KernelVersion& v : kernel_versions()) {
      if (v.supported) chosen = v.kernels;
    }
    return chosen;
  }();
  return best;
}

}  // namespace magcal::fit::detail
