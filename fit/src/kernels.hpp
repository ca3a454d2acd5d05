// The O(N) loops over samples in memory, compiled once per instruction set from one body each
// and picked at run time for the widest vector instructions the processor has. Internal to
// magcal_fit.
//
// Every version runs the same operations in the same order for each sample: there is no FMA
// (-ffp-contract=off), and IEEE square root, division and products are exact in every width.
// So every version gives the same bits, and which one runs never changes a fit.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>

#include <Eigen/Core>

#include "ellipsoid_als.hpp"
#include "inliers.hpp"
#include "scatter_sum.hpp"

namespace magcal::fit::detail {

struct Kernels {
  // words[w] = residual.within_bits(m + 64 w, up to 64, limit) for the n samples m.
  void (*within_words)(const ResidualOf& residual, const Eigen::Vector3d* m, std::size_t n,
                       double limit, std::uint64_t* words);
  // sums (and scatter, when not null) += the moments of x = (m[j] - centre) / scale, j < n, in
  // order, each as MomentSums::add and ScatterSum::add take it. scale must be a power of two:
  // the loop multiplies by its inverse, which is then the division's bits.
  void (*moment_run)(MomentSums& sums, ScatterSum* scatter, const Eigen::Vector3d* m, std::size_t n,
                     const Eigen::Vector3d& centre, double scale);
};

struct KernelVersion {
  const char* isa;  // "baseline", "avx2", "avx512"
  Kernels kernels;
  bool supported;  // by this processor
};

// Every version built in, the baseline first.
std::span<const KernelVersion> kernel_versions();

// The widest version this processor supports.
const Kernels& kernels();

}  // namespace magcal::fit::detail
