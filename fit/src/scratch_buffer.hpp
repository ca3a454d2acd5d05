// Scratch space of one double per sample, left uninitialised and, when large, on transparent
// huge pages. Internal to magcal_fit.
//
// Why: the outlier rounds' residuals at 1e6 samples are 8 MB of fresh memory. As a
// std::vector it was zero-filled first (a pass of its own), and in this project's VM every
// first touch of a 4 KiB page is a fault: perf of a 1e6-line `magcal fit` put 10 % of the
// process there. Every element is written before it is read (absolute_residuals).
#pragma once

#include <cstddef>
#include <memory>
#include <span>

namespace magcal::fit::detail {

class ScratchBuffer {
 public:
  explicit ScratchBuffer(std::size_t count);

  std::span<double> values() { return {data_.get(), count_}; }
  std::span<const double> values() const { return {data_.get(), count_}; }
  std::size_t size() const { return count_; }

 private:
  struct Free {
    void operator()(double* p) const;
  };
  std::unique_ptr<double[], Free> data_;
  std::size_t count_ = 0;
};

}  // namespace magcal::fit::detail
