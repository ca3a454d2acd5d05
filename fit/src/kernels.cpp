#include "kernels.hpp"

#include <algorithm>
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
  constexpr Kernels NAME##_kernels{NAME##_within_words, NAME##_moment_run};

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
