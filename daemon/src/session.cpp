#include "session.hpp"

#include <algorithm>
#include <cmath>

#include "magcal/fit/fit.hpp"
#include "utc_time.hpp"

namespace magcal::daemon {

using nlohmann::json;

namespace {

// The center estimate for live coverage is a sphere fit of at most this many samples (evenly
// strided): enough for a center good to well under 1 % of the radius, cheap on the I/O thread.
constexpr std::size_t kCenterFitSamples = 2000;
// Re-classify every sample when the center moved more than this share of the radius; otherwise
// only new samples are classified.
constexpr double kCenterMoveFraction = 0.01;
// Window of the live rate estimate.
constexpr auto kRateWindow = std::chrono::seconds(2);

}  // namespace

Session::Session() : hit(fit::kCoverageRegions, false) {}

bool Session::duration_reached(Clock::time_point now) const {
  return duration_s && std::chrono::duration<double>(now - started_steady).count() >= *duration_s;
}

double Session::coverage_fraction() const {
  return static_cast<double>(regions_hit) / static_cast<double>(hit.size());
}

std::optional<StopReason> Session::tick(Clock::time_point now) {
  if (!collecting) return std::nullopt;
  if (duration_reached(now)) return StopReason::duration;
  refresh_coverage();
  if (auto_stop_coverage && coverage_fraction() >= *auto_stop_coverage) return StopReason::coverage;
  rate_window.emplace_back(now, sample_count);
  while (rate_window.size() > 2 && now - rate_window.front().first > kRateWindow)
    rate_window.pop_front();
  const auto& [then, count_then] = rate_window.front();
  const double span = std::chrono::duration<double>(now - then).count();
  if (span >= 0.4) {
    rate_hz = static_cast<double>(sample_count - count_then) / span;
  } else {
    const double elapsed = std::chrono::duration<double>(now - started_steady).count();
    if (elapsed > 0) rate_hz = static_cast<double>(sample_count) / elapsed;
  }
  return std::nullopt;
}

void Session::stop(StopReason reason, SystemClock::time_point when, Clock::time_point now) {
  collecting = false;
  stopped_at = when;
  stop_reason = reason;
  const double elapsed = std::chrono::duration<double>(now - started_steady).count();
  if (elapsed > 0) rate_hz = static_cast<double>(sample_count) / elapsed;
  refresh_coverage();
}

void Session::refresh_coverage() {
  const std::size_t count = samples.size();
  if (count < 8) return;
  // Refit the center when the sample count grew by 10 % (at least 50): early on that is often,
  // later rarely, and a session of an hour costs a handful of fits per minute.
  const std::size_t refit_step = std::max<std::size_t>(50, center_fitted_for / 10);
  if (!coverage_from_fit && (!center || count >= center_fitted_for + refit_step)) {
    center_fitted_for = count;
    const std::size_t stride = std::max<std::size_t>(1, count / kCenterFitSamples);
    std::vector<Eigen::Vector3d> subset;
    subset.reserve(count / stride + 1);
    for (std::size_t i = 0; i < count; i += stride) subset.push_back(samples[i]);
    const auto sphere = fit::fit_sphere(subset);
    if (sphere && std::isfinite(sphere->radius) && sphere->radius > 0 &&
        sphere->center.allFinite()) {
      if (!center || (sphere->center - *center).norm() > kCenterMoveFraction * sphere->radius) {
        center = sphere->center;
        std::fill(hit.begin(), hit.end(), false);
        regions_hit = 0;
        classified = 0;
      }
    }
  }
  if (!center) return;
  for (; classified < count; ++classified) {
    const int region = fit::coverage_region(samples[classified], coverage_K, *center);
    if (region < 0 || region >= static_cast<int>(hit.size())) continue;
    const auto index = static_cast<std::size_t>(region);
    if (!hit[index]) {
      hit[index] = true;
      ++regions_hit;
    }
  }
}

void Session::adopt_fit_coverage(const std::vector<bool>& fit_hit, const Eigen::Matrix3d& K,
                                 const Eigen::Vector3d& b, std::size_t samples_fitted) {
  if (fit_hit.size() != hit.size() || !K.allFinite() || !b.allFinite()) return;
  hit = fit_hit;
  regions_hit = static_cast<int>(std::count(hit.begin(), hit.end(), true));
  coverage_K = K;
  center = b;
  coverage_from_fit = true;
  classified = std::min(samples_fitted, samples.size());
  refresh_coverage();  // the samples that came after the fit's snapshot
}

bool Session::adopt_result_coverage(const json& fitted) {
  if (!fitted.is_object() || !fitted.contains("coverage") || !fitted["coverage"].is_object())
    return false;
  const json& coverage = fitted["coverage"];
  if (!coverage.contains("hit") || !coverage["hit"].is_string()) return false;
  const std::string text = coverage["hit"].get<std::string>();
  if (text.size() != hit.size() || text.find_first_not_of("01") != std::string::npos) return false;
  std::vector<bool> result_hit(hit.size());
  for (std::size_t i = 0; i < text.size(); ++i) result_hit[i] = text[i] == '1';
  // Its K and b classify later samples (a fit while collecting) only when they are in the
  // samples' unit; otherwise the calibration the session had stays.
  Eigen::Matrix3d K = coverage_K;
  Eigen::Vector3d b = center.value_or(Eigen::Vector3d::Zero());
  bool calibrated = coverage_from_fit;
  const json* calibration = fitted.contains("calibration") ? &fitted["calibration"] : nullptr;
  if (calibration != nullptr && fitted.contains("units") && fitted["units"] == units &&
      calibration->is_object() && calibration->contains("K") && calibration->contains("b")) {
    try {
      Eigen::Matrix3d result_K;
      Eigen::Vector3d result_b;
      for (int r = 0; r < 3; ++r) {
        result_b(r) = (*calibration)["b"].at(static_cast<std::size_t>(r)).get<double>();
        for (int c = 0; c < 3; ++c)
          result_K(r, c) = (*calibration)["K"]
                               .at(static_cast<std::size_t>(r))
                               .at(static_cast<std::size_t>(c))
                               .get<double>();
      }
      if (result_K.allFinite() && result_b.allFinite()) {
        K = result_K;
        b = result_b;
        calibrated = true;
      }
    } catch (const json::exception&) {
      // Not three rows of three numbers: keep the calibration the session had.
    }
  }
  hit = std::move(result_hit);
  regions_hit = static_cast<int>(std::count(hit.begin(), hit.end(), true));
  coverage_K = K;
  if (calibrated || center) center = b;
  coverage_from_fit = calibrated;
  // The result counted samples[0, total); later ones (a fit while collecting) are classified.
  std::size_t counted = samples.size();
  if (fitted.contains("samples") && fitted["samples"].is_object() &&
      fitted["samples"].contains("total") && fitted["samples"]["total"].is_number_unsigned())
    counted = std::min<std::size_t>(counted, fitted["samples"]["total"].get<std::size_t>());
  classified = counted;
  if (coverage_from_fit) refresh_coverage();
  return true;
}

json Session::to_json() const {
  std::string hit_text(hit.size(), '0');
  for (std::size_t i = 0; i < hit.size(); ++i)
    if (hit[i]) hit_text[i] = '1';
  auto optional_json = [](const auto& value) -> json {
    if (value) return *value;
    return nullptr;
  };
  return {
      {"id", id},
      {"label", optional_json(label)},
      {"state", to_string(state())},
      {"started_at", utc_iso8601(started_at)},
      {"stopped_at", stopped_at ? json(utc_iso8601(*stopped_at)) : json(nullptr)},
      {"samples", sample_count},
      {"rate_hz", std::round(rate_hz * 100) / 100},
      {"stop_reason", stop_reason ? json(to_string(*stop_reason)) : json(nullptr)},
      {"coverage",
       {{"fraction", coverage_fraction()},
        {"regions_total", hit.size()},
        {"regions_hit", regions_hit},
        {"hit", hit_text}}},
      {"has_result", result.has_value()},
      // The history shows it beside the result: a good verdict can fail the station's limits.
      {"result_acceptance",
       result && result->contains("acceptance") ? result->at("acceptance") : json(nullptr)},
      {"max_samples", optional_json(max_samples)},
      {"duration_s", optional_json(duration_s)},
      {"auto_stop_coverage", optional_json(auto_stop_coverage)},
      {"bridge", bridge},
      {"chip", chip.empty() ? json(nullptr) : json(chip)},
      {"chip_source", chip_source ? json(to_string(*chip_source)) : json(nullptr)},
      {"units", units.empty() ? json(nullptr) : json(units)},
  };
}

}  // namespace magcal::daemon
