// Samples the fit can go over again, in the same order, as often as it needs. Each of its
// steps (mean, scale, moment sums, every outlier round, the verification) is one pass or a few.
// Samples held in memory are the fast case. A source that reads its samples again for each
// pass (`magcal fit --low-memory` reads the file again) keeps memory flat however many there
// are: the fit then holds no per-sample state either, and gives the same result to the bit.
#pragma once

#include <cstddef>
#include <span>
#include <vector>

#include <Eigen/Core>

namespace magcal::fit {

class SamplePasses {
 public:
  // Takes one pass: consecutive runs of samples, in order, together all size() of them.
  class Visitor {
   public:
    virtual void chunk(std::span<const Eigen::Vector3d> samples) = 0;

   protected:
    ~Visitor() = default;
  };

  virtual ~SamplePasses() = default;
  virtual std::size_t size() const = 0;
  // One pass over every sample. A source that cannot give the same samples again (its file
  // changed or cannot be read) throws; the fit lets that through.
  virtual void pass(Visitor& visitor) const = 0;
  // The samples, when they are held in memory: the fit then keeps one residual per sample
  // between the steps of an outlier round instead of computing it again. Null otherwise.
  virtual const std::vector<Eigen::Vector3d>* in_memory() const { return nullptr; }
};

// Samples held in a vector (not copied: the vector must outlive this).
class SampleVector final : public SamplePasses {
 public:
  explicit SampleVector(const std::vector<Eigen::Vector3d>& samples) : samples_(samples) {}
  std::size_t size() const override { return samples_.size(); }
  void pass(Visitor& visitor) const override {
    if (!samples_.empty()) visitor.chunk(samples_);
  }
  const std::vector<Eigen::Vector3d>* in_memory() const override { return &samples_; }

 private:
  const std::vector<Eigen::Vector3d>& samples_;
};

// One pass calling each(i, m) for every sample m, i its 0-based index.
template <typename Each>
void for_each_sample(const SamplePasses& samples, Each&& each) {
  struct Adapter final : SamplePasses::Visitor {
    explicit Adapter(Each& e) : each(e) {}
    void chunk(std::span<const Eigen::Vector3d> run) override {
      for (const Eigen::Vector3d& m : run) each(next++, m);
    }
    Each& each;
    std::size_t next = 0;
  };
  Adapter adapter(each);
  samples.pass(adapter);
}

}  // namespace magcal::fit
