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

std::optional<std::string> Session::tick(Clock::time_point now) {
  if (!collecting) return std::nullopt;
  if (duration_reached(now)) return "duration";
  refresh_coverage();
  if (auto_stop_coverage && coverage_fraction() >= *auto_stop_coverage) return "coverage";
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

void Session::stop(const std::string& reason, SystemClock::time_point when, Clock::time_point now) {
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
  if (!center || count >= center_fitted_for + refit_step) {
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
    const Eigen::Vector3d direction = samples[classified] - *center;
    if (direction.squaredNorm() == 0) continue;
    const int region = fit::region_of_direction(direction);
    if (region < 0 || region >= static_cast<int>(hit.size())) continue;
    const auto index = static_cast<std::size_t>(region);
    if (!hit[index]) {
      hit[index] = true;
      ++regions_hit;
    }
  }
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
      {"state", collecting ? "collecting" : "stopped"},
      {"started_at", utc_iso8601(started_at)},
      {"stopped_at", stopped_at ? json(utc_iso8601(*stopped_at)) : json(nullptr)},
      {"samples", sample_count},
      {"rate_hz", std::round(rate_hz * 100) / 100},
      {"stop_reason", optional_json(stop_reason)},
      {"coverage",
       {{"fraction", coverage_fraction()},
        {"regions_total", hit.size()},
        {"regions_hit", regions_hit},
        {"hit", hit_text}}},
      {"has_result", result.has_value()},
      {"max_samples", optional_json(max_samples)},
      {"duration_s", optional_json(duration_s)},
      {"auto_stop_coverage", optional_json(auto_stop_coverage)},
      {"bridge", bridge},
      {"chip", chip.empty() ? json(nullptr) : json(chip)},
      {"units", units.empty() ? json(nullptr) : json(units)},
  };
}

}  // namespace magcal::daemon
