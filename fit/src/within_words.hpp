// The outlier rounds' residual test over many samples at once, in the widest vector
// instructions the processor has. Internal to magcal_fit.
//
// Every version runs the same operations in the same order for each sample: there is no FMA
// (-ffp-contract=off), and IEEE square root and division are exact in every width. So every
// version gives the same bits, and which one runs never changes a fit.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>

#include <Eigen/Core>

#include "inliers.hpp"

namespace magcal::fit::detail {

// words[w] = residual.within_bits(m + 64 w, up to 64, limit) for the n samples m.
using WithinWords = void (*)(const ResidualOf& residual, const Eigen::Vector3d* m, std::size_t n,
                             double limit, std::uint64_t* words);

struct WithinWordsVersion {
  const char* isa;  // "baseline", "avx2", "avx512"
  WithinWords run;
  bool supported;  // by this processor
};

// Every version built in, the baseline first.
std::span<const WithinWordsVersion> within_words_versions();

// The widest version this processor supports.
void within_words(const ResidualOf& residual, const Eigen::Vector3d* m, std::size_t n,
                  double limit, std::uint64_t* words);

}  // namespace magcal::fit::detail
