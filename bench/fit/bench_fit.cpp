// fit_calibration speed, N = 1e3 ... 1e6 samples on the thesis's ellipsoid, sigma = 3 counts.
// Run: build/bench/fit/bench_fit  (the plain algebraic baseline is measured for comparison).
#include <benchmark/benchmark.h>

#include "fit_test_support.hpp"
#include "magcal/fit/fit.hpp"

namespace {

using magcal::fit::FitOptions;
using magcal::fit::Model;

void BM_FitCalibration(benchmark::State& state, Model model, double outlier_share) {
  const auto count = static_cast<std::size_t>(state.range(0));
  auto samples =
      magcal::fit::testing::generate_samples(magcal::fit::testing::Truth{}, count, 3.0, 1);
  if (outlier_share > 0) magcal::fit::testing::add_outliers(samples, outlier_share, 233.0, 1);
  FitOptions options;
  options.model = model;
  for (auto _ : state) {
    auto outcome = magcal::fit::fit_calibration(samples, options);
    benchmark::DoNotOptimize(outcome);
    if (!outcome.ok()) state.SkipWithError("fit refused");
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}

void BM_BaselineAlgebraic(benchmark::State& state) {
  const auto count = static_cast<std::size_t>(state.range(0));
  const auto samples =
      magcal::fit::testing::generate_samples(magcal::fit::testing::Truth{}, count, 3.0, 1);
  for (auto _ : state) {
    Eigen::Matrix3d K;
    Eigen::Vector3d b;
    benchmark::DoNotOptimize(magcal::fit::testing::baseline_algebraic_fit(samples, K, b));
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}

BENCHMARK_CAPTURE(BM_FitCalibration, auto, Model::automatic, 0.0) -> RangeMultiplier(10)
    -> Range(1000, 1000000) -> Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_FitCalibration, full_2pct_outliers, Model::full, 0.02)
    ->RangeMultiplier(10)
    ->Range(1000, 1000000)
    ->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_FitCalibration, offset, Model::offset, 0.0)
    ->Arg(100000)
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_BaselineAlgebraic)
    ->RangeMultiplier(10)
    ->Range(1000, 1000000)
    ->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
