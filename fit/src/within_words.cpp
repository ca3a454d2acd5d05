#include "within_words.hpp"

#include <algorithm>
#include <vector>

namespace magcal::fit::detail {
namespace {

// One body for every version: inlined into each, it is compiled for that version's
// instructions.
[[gnu::always_inline]] inline void within_words_body(const ResidualOf& residual,
                                                     const Eigen::Vector3d* m, std::size_t n,
                                                     double limit, std::uint64_t* words) {
  for (std::size_t begin = 0; begin < n; begin += 64) {
    *words++ = residual.within_bits(m + begin, std::min<std::size_t>(64, n - begin), limit);
  }
}

void baseline(const ResidualOf& residual, const Eigen::Vector3d* m, std::size_t n, double limit,
              std::uint64_t* words) {
  within_words_body(residual, m, n, limit, words);
}

#if defined(__x86_64__) && defined(__GNUC__)
#define MAGCAL_WITHIN_WORDS_X86 1
[[gnu::target("avx2")]] void avx2(const ResidualOf& residual, const Eigen::Vector3d* m,
                                  std::size_t n, double limit, std::uint64_t* words) {
  within_words_body(residual, m, n, limit, words);
}

[[gnu::target("avx512f,avx512vl,avx512dq")]] void avx512(const ResidualOf& residual,
                                                          const Eigen::Vector3d* m,
                                                          std::size_t n, double limit,
                                                          std::uint64_t* words) {
  within_words_body(residual, m, n, limit, words);
}
#endif

std::vector<WithinWordsVersion> detect() {
  std::vector<WithinWordsVersion> versions{{"baseline", baseline, true}};
#if defined(MAGCAL_WITHIN_WORDS_X86)
  __builtin_cpu_init();
  versions.push_back({"avx2", avx2, __builtin_cpu_supports("avx2") != 0});
  versions.push_back({"avx512", avx512,
                      __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") &&
                          __builtin_cpu_supports("avx512dq")});
#endif
  return versions;
}

}  // namespace

std::span<const WithinWordsVersion> within_words_versions() {
  static const std::vector<WithinWordsVersion> versions = detect();
  return versions;
}

void within_words(const ResidualOf& residual, const Eigen::Vector3d* m, std::size_t n,
                  double limit, std::uint64_t* words) {
  static const WithinWords best = [] {
    WithinWords run = baseline;
    for (const WithinWordsVersion& v : within_words_versions()) {
      if (v.supported) run = v.run;
    }
    return run;
  }();
  best(residual, m, n, limit, words);
}

}  // namespace magcal::fit::detail
