// fit_calibration: robust ALS ellipsoid fit, jackknife standard deviations, verdict.
// The method and every threshold are described in fit/README.md.
#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <initializer_list>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "ellipsoid_als.hpp"
#include "fit_internal.hpp"
#include "kernels.hpp"
#include "magcal/fit/fit.hpp"
#include "scatter_sum.hpp"
#include "sphere_internal.hpp"
#include "verdict.hpp"

namespace magcal::fit {
namespace {

using detail::k_from_a;
using detail::mean_radius;
using detail::MomentSums;

// Fewest samples per model: about 2.5x the parameter count (offset 4, diagonal 6, full 9), so
// that the noise variance and the jackknife replicates (each drops 1/32 of the samples) are
// still over-determined.
constexpr std::size_t kMinSamplesOffset = 10;
constexpr std::size_t kMinSamplesDiagonal = 16;
constexpr std::size_t kMinSamplesFull = 24;

// Samples whose spread across their thinnest direction is below this share of the widest spread
// lie on a plane (or a line). Even 12-bit quantisation (1 count in ~1000) makes real 3-D data
// thicker than this, so only truly flat data is refused; thin but real data goes on to a `poor`
// verdict instead.
constexpr double kDegenerateSpreadRatio = 1e-3;

// Outlier rejection: a sample is an outlier when its approximate geometric distance from the
// ellipsoid exceeds kOutlierThreshold robust standard deviations (1.4826 * median |d|, the MAD
// scale of a normal distribution). 5 sigma keeps 99.99994 % of Gaussian noise.
constexpr double kOutlierThreshold = 5.0;
constexpr double kMadToSigma = 1.4826;
// The first robust pass keeps this share of samples closest to the all-samples fit, so that a
// few percent of gross outliers cannot drag the starting point.
constexpr double kFirstPassKeep = 0.75;
constexpr int kMaxOutlierIterations = 10;
// Robust start: one gross sample (1e10, or a line far off the sphere) would dominate the mean,
// the RMS scale and the quartic moments of the first fit, before any round could drop it. So
// the start leaves out samples beyond kBulkRadii robust radii from a robust centre: the
// coordinate-wise median, the radius the 75 % quantile of the distances from it (a quantile
// range, as the MAD: Rousseeuw & Croux, "Alternatives to the median absolute deviation", JASA
// 88, 1993), both of at most kBulkSubsample samples spread evenly over the input: the centre
// need only lie in the bulk, and 1024 keep the start's cost within 1 % of the fit at 1e5.
// Measured, the farthest sample lies within 1.5 such radii on both public captures, spheres,
// 30-60 degree caps and ellipsoids of axis ratio up to 10, and within 3.0 with 2 % of samples
// moved by 0.3-1.5 field radii: clean data lose nothing. The rounds judge every sample against
// the fit again, so a sample left out here comes back when it lies on the ellipsoid.
constexpr std::size_t kBulkSubsample = 1024;
constexpr double kBulkQuantile = 0.75;
constexpr double kBulkRadii = 10.0;

// Delete-a-group jackknife replicates (fewer when there are fewer samples: delete-one).
constexpr std::size_t kJackknifeGroups = 32;

// Automatic model: a simpler model may need at most this much more estimated noise than the
// richest model that fitted (misfit below ~1/3 of the noise, added in quadrature).
constexpr double kReducedNoiseRatio = 1.05;
// Automatic model, nested-model test: a simpler model is accepted only when none of its b, K and
// field_radius entries is further than this many of the reference's jackknife stddevs from the
// reference's estimate. Under the simpler model the difference has a stddev below the
// reference's (Hausman), so 3 rejects a true simpler model in well under 1 % of fits per entry,
// while a bias of 3 stddevs is caught.
constexpr double kNestedZ = 3.0;

using detail::fixed;

// x = (m - center) / scale: the moments of O(1) coordinates stay well conditioned. scale is a
// power of two (scale_near), so the division is exact and the passes' product by its inverse
// gives the same bits.
struct Scaling {
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  double scale = 1;
};

// The power of two at or above the RMS distance `rms` and below twice it (the scaled
// coordinates' RMS in [0.5, 1)); `rms` itself when it is no positive finite number, for the
// range check to refuse.
double scale_near(double rms) {
  if (!(rms > 0) || !std::isfinite(rms)) return rms;
  int exponent = 0;
  std::frexp(rms, &exponent);
  return std::ldexp(1.0, exponent);
}

// An ellipsoid (m - b)^T A (m - b) = 1 in input units.
struct InputEllipsoid {
  Eigen::Matrix3d A = Eigen::Matrix3d::Identity();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  double noise_sigma = 0;     // input units
  double noise_variance = 0;  // scaled units (root-search hint for related data)
};

struct Solved {
  std::optional<InputEllipsoid> ellipsoid;
  FitRefusal refusal;
};

Solved solve_moments(const MomentSums& moments, Model model, const Scaling& scaling,
                     std::optional<double> noise_hint) {
  Solved out;
  const detail::AlsOutcome als = detail::solve_als(moments, model, noise_hint);
  if (!als.solution) {
    out.refusal = {RefusalCode::numerical_failure,
                   als.failure == detail::AlsFailure::no_noise_root
                       ? "the noise-corrected scatter matrix never became singular: no noise "
                         "level explains these samples as an ellipsoid"
                       : "the eigenvalue solver failed on the scatter matrix"};
    return out;
  }
  const auto ellipsoid = detail::quadric_to_ellipsoid(*als.solution);
  if (!ellipsoid) {
    out.refusal = {RefusalCode::not_an_ellipsoid,
                   "the best-fitting quadric is not an ellipsoid (the samples do not surround a "
                   "centre, or they are too noisy or too few in some direction)"};
    return out;
  }
  InputEllipsoid e;
  e.A = ellipsoid->A / (scaling.scale * scaling.scale);
  e.b = scaling.center + scaling.scale * ellipsoid->center;
  e.noise_variance = als.solution->noise_variance;
  e.noise_sigma = scaling.scale * std::sqrt(std::max(0.0, als.solution->noise_variance));
  if (!e.A.allFinite() || !e.b.allFinite() || !std::isfinite(e.noise_sigma)) {
    out.refusal = {RefusalCode::numerical_failure, "the fitted ellipsoid is not finite"};
    return out;
  }
  out.ellipsoid = e;
  return out;
}

// The jackknife group of sample i of `count`: contiguous stretches of the input order (a block
// jackknife), so a group's moment sums are complete once the stream has passed it and a
// replicate is the total minus one group. Real captures' errors are correlated in time — on
// 40-degree caps of the public ck-explorer capture, thinning to every 4th sample left b's error
// unchanged while a jackknife over hash-assigned groups doubled its stddev, and that stddev was
// 4-8x smaller than a jackknife over stretches of time (bench/fit/cap_jackknife.py,
// fit/README.md "Prior"). Leaving out a stretch takes its correlated error with it; for
// independent samples any fixed partition serves alike. Computed, not stored: a table of it
// was 4 bytes per sample.
std::size_t group_of(std::size_t i, std::size_t count, std::size_t groups) {
  return groups <= 1 ? 0 : i * groups / count;
}

// The first sample of group g (the smallest i with group_of(i) == g); count for g == groups.
std::size_t group_begin(std::size_t g, std::size_t count, std::size_t groups) {
  return groups <= 1 ? (g == 0 ? 0 : count) : (g * count + groups - 1) / groups;
}

// Walks the groups along a pass: the group of each index, in increasing order, without a
// division per sample.
class GroupWalk {
 public:
  GroupWalk(std::size_t count, std::size_t groups)
      : count_(count), groups_(groups), end_(group_begin(1, count, groups)) {}
  std::size_t group_at(std::size_t i) {
    while (i >= end_ && group_ + 1 < groups_) end_ = group_begin(++group_ + 1, count_, groups_);
    return group_;
  }

 private:
  std::size_t count_;
  std::size_t groups_;
  std::size_t group_ = 0;
  std::size_t end_;
};

MomentSums total_of(const std::vector<MomentSums>& groups) {
  MomentSums total;
  for (const auto& g : groups) total += g;
  return total;
}

// The samples the robust start looks at: at most kBulkSubsample, evenly spaced in input order,
// their indices depending on the count only. Samples in memory are picked where they lie;
// samples read again are picked in the sum's pass (no pass more).
class Subsample {
 public:
  explicit Subsample(std::size_t count) : stride_((count + kBulkSubsample - 1) / kBulkSubsample) {}
  void see(std::size_t i, const Eigen::Vector3d& m) {
    if (i != next_) return;
    picked_.push_back(m);
    next_ += stride_;
  }
  const std::vector<Eigen::Vector3d>& of(const SamplePasses& samples) {
    if (const auto* held = samples.in_memory(); held != nullptr && picked_.empty()) {
      for (std::size_t i = 0; i < held->size(); i += stride_) picked_.push_back((*held)[i]);
    }
    return picked_;
  }

 private:
  std::size_t stride_;
  std::size_t next_ = 0;
  std::vector<Eigen::Vector3d> picked_;
};

// The sum of the samples: the mean's pass, which also shows whether any sample is NaN or Inf
// (either makes the sum so). Picks `subsample` from samples read again.
Eigen::Vector3d sum_of(const SamplePasses& samples, Subsample* subsample = nullptr) {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  if (subsample != nullptr && samples.in_memory() == nullptr) {
    for_each_sample(samples, [&](std::size_t i, const Eigen::Vector3d& m) {
      sum += m;
      subsample->see(i, m);
    });
  } else {
    for_each_sample(samples, [&sum](std::size_t, const Eigen::Vector3d& m) { sum += m; });
  }
  return sum;
}

// The 0-based index of the first sample that is not finite, if any.
std::optional<std::size_t> first_non_finite(const SamplePasses& samples) {
  std::optional<std::size_t> first;
  for_each_sample(samples, [&first](std::size_t i, const Eigen::Vector3d& m) {
    if (!first && !m.allFinite()) first = i;
  });
  return first;
}

// The samples the fit starts from: all, or those near the bulk (kBulkRadii), with their count
// and sum.
struct Kept {
  detail::Inliers kept = detail::Inliers::all();
  bool trimmed = false;
  std::size_t count = 0;
  Eigen::Vector3d total = Eigen::Vector3d::Zero();
};

// The robust centre and kBulkRadii robust radii of finite samples (see kBulkRadii), nullopt
// when three quarters or more of the subsample is one point (the median is that point and the
// 75 % quantile of the distances 0: no radius to judge by). The subsample's indices depend on
// the count only, so samples read again give the same figures.
std::optional<std::pair<Eigen::Vector3d, double>> bulk_of(const SamplePasses& samples,
                                                          Subsample& subsample) {
  const std::vector<Eigen::Vector3d>& picked = subsample.of(samples);
  if (picked.empty()) return std::nullopt;
  std::vector<double> work(picked.size());
  const auto select = [&work](std::size_t k) {
    std::nth_element(work.begin(), work.begin() + static_cast<std::ptrdiff_t>(k), work.end());
    return work[k];
  };
  Eigen::Vector3d centre;
  for (int c = 0; c < 3; ++c) {
    for (std::size_t j = 0; j < picked.size(); ++j) work[j] = picked[j](c);
    centre(c) = select((work.size() - 1) / 2);
  }
  for (std::size_t j = 0; j < picked.size(); ++j) work[j] = (picked[j] - centre).squaredNorm();
  const double radius = std::sqrt(
      select(static_cast<std::size_t>(kBulkQuantile * static_cast<double>(work.size() - 1))));
  if (!(radius > 0)) return std::nullopt;
  return std::pair{centre, kBulkRadii * radius};
}

// The samples `kept` holds: their mean and their RMS distance from it.
Scaling scaling_of(const SamplePasses& samples, const Kept& kept) {
  Scaling s;
  s.center = kept.total;
  s.center /= static_cast<double>(kept.count);
  double sum = 0;
  for_each_sample(samples, [&](std::size_t i, const Eigen::Vector3d& m) {
    if (kept.kept.contains(i, m)) sum += (m - s.center).squaredNorm();
  });
  s.scale = scale_near(std::sqrt(sum / static_cast<double>(kept.count)));
  return s;
}

// The samples the fit starts from and their scaling, of finite samples whose sum_of is
// `total`: all of them unless a `subsample` is given (outlier rejection) and some lie far from
// the bulk. The scaling's pass over all samples also counts those, so clean samples take no
// pass more than before the trim.
std::pair<Kept, Scaling> start_of(const SamplePasses& samples, const Eigen::Vector3d& total,
                                  Subsample* subsample) {
  Kept all;
  all.count = samples.size();
  all.total = total;
  const auto bulk = subsample != nullptr ? bulk_of(samples, *subsample) : std::nullopt;
  Scaling s;
  s.center = total;
  s.center /= static_cast<double>(samples.size());
  double sum = 0;
  std::size_t outside = 0;
  if (bulk) {
    const double limit = bulk->second * bulk->second;
    for_each_sample(samples, [&](std::size_t, const Eigen::Vector3d& m) {
      sum += (m - s.center).squaredNorm();
      if (!((m - bulk->first).squaredNorm() <= limit)) ++outside;
    });
  } else {
    for_each_sample(samples, [&](std::size_t, const Eigen::Vector3d& m) {
      sum += (m - s.center).squaredNorm();
    });
  }
  if (outside == 0) {
    s.scale = scale_near(std::sqrt(sum / static_cast<double>(samples.size())));
    return {all, s};
  }
  Kept near;
  near.kept = detail::Inliers::near(bulk->first, bulk->second);
  near.trimmed = true;
  for_each_sample(samples, [&](std::size_t i, const Eigen::Vector3d& m) {
    if (!near.kept.contains(i, m)) return;
    ++near.count;
    near.total += m;
  });
  return {near, scaling_of(samples, near)};
}

// The scaled coordinates and the per-group moment sums of all samples: where every model's
// robust fit starts, so the automatic walk over three models makes them once. Nothing here is
// random (the groups are stretches of time): the same samples give the same fit.
struct StartingMoments {
  Scaling scaling;
  std::vector<MomentSums> groups;  // of the kept samples
  detail::Inliers kept = detail::Inliers::all();
  bool trimmed = false;
  std::size_t kept_count = 0;
};

// The starting moment sums of the kept samples in the coordinates of `scaling` (each group's
// samples added in their order), with the scatter matrix of those coordinates when
// `covariance` is not null: the input check's last pass is the fit's first.
StartingMoments starting_moments(const SamplePasses& samples, const Kept& kept,
                                 const Scaling& scaling, Eigen::Matrix3d* covariance = nullptr) {
  StartingMoments start;
  start.scaling = scaling;
  start.kept = kept.kept;
  start.trimmed = kept.trimmed;
  start.kept_count = kept.count;
  const std::size_t n = samples.size();
  start.groups.resize(std::min(kJackknifeGroups, n));
  GroupWalk walk(n, start.groups.size());
  detail::ScatterSum scatter;
  const auto add = [&](std::size_t i, const Eigen::Vector3d& m) {
    const Eigen::Vector3d x = (m - scaling.center) / scaling.scale;
    if (covariance != nullptr) scatter.add(x);
    start.groups[walk.group_at(i)].add(x);
  };
  if (const auto* held = samples.in_memory(); held != nullptr && kept.kept.selects_all()) {
    for (std::size_t g = 0; g < start.groups.size(); ++g) {
      const std::size_t begin = group_begin(g, n, start.groups.size());
      const std::size_t end = group_begin(g + 1, n, start.groups.size());
      detail::kernels().moment_run(start.groups[g], covariance != nullptr ? &scatter : nullptr,
                                   held->data() + begin, end - begin, scaling.center,
                                   scaling.scale);
    }
  } else {
    kept.kept.for_each_in(samples, add);
  }
  if (covariance != nullptr) *covariance = scatter.mirrored();
  return start;
}

// The probe the rounds are judged by: kProbe samples, one at a jittered place in each of
// kProbe equal stretches of the input (a fixed hash of the stretch's number), so that its
// indices depend on the count only and a fault that repeats every few samples cannot line up
// with it as it could with even spacing. All samples when there are at most 2 kProbe. The
// first round fits the probe's closest 75 %: with 4096 samples that start was rough enough
// that on 60-degree caps with 2 % outliers the rounds settled on a selection with 17 % more
// K error (fit_accuracy_test), with 16384 on the same one as from all samples. The later
// rounds' cut comes from every kCutStride-th probe sample: the median of 4096 |residuals| has
// a relative standard error of ~1.8 %, so a 5-sigma cut moves by ~0.09 sigma, deciding only
// for samples that close to it.
constexpr std::size_t kProbe = 16384;
constexpr std::size_t kCutStride = 4;

// The probe's sample indices, in order. All samples hold none; a subsample holds only each
// stretch's jitter, 32 bits (a stretch is n / kProbe samples), and finds the stretch's start
// when asked: a 1e5-line fit touched 16 pages fewer than with the indices stored whole.
class ProbeIndex {
 public:
  explicit ProbeIndex(std::size_t n) : n_(n) {
    if (n <= 2 * kProbe) return;
    jitter_.reserve(kProbe);
    for (std::size_t j = 0; j < kProbe; ++j) {
      // splitmix64 of j: a fixed jitter within the stretch.
      std::uint64_t z = (j + 1) * 0x9E3779B97F4A7C15ull;
      z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
      z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
      z ^= z >> 31;
      jitter_.push_back(static_cast<std::uint32_t>(z % (begin(j + 1) - begin(j))));
    }
  }

  std::size_t size() const { return jitter_.empty() ? n_ : kProbe; }
  std::size_t operator[](std::size_t j) const {
    return jitter_.empty() ? j : begin(j) + jitter_[j];
  }

 private:
  std::size_t begin(std::size_t j) const { return j * n_ / kProbe; }

  std::size_t n_;
  std::vector<std::uint32_t> jitter_;  // empty: every sample
};

// The outlier rounds' state: the per-group moment sums of the selected samples in fixed scaled
// coordinates and the selection. A round takes its cut from the probe's residuals under the
// round's ellipsoid, then makes the new selection in one pass over the samples: residual, side
// and the moment update of a sample that changed side together, so no residual is kept.
// Changing the selection adds or removes single samples, so a round costs O(changed samples)
// in moment updates. Samples in memory keep the selection as a mask; samples read again keep
// the rule that made it (Inliers), so memory stays flat and every number is the same.
class OutlierRounds {
 public:
  OutlierRounds(const SamplePasses& samples, const StartingMoments& start)
      : samples_(samples),
        held_(samples.in_memory()),
        scaling_(start.scaling),
        sums_(start.groups),
        selected_count_(start.kept_count),
        residual_(Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero()),
        probe_index_(samples.size()),
        start_kept_(start.kept),
        selection_(start.kept) {
    const ProbeIndex& picked = probe_index_;
    // Once, not grown by doubling: the copies and the pages of the outgrown arrays were a
    // third of a round's page faults.
    work_.reserve(picked.size());
    if (held_ != nullptr) {
      const std::size_t n = held_->size();
      if (start.trimmed) {
        mask_.assign((n + 63) / 64, 0);
        for (std::size_t i = 0; i < n; ++i) {
          if (start.kept.contains(i, (*held_)[i])) mask_[i / 64] |= bit_of(i);
        }
      } else {
        // Every sample: whole words, and the last one's bits up to n.
        mask_.assign((n + 63) / 64, ~std::uint64_t{0});
        if (n % 64 != 0) mask_.back() = bit_of(n) - 1;
      }
      next_.assign(mask_.size(), 0);
    } else {
      probe_.reserve(picked.size());
      std::size_t next = 0;
      for_each_sample(samples, [&](std::size_t i, const Eigen::Vector3d& m) {
        if (next < picked.size() && picked[next] == i) {
          probe_.push_back(m);
          ++next;
        }
      });
    }
  }

  // Measures probe residuals under `e`, for kth(), and takes `e` for propose().
  // `whole`: all of the probe, else every kCutStride-th sample of a probe that is a subsample.
  void measure(const InputEllipsoid& e, bool whole) {
    residual_ = detail::ResidualOf(e.A, e.b);
    const std::size_t stride = whole || !probe_is_subsample() ? 1 : kCutStride;
    work_.clear();
    for (std::size_t j = 0; j < probe_index_.size(); j += stride) {
      work_.push_back(residual_(probe_sample(j)));
    }
  }

  bool probe_is_subsample() const { return probe_index_.size() < samples_.size(); }

  // The moment sums of the probe's samples of the start's selection with residual <= limit
  // under the ellipsoid measured.
  MomentSums probe_moments(double limit) const {
    MomentSums sums;
    for (std::size_t j = 0; j < probe_index_.size(); ++j) {
      const Eigen::Vector3d& m = probe_sample(j);
      if (start_kept_.contains(probe_index_[j], m) && residual_(m) <= limit) {
        sums.add((m - scaling_.center) / scaling_.scale);
      }
    }
    return sums;
  }

  // The k-th smallest (0-based) residual of all n, estimated by the probe's residual of the
  // same rank share (exact when the probe holds every sample).
  double kth(std::size_t k) {
    const std::size_t j = k * work_.size() / samples_.size();
    const auto at = work_.begin() + static_cast<std::ptrdiff_t>(j);
    std::nth_element(work_.begin(), at, work_.end());
    return *at;
  }

  // The selection of the samples with residual <= limit, made beside the current one.
  struct Proposal {
    std::vector<MomentSums> groups;
    std::size_t kept = 0;
    std::size_t changed = 0;
    double limit = 0;
  };

  Proposal propose(double limit) {
    Proposal p{sums_, 0, 0, limit};
    if (held_ != nullptr) {
      propose_held(p, limit);
    } else {
      const std::size_t n = samples_.size();
      const std::size_t groups = sums_.size();
      for_each_sample(samples_, [&](std::size_t i, const Eigen::Vector3d& m) {
        const bool was = selection_.contains(i, m);
        const bool in = residual_(m) <= limit;
        p.kept += in ? 1 : 0;
        if (in == was) return;
        ++p.changed;
        p.groups[group_of(i, n, groups)].add((m - scaling_.center) / scaling_.scale,
                                             in ? 1.0 : -1.0);
      });
    }
    return p;
  }

  // Makes a proposal, the latest one, the selection.
  void accept(Proposal&& p);

  const std::vector<MomentSums>& groups() const { return sums_; }
  std::size_t selected_count() const { return selected_count_; }
  detail::Inliers selection() const;

 private:
  // propose for samples in memory: a block of words of 64 samples at a time, their bits first,
  // then only the samples that changed side (few, after the first rounds), in increasing order.
  // The block is still in the cache for the second look.
  void propose_held(Proposal& p, double limit) {
    const Eigen::Vector3d* data = held_->data();
    const std::size_t n = held_->size();
    const std::size_t groups = sums_.size();
    const std::size_t words = mask_.size();
    for (std::size_t first = 0; first < words; first += kBlockWords) {
      const std::size_t last = std::min(words, first + kBlockWords);
      const std::size_t end = std::min(n, last * 64);
      detail::kernels().within_words(residual_, data + first * 64, end - first * 64, limit,
                                     next_.data() + first);
      for (std::size_t word = first; word < last; ++word) {
        const std::uint64_t in = next_[word];
        p.kept += static_cast<std::size_t>(std::popcount(in));
        for (std::uint64_t rest = in ^ mask_[word]; rest != 0; rest &= rest - 1) {
          const std::size_t i = word * 64 + static_cast<std::size_t>(std::countr_zero(rest));
          ++p.changed;
          p.groups[group_of(i, n, groups)].add((data[i] - scaling_.center) / scaling_.scale,
                                               (in & bit_of(i)) != 0 ? 1.0 : -1.0);
        }
      }
    }
  }

  // The probe's j-th sample: samples in memory are read where they lie (a copy of the probe
  // was 96 pages for 16384 samples, 0.8 ms of page faults in this VM), others were kept.
  const Eigen::Vector3d& probe_sample(std::size_t j) const {
    return held_ != nullptr ? (*held_)[probe_index_[j]] : probe_[j];
  }

  static std::uint64_t bit_of(std::size_t i) { return std::uint64_t{1} << (i % 64); }
  // 4096 samples (96 KiB) a block.
  static constexpr std::size_t kBlockWords = 64;

  const SamplePasses& samples_;
  const std::vector<Eigen::Vector3d>* held_;
  Scaling scaling_;
  std::vector<MomentSums> sums_;
  std::size_t selected_count_;
  detail::ResidualOf residual_;         // of the latest ellipsoid measured
  std::vector<Eigen::Vector3d> probe_;  // samples read again: the probe's samples
  ProbeIndex probe_index_;
  detail::Inliers start_kept_;  // the start's selection
  std::vector<double> work_;    // the probe's residuals
  // Samples in memory: the selection and the proposal's (bit i % 64 of word i / 64).
  std::vector<std::uint64_t> mask_;
  std::vector<std::uint64_t> next_;
  // Samples read again: the selection's rule.
  detail::Inliers selection_ = detail::Inliers::all();
};

void OutlierRounds::accept(Proposal&& p) {
  sums_ = std::move(p.groups);
  selected_count_ = p.kept;
  if (held_ != nullptr) {
    mask_.swap(next_);
  } else {
    selection_ = detail::Inliers::within(residual_, p.limit);
  }
}

detail::Inliers OutlierRounds::selection() const {
  if (held_ == nullptr) return selection_;
  // All set, then the few samples left out cleared: a bit at a time through vector<bool>'s
  // proxies was 1e6 instructions at 1e5 samples.
  const std::size_t n = held_->size();
  std::vector<bool> mask(n, true);
  for (std::size_t w = 0; w < mask_.size(); ++w) {
    const std::size_t first = 64 * w;
    const std::uint64_t valid = n - first >= 64 ? ~std::uint64_t{0} : bit_of(n - first) - 1;
    for (std::uint64_t out = ~mask_[w] & valid; out != 0; out &= out - 1) {
      mask[first + static_cast<std::size_t>(std::countr_zero(out))] = false;
    }
  }
  return detail::Inliers::of_mask(std::move(mask));
}

struct RobustFit {
  InputEllipsoid ellipsoid;
  std::vector<MomentSums> groups;  // moment sums of the inliers per jackknife group
  detail::Inliers inliers;
  std::size_t inlier_count = 0;
  Scaling scaling;
};

struct RobustOutcome {
  std::optional<RobustFit> fit;
  FitRefusal refusal;
};

// Fit, then repeatedly: residuals of all samples, drop those beyond kOutlierThreshold robust
// sigmas, refit on the rest, until the set is stable.
RobustOutcome robust_fit(const SamplePasses& samples, Model model, const FitOptions& options,
                         const StartingMoments& start) {
  RobustOutcome out;
  const Scaling& scaling = start.scaling;
  Solved first = solve_moments(total_of(start.groups), model, scaling, std::nullopt);
  if (!options.reject_outliers) {
    if (!first.ellipsoid) {
      out.refusal = first.refusal;
      return out;
    }
    out.fit = RobustFit{*first.ellipsoid, start.groups, start.kept, start.kept_count, scaling};
    return out;
  }
  std::optional<InputEllipsoid> current = first.ellipsoid;
  bool current_is_model = current.has_value();
  if (!current && model != Model::offset) {
    // Gross outliers can spoil the quadric; a sphere is a sturdier starting point.
    current = solve_moments(total_of(start.groups), Model::offset, scaling, std::nullopt).ellipsoid;
  }
  if (!current) {
    out.refusal = first.refusal;
    return out;
  }
  const std::size_t minimum = min_samples(model);
  const std::size_t n = samples.size();
  OutlierRounds rounds(samples, start);
  // The fit that belongs to the selection held in `rounds`, once have_fit. A value and a flag,
  // not an optional: GCC 12 for aarch64 takes the optional's copy for a read of uninitialised
  // memory (-Wmaybe-uninitialized, a false positive) and a -Werror build stops.
  InputEllipsoid fitted = *current;
  bool have_fit = current_is_model;
  bool judged_by_probe = false;  // `current` is the probe's fit, not the selection's
  for (int iteration = 0; iteration < kMaxOutlierIterations; ++iteration) {
    rounds.measure(*current, iteration == 0);
    double limit = 0;
    if (iteration == 0) {
      const auto keep = static_cast<std::size_t>(kFirstPassKeep * static_cast<double>(n));
      limit = rounds.kth(std::max<std::size_t>(keep, 1) - 1);
      // The first round only finds an ellipsoid the gross samples cannot drag, to judge the
      // next round by: when the probe is a true subsample, the fit of its samples within the
      // cut serves, without a pass over all samples (and without removing a quarter of them
      // from the sums to add most back in the next round).
      if (rounds.probe_is_subsample()) {
        const MomentSums probe = rounds.probe_moments(limit);
        if (probe.count >= static_cast<double>(minimum)) {
          Solved rough = solve_moments(probe, model, scaling, std::nullopt);
          if (rough.ellipsoid) {
            current = rough.ellipsoid;
            judged_by_probe = true;
            continue;
          }
        }
      }
    } else {
      // Scale floor: exact (noise-free) data must not lose samples to rounding.
      const double floor = 1e-9 * mean_radius(current->A);
      const double sigma = std::max(kMadToSigma * rounds.kth(n / 2), floor);
      limit = kOutlierThreshold * sigma;
    }
    OutlierRounds::Proposal next = rounds.propose(limit);
    if (next.kept < minimum) break;
    if (judged_by_probe && next.changed == 0 && have_fit) {
      // Nothing changed side under the probe's ellipsoid: the selection's own fit judges next.
      judged_by_probe = false;
      current = fitted;
      continue;
    }
    if (iteration > 0 && next.changed == 0 && have_fit) break;
    Solved refit = solve_moments(total_of(next.groups), model, scaling, std::nullopt);
    if (!refit.ellipsoid) {
      if (have_fit) break;  // keep the last good selection and its fit
      out.refusal = refit.refusal;
      return out;
    }
    rounds.accept(std::move(next));
    judged_by_probe = false;
    current = refit.ellipsoid;
    fitted = *refit.ellipsoid;
    have_fit = true;
  }
  if (!have_fit) {
    out.refusal = first.refusal;
    return out;
  }
  out.fit =
      RobustFit{fitted, rounds.groups(), rounds.selection(), rounds.selected_count(), scaling};
  return out;
}

using Candidate = detail::ModelFit;

struct CandidateOutcome {
  std::optional<Candidate> candidate;
  FitRefusal refusal;
};

template <typename Derived>
double largest_abs(const Eigen::MatrixBase<Derived>& m) {
  return m.cwiseAbs().maxCoeff();
}

// Step: the jackknife spread of K, b and field_radius over delete-a-group replicates of the
// inliers' moment sums: var = (G-1)/G * sum (theta_g - mean)^2.
struct Spread {
  Eigen::Matrix3d K_stddev = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b_stddev = Eigen::Vector3d::Zero();
  double radius_stddev = 0;
  int replicates = 0;  // replicates that gave an ellipsoid
  int failures = 0;    // replicates that did not
};

std::optional<Spread> jackknife(const RobustFit& fit, const InputEllipsoid& e, Model model,
                                Form form, double target) {
  const MomentSums total = total_of(fit.groups);
  std::vector<Eigen::Matrix3d> replicate_K;
  std::vector<Eigen::Vector3d> replicate_b;
  std::vector<double> replicate_radius;
  Spread spread;
  for (const MomentSums& group : fit.groups) {
    if (group.count == 0) continue;  // an empty group repeats the full estimate
    MomentSums replicate = total;
    replicate -= group;
    Solved rep = solve_moments(replicate, model, fit.scaling, e.noise_variance);
    std::optional<Eigen::Matrix3d> rep_K;
    if (rep.ellipsoid) rep_K = k_from_a(rep.ellipsoid->A, form, target);
    if (!rep_K) {
      ++spread.failures;
      continue;
    }
    replicate_K.push_back(*rep_K);
    replicate_b.push_back(rep.ellipsoid->b);
    replicate_radius.push_back(mean_radius(rep.ellipsoid->A));
  }
  spread.replicates = static_cast<int>(replicate_K.size());
  if (replicate_K.size() < 2) return std::nullopt;
  const double count = static_cast<double>(replicate_K.size());
  Eigen::Matrix3d mean_K = Eigen::Matrix3d::Zero();
  Eigen::Vector3d mean_b = Eigen::Vector3d::Zero();
  double mean_r = 0;
  for (std::size_t g = 0; g < replicate_K.size(); ++g) {
    mean_K += replicate_K[g];
    mean_b += replicate_b[g];
    mean_r += replicate_radius[g];
  }
  mean_K /= count;
  mean_b /= count;
  mean_r /= count;
  Eigen::Matrix3d var_K = Eigen::Matrix3d::Zero();
  Eigen::Vector3d var_b = Eigen::Vector3d::Zero();
  double var_r = 0;
  for (std::size_t g = 0; g < replicate_K.size(); ++g) {
    var_K += (replicate_K[g] - mean_K).cwiseAbs2();
    var_b += (replicate_b[g] - mean_b).cwiseAbs2();
    var_r += (replicate_radius[g] - mean_r) * (replicate_radius[g] - mean_r);
  }
  const double factor = (count - 1) / count;
  spread.K_stddev = (var_K * factor).cwiseSqrt();
  spread.b_stddev = (var_b * factor).cwiseSqrt();
  spread.radius_stddev = std::sqrt(var_r * factor);
  return spread;
}

}  // namespace

namespace detail {

// Geometric mean semi-axis of (m - b)^T A (m - b) = 1.
double mean_radius(const Eigen::Matrix3d& A) {
  return std::pow(A.determinant(), -1.0 / 6.0);
}

// K with K^T K = A * target^2, in the requested form; nullopt if A is not positive definite.
std::optional<Eigen::Matrix3d> k_from_a(const Eigen::Matrix3d& A, Form form, double target) {
  if (form == Form::upper) {
    Eigen::LLT<Eigen::Matrix3d> llt(A);
    if (llt.info() != Eigen::Success) return std::nullopt;
    Eigen::Matrix3d K = llt.matrixU();
    return K * target;
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver(A);
  if (solver.info() != Eigen::Success || !(solver.eigenvalues()(0) > 0)) return std::nullopt;
  const Eigen::Matrix3d V = solver.eigenvectors();
  const Eigen::Matrix3d K =
      V * solver.eigenvalues().cwiseSqrt().asDiagonal() * V.transpose() * target;
  return K;
}

bool result_is_finite(const FitResult& r) {
  return r.K.allFinite() && r.b.allFinite() && r.K_stddev.allFinite() && r.b_stddev.allFinite() &&
         std::isfinite(r.field_radius) && std::isfinite(r.field_radius_stddev) &&
         std::isfinite(r.target_field) && r.verification.center.allFinite() &&
         std::isfinite(r.verification.radius) && std::isfinite(r.verification.radius_std) &&
         r.uncalibrated.center.allFinite() && std::isfinite(r.uncalibrated.radius) &&
         std::isfinite(r.uncalibrated.radius_std) && std::isfinite(r.noise_sigma) &&
         std::isfinite(r.relative_stddev) && std::isfinite(r.condition_number) &&
         std::isfinite(r.coverage.fraction);
}

// Step: condition number of K and relative_stddev (K stddev against K's largest singular
// value, b stddev against field_radius).
void shape_of(FitResult& r) {
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(r.K);
  const Eigen::Vector3d singular = svd.singularValues();
  r.condition_number = singular(0) / singular(2);
  r.relative_stddev =
      std::max(largest_abs(r.K_stddev) / singular(0), largest_abs(r.b_stddev) / r.field_radius);
}

namespace {

// Step: the verification sphere fit of the calibrated inliers, the same of the raw inliers and
// the coverage into r, and the thinness of the calibrated samples (a ring or a narrow band
// leaves one axis unseen). Returns the planarity, nullopt when a sphere fit failed.
std::optional<double> verified(std::optional<VerificationSpheres> spheres, FitResult& r) {
  if (!spheres) return std::nullopt;
  r.verification = spheres->calibrated.sphere;
  r.uncalibrated = spheres->raw.sphere;
  r.coverage = std::move(spheres->coverage);
  const Eigen::Vector3d spread =
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(spheres->calibrated.covariance)
          .eigenvalues()
          .cwiseMax(0.0)
          .cwiseSqrt();
  return spread(2) > 0 ? spread(0) / spread(2) : 0;
}

// The sphere fit's sums of x = L u over the samples whose scaled coordinates u `moments` sums:
// each is a moment of order 3 or less (sum |x|^2 x_k = L_k. sum (u^T L^T L u) u), so no pass
// over the samples makes them.
SphereMoments sphere_moments_of(const MomentSums& moments, const Eigen::Matrix3d& L) {
  // The sum of u_i u_j ... over the samples, for axes i, j, ...
  const auto sum_of_axes = [&moments](std::initializer_list<int> axes) {
    std::array<int, 3> exponent{};
    for (const int axis : axes) ++exponent[static_cast<std::size_t>(axis)];
    return moment_of(moments, exponent[0], exponent[1], exponent[2]);
  };
  Eigen::Vector3d first;
  Eigen::Matrix3d second;
  Eigen::Vector3d third = Eigen::Vector3d::Zero();  // sum (u^T G u) u
  const Eigen::Matrix3d G = L.transpose() * L;
  for (int i = 0; i < 3; ++i) {
    first(i) = sum_of_axes({i});
    for (int j = 0; j < 3; ++j) {
      second(i, j) = sum_of_axes({i, j});
      for (int k = 0; k < 3; ++k) third(k) += G(i, j) * sum_of_axes({i, j, k});
    }
  }
  SphereMoments out;
  out.count = moments.count;
  out.x = L * first;
  const Eigen::Matrix3d xx = L * second * L.transpose();
  out.xx = (xx + xx.transpose()) / 2;
  out.r2 = out.xx.trace();
  out.x_r2 = L * third;
  return out;
}

}  // namespace

std::optional<double> verify(const std::vector<Eigen::Vector3d>& samples, FitResult& r) {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  std::size_t used = 0;
  for (std::size_t i = 0; i < samples.size(); ++i) {
    if (!r.inlier[i]) continue;
    sum += samples[i];
    ++used;
  }
  const Eigen::Vector3d near =
      used > 0 ? Eigen::Vector3d(sum / static_cast<double>(used)) : Eigen::Vector3d::Zero();
  return verified(
      verification_spheres(SampleVector(samples), Inliers::of_mask(r.inlier), r.K, r.b, near), r);
}

// Step: what the verdict rules look at, from a verified result.
detail::VerdictFacts facts_of(const FitResult& r, double planarity, int replicate_failures,
                              FitOptions::Units units) {
  detail::VerdictFacts f;
  f.coverage = r.coverage.fraction;
  f.planarity = planarity;
  f.residual = r.verification.radius_std / r.target_field;
  f.replicate_failures = replicate_failures;
  f.relative_stddev = r.relative_stddev;
  f.outlier_share = static_cast<double>(r.outliers) / static_cast<double>(r.samples_total);
  f.condition_number = r.condition_number;
  f.units = units;
  if (const auto per_unit = detail::microtesla_per_unit(units)) {
    f.field_ut = r.field_radius * *per_unit;
  }
  return f;
}

std::string fixed(double value, int decimals) {
  char buffer[64];
  std::snprintf(buffer, sizeof buffer, "%.*f", decimals, value);
  return buffer;
}

std::optional<FitRefusal> check_target_field(const FitOptions& options) {
  if (options.field && !(*options.field > 0 && std::isfinite(*options.field)))
    return FitRefusal{RefusalCode::invalid_option, "the target field must be a positive number"};
  return std::nullopt;
}

}  // namespace detail

namespace {

using detail::facts_of;
using detail::result_is_finite;
using detail::shape_of;
using detail::verify;

CandidateOutcome refused(RefusalCode code, std::string message) {
  CandidateOutcome out;
  out.refusal = {code, std::move(message)};
  return out;
}

// Fits one model: robust estimate, jackknife, verification, verdict.
CandidateOutcome fit_model(const SamplePasses& samples, Model model, const FitOptions& options,
                           const StartingMoments& start) {
  RobustOutcome robust = robust_fit(samples, model, options, start);
  if (!robust.fit) return refused(robust.refusal.code, robust.refusal.message);
  const double target = options.field.value_or(1.0);
  // The fit of the final selection's sums: solving them again gave the same bits.
  const InputEllipsoid& e = robust.fit->ellipsoid;
  const auto K = k_from_a(e.A, options.form, target);
  if (!K) {
    return refused(RefusalCode::numerical_failure,
                   "the fitted ellipsoid matrix has no square root");
  }

  Candidate candidate;
  FitResult& r = candidate.result;
  r.model = model;
  r.form = options.form;
  r.K = *K;
  r.b = e.b;
  r.field_radius = mean_radius(e.A);
  r.target_field = target;
  r.noise_sigma = e.noise_sigma;
  r.inlier = robust.fit->inliers.mask();
  if (r.inlier.empty() && samples.in_memory() != nullptr) r.inlier.assign(samples.size(), true);
  r.samples_total = samples.size();
  r.samples_used = robust.fit->inlier_count;
  r.outliers = samples.size() - r.samples_used;

  const std::optional<Spread> spread = jackknife(*robust.fit, e, model, options.form, target);
  int replicate_failures = 0;
  if (spread) {
    r.K_stddev = spread->K_stddev;
    r.b_stddev = spread->b_stddev;
    r.field_radius_stddev = spread->radius_stddev;
    r.jackknife_groups = spread->replicates;
    replicate_failures = spread->failures;
  } else {
    // No usable replicates: report 100 % uncertainty rather than a made-up precision.
    r.K_stddev =
        Eigen::Matrix3d::Constant(Eigen::JacobiSVD<Eigen::Matrix3d>(r.K).singularValues()(0));
    r.b_stddev = Eigen::Vector3d::Constant(r.field_radius);
    r.field_radius_stddev = r.field_radius;
    replicate_failures = static_cast<int>(robust.fit->groups.size());
  }
  shape_of(r);
  // The verification's sums from the inliers' moment sums: one pass over the samples, not two.
  const Scaling& scaling = robust.fit->scaling;
  const MomentSums total = total_of(robust.fit->groups);
  const std::optional<double> planarity = detail::verified(
      detail::verification_of_sums(
          samples, robust.fit->inliers, r.K, r.b, scaling.center,
          detail::sphere_moments_of(total, scaling.scale * r.K),
          detail::sphere_moments_of(total, scaling.scale * Eigen::Matrix3d::Identity())),
      r);
  if (!planarity) {
    return refused(RefusalCode::numerical_failure, "the verification sphere fit failed");
  }
  candidate.facts = facts_of(r, *planarity, replicate_failures, options.units);
  detail::judge(candidate.facts, r);
  if (!result_is_finite(r)) {
    return refused(RefusalCode::numerical_failure, "the fit produced a non-finite number");
  }
  CandidateOutcome out;
  out.candidate = std::move(candidate);
  return out;
}

// The automatic rule: a model is supported when every jackknife replicate gave an ellipsoid and
// relative_stddev <= kDeterminationMarginal.
bool supported(const Candidate& c) {
  return c.facts.replicate_failures == 0 &&
         c.result.relative_stddev <= detail::kDeterminationMarginal;
}

}  // namespace

double detail::nested_limit() {
  return kNestedZ;
}

double detail::nested_distance(const FitResult& simpler, const FitResult& reference,
                               const Eigen::Matrix3d& more_K_stddev) {
  // A stddev of exactly 0 (noise-free data) must not turn rounding into a rejection.
  const double floor = 1e-9 * reference.field_radius;
  double worst = 0;
  for (int i = 0; i < 3; ++i) {
    worst = std::max(
        worst, std::abs(simpler.b(i) - reference.b(i)) / std::max(reference.b_stddev(i), floor));
  }
  const double k_floor = 1e-9 * largest_abs(reference.K);
  for (int i = 0; i < 9; ++i) {
    worst =
        std::max(worst, std::abs(simpler.K(i) - reference.K(i)) /
                            std::max(std::hypot(reference.K_stddev(i), more_K_stddev(i)), k_floor));
  }
  worst = std::max(worst, std::abs(simpler.field_radius - reference.field_radius) /
                              std::max(reference.field_radius_stddev, floor));
  return worst;
}

namespace {

using detail::nested_distance;

// A simpler model accepted by the nested test still hides the difference to the reference: its
// stddevs are widened by that difference (in quadrature), so no reported stddev is smaller than
// the model-choice error, and the verdict is judged again on the widened figures.
void widen_by_model_choice(Candidate& simpler, const FitResult& reference) {
  FitResult& r = simpler.result;
  r.b_stddev =
      r.b_stddev.binaryExpr(r.b - reference.b, [](double s, double d) { return std::hypot(s, d); });
  r.K_stddev =
      r.K_stddev.binaryExpr(r.K - reference.K, [](double s, double d) { return std::hypot(s, d); });
  r.field_radius_stddev =
      std::hypot(r.field_radius_stddev, r.field_radius - reference.field_radius);
  shape_of(r);
  simpler.facts.relative_stddev = r.relative_stddev;
  detail::judge(simpler.facts, r);
}

}  // namespace

namespace {

// The magnitudes the fit takes. Magnetometer data is within 1e-5 (tesla) to 1e5 (nT) in any
// unit; the fit's quartic moments and its reports stay finite from a spread of ~1e-50 to values
// of ~1e50 (measured on a 300-count sphere scaled by powers of ten), so 1e20 to spare each way.
constexpr double kSmallestScale = 1e-30;
constexpr double kLargestMagnitude = 1e30;

bool in_range(const Scaling& s) {
  return s.scale >= kSmallestScale && s.scale <= kLargestMagnitude &&
         s.center.cwiseAbs().maxCoeff() <= kLargestMagnitude;
}

// Why the finite samples `kept` holds have no usable scale: all the same point, or magnitudes
// the fit cannot take, which other units bring into range.
FitRefusal out_of_range(const SamplePasses& samples, const detail::Inliers& kept) {
  std::optional<Eigen::Vector3d> first;
  bool all_same = true;
  double largest = 0;
  for_each_sample(samples, [&](std::size_t i, const Eigen::Vector3d& m) {
    if (!kept.contains(i, m)) return;
    if (!first) first = m;
    all_same = all_same && m == *first;
    largest = std::max(largest, m.cwiseAbs().maxCoeff());
  });
  if (all_same) return {RefusalCode::degenerate_geometry, "all samples are the same point"};
  char value[32];
  std::snprintf(value, sizeof value, "%.3g", largest);
  if (largest > kLargestMagnitude) {
    return {RefusalCode::degenerate_geometry,
            std::string("the samples are too large to fit (largest |value| ") + value +
                ", the fit takes up to 1e30): give them in smaller units"};
  }
  return {RefusalCode::degenerate_geometry,
          std::string("the samples lie too close together to fit (largest |value| ") + value +
              ", the fit needs a spread of at least 1e-30): give them in larger units"};
}

// When the flat direction of degenerate samples is a sensor axis, the reading of that axis
// hardly changed: the sensor was turned about that axis only, or the axis is dead or stuck (a
// plane refusal alone would send the operator to turn a broken sensor again). `covariance` is
// the scatter of the scaled samples, `widest` the sqrt of its largest eigenvalue.
std::string flat_axes_note(const Eigen::Matrix3d& covariance, double widest) {
  std::string axes;
  int count = 0;
  for (int i = 0; i < 3; ++i) {
    if (std::sqrt(std::max(covariance(i, i), 0.0)) >= kDegenerateSpreadRatio * widest) continue;
    axes += std::string(count++ == 0 ? "" : " and ") + "xyz"[i];
  }
  if (count == 0) return {};
  return ", and the " + axes +
         (count == 1 ? " reading hardly changes: if the sensor was not turned about that axis "
                       "only, the axis may be dead or stuck (a self-test tells)"
                     : " readings hardly change: those axes may be dead or stuck (a self-test "
                       "tells)");
}

// DEGENERATE_GEOMETRY when the samples whose scatter is `covariance` lie on a line or in a
// plane; `all` names them ("all samples", or those the robust start kept).
std::optional<FitRefusal> flat_refusal(const Eigen::Matrix3d& covariance, const std::string& all) {
  const Eigen::Vector3d spread = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(covariance)
                                     .eigenvalues()
                                     .cwiseMax(0.0)
                                     .cwiseSqrt();
  if (spread(1) < kDegenerateSpreadRatio * spread(2)) {
    return FitRefusal{RefusalCode::degenerate_geometry,
                      all + " lie on a line" + flat_axes_note(covariance, spread(2)) +
                          ": turn the sensor through many orientations"};
  }
  if (spread(0) < kDegenerateSpreadRatio * spread(2)) {
    return FitRefusal{RefusalCode::degenerate_geometry,
                      all + " lie in a plane" + flat_axes_note(covariance, spread(2)) +
                          ": turn the sensor about more than one axis"};
  }
  return std::nullopt;
}

// The samples the robust start sets aside (`kept` holds the `kept_count` others), for a
// refusal: how many, and the first one's number and value, so it can be found and removed.
std::string far_samples_named(const SamplePasses& samples, const detail::Inliers& kept,
                              std::size_t kept_count) {
  std::optional<std::size_t> first;
  Eigen::Vector3d value;
  for_each_sample(samples, [&](std::size_t i, const Eigen::Vector3d& m) {
    if (first || kept.contains(i, m)) return;
    first = i;
    value = m;
  });
  char text[96];
  std::snprintf(text, sizeof text, "sample %zu, %.3g %.3g %.3g", *first + 1, value.x(), value.y(),
                value.z());
  const std::size_t far = samples.size() - kept_count;
  return far == 1 ? "one sample far from the rest (" + std::string(text) + ")"
                  : std::to_string(far) + " samples far from the rest (the first is " + text + ")";
}

// What makes the samples fail the input check without outlier rejection.
enum class FarEffect {
  flat,       // they look flat: a few far samples dominate the spread (a 1e10 line, "a line")
  too_large,  // their scale is beyond kLargestMagnitude: a 1e32 line beside a capture in counts
};

// Without outlier rejection, samples that fail a check only because a few far from the rest
// dominate them (`effect`): OUTLIERS_DOMINATE when the samples the robust start would keep
// pass the range and flatness checks, naming the first one set aside, else nullopt (the
// refusal of all samples is true).
std::optional<FitRefusal> dominated_by_far_samples(const SamplePasses& samples, FarEffect effect) {
  Subsample subsample(samples.size());
  const auto [kept, s] = start_of(samples, sum_of(samples, &subsample), &subsample);
  if (!kept.trimmed || !in_range(s)) return std::nullopt;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  starting_moments(samples, kept, s, &covariance);
  if (!covariance.allFinite() || flat_refusal(covariance, "")) return std::nullopt;
  const bool one = samples.size() - kept.count == 1;
  const std::string others = "the other " + std::to_string(kept.count);
  const std::string what =
      effect == FarEffect::flat
          ? std::string(one ? " dominates" : " dominate") +
                " their spread: all samples seem to lie on a line or in a plane, " + others +
                " do not"
          : std::string(one ? " is" : " are") +
                " too large to fit beside them (the fit takes values up to 1e30), " + others +
                " are not";
  return FitRefusal{RefusalCode::outliers_dominate,
                    far_samples_named(samples, kept.kept, kept.count) + what +
                        "; outlier rejection would drop " + (one ? "it" : "them") +
                        ": drop --no-outlier-rejection or remove " + (one ? "it" : "them")};
}

// check_input, also handing out the scaling and the starting moments it computed along the
// way (its passes over the samples are the fit's first ones) when `start` is not null. With
// `trim` the checks after the NaN/Inf one see the samples the fit starts from (kBulkRadii).
std::optional<FitRefusal> check_input_scaled(const SamplePasses& samples, Model model, bool trim,
                                             StartingMoments* start) {
  const std::size_t needed = min_samples(model);
  if (samples.size() < needed) {
    return FitRefusal{RefusalCode::too_few_samples,
                      "got " + std::to_string(samples.size()) + " samples; the " +
                          to_string(model) + " model needs at least " + std::to_string(needed)};
  }
  Subsample subsample(samples.size());
  Subsample* const picking = trim ? &subsample : nullptr;
  const Eigen::Vector3d total = sum_of(samples, picking);
  if (!total.allFinite()) {
    if (const auto i = first_non_finite(samples)) {
      return FitRefusal{RefusalCode::non_finite_input, "sample " + std::to_string(*i + 1) +
                                                           " is not a finite number (NaN or Inf)"};
    }
  }
  const auto [kept, s] = start_of(samples, total, picking);
  const auto refuse_range = [&, &kept = kept] {
    if (!trim) {
      if (auto dominated = dominated_by_far_samples(samples, FarEffect::too_large))
        return *dominated;
    }
    return out_of_range(samples, kept.kept);
  };
  if (!in_range(s)) return refuse_range();
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  StartingMoments moments = starting_moments(samples, kept, s, &covariance);
  if (!covariance.allFinite()) return refuse_range();
  if (start != nullptr) *start = std::move(moments);
  const std::string all =
      kept.trimmed
          ? "all samples but " + std::to_string(samples.size() - kept.count) + " far from the rest"
          : "all samples";
  auto flat = flat_refusal(covariance, all);
  if (flat && !trim) {
    if (auto dominated = dominated_by_far_samples(samples, FarEffect::flat)) return dominated;
  }
  return flat;
}

}  // namespace

std::optional<FitRefusal> detail::check_input(const std::vector<Eigen::Vector3d>& samples,
                                              Model model, bool trim) {
  return check_input_scaled(SampleVector(samples), model, trim, nullptr);
}

std::optional<detail::ModelFit> detail::fit_single_model(const std::vector<Eigen::Vector3d>& held,
                                                         Model model, const FitOptions& options,
                                                         FitRefusal& refusal) {
  const SampleVector samples(held);
  Subsample subsample(samples.size());
  Subsample* const picking = options.reject_outliers ? &subsample : nullptr;
  const auto [kept, scaling] = start_of(samples, sum_of(samples, picking), picking);
  CandidateOutcome fitted =
      fit_model(samples, model, options, starting_moments(samples, kept, scaling));
  if (!fitted.candidate) refusal = fitted.refusal;
  return std::move(fitted.candidate);
}

std::size_t min_samples(Model model) {
  switch (model) {
    case Model::offset:
    case Model::automatic:
      return kMinSamplesOffset;
    case Model::diagonal:
      return kMinSamplesDiagonal;
    case Model::full:
      return kMinSamplesFull;
  }
  return kMinSamplesFull;
}

FitOutcome fit_calibration(const std::vector<Eigen::Vector3d>& samples, const FitOptions& options) {
  return fit_calibration(SampleVector(samples), options);
}

FitOutcome fit_calibration(const SamplePasses& samples, const FitOptions& options) {
  FitOutcome outcome;
  if (auto refusal = detail::check_target_field(options)) {
    outcome.refusal = std::move(refusal);
    return outcome;
  }
  StartingMoments start;
  if (auto refusal = check_input_scaled(samples, options.model, options.reject_outliers, &start)) {
    outcome.refusal = std::move(refusal);
    return outcome;
  }
  if (options.model != Model::automatic) {
    CandidateOutcome fitted = fit_model(samples, options.model, options, start);
    if (fitted.candidate) {
      outcome.result = std::move(fitted.candidate->result);
    } else {
      outcome.refusal = fitted.refusal;
    }
    return outcome;
  }

  // Automatic (fit/README.md, "Automatic model"): walk full -> diagonal -> offset. The first
  // model that fits is the reference. A simpler model must explain the samples about as well as
  // the reference (noise estimate within kReducedNoiseRatio) and agree with the reference's
  // estimate within its uncertainty (nested_distance <= kNestedZ): one that does not is biased
  // however small its stddev, and the walk stops there. An accepted simpler model's stddevs are
  // widened by its difference to the reference. The first supported model wins; if none is
  // supported, the simplest accepted one is taken.
  std::vector<Model> order;
  for (Model m : {Model::full, Model::diagonal, Model::offset}) {
    if (samples.size() >= min_samples(m)) order.push_back(m);
  }
  std::vector<Candidate> fitted;
  std::optional<FitRefusal> first_refusal;
  std::optional<FitResult> reference;
  std::string reasons;
  const auto note = [&reasons](Model m, const std::string& why) {
    reasons += std::string(reasons.empty() ? "" : "; ") + to_string(m) + ": " + why;
  };
  std::optional<Candidate> chosen;
  for (Model m : order) {
    CandidateOutcome c = fit_model(samples, m, options, start);
    if (!c.candidate) {
      if (!first_refusal) first_refusal = c.refusal;
      note(m, c.refusal.message);
      continue;
    }
    if (reference) {
      const FitResult& r = c.candidate->result;
      const double allowed = kReducedNoiseRatio * reference->noise_sigma + 1e-9 * r.field_radius;
      if (r.noise_sigma > allowed) {
        note(m, "explains the samples worse (noise " + fixed(r.noise_sigma, 4) + " against " +
                    fixed(reference->noise_sigma, 4) + ")");
        break;  // simpler models fit worse still
      }
      const double distance = nested_distance(r, *reference);
      if (distance > kNestedZ) {
        note(m, "disagrees with the " + std::string(to_string(reference->model)) + " model by " +
                    fixed(distance, 1) + " of its stddevs");
        break;  // simpler models are nested in this one: biased at least as much
      }
      widen_by_model_choice(*c.candidate, *reference);
    } else {
      reference = c.candidate->result;
    }
    if (supported(*c.candidate)) {
      chosen = std::move(c.candidate);
      break;
    }
    note(m,
         "parameters uncertain by " + fixed(100 * c.candidate->result.relative_stddev, 1) + " %");
    fitted.push_back(std::move(*c.candidate));
  }
  if (!chosen && !fitted.empty()) chosen = std::move(fitted.back());
  if (!chosen) {
    outcome.refusal = first_refusal;
    return outcome;
  }
  FitResult result = std::move(chosen->result);
  if (result.model != Model::full) {
    std::string why =
        samples.size() < min_samples(Model::full) ? "too few samples for the full model" : reasons;
    result.issues.push_back(
        {IssueCode::model_reduced,
         std::string("fitted the ") + to_string(result.model) + " model (" + why + ")"});
  }
  outcome.result = std::move(result);
  return outcome;
}

}  // namespace magcal::fit
