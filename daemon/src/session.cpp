#include "session.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <type_traits>

#include "magcal/fit/fit.hpp"
#include "magcal/protocol/command.hpp"
#include "magcal/units.hpp"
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

template <class T>
std::optional<T> optional_field(const json& object, const char* key) {
  const auto it = object.find(key);
  if (it == object.end() || it->is_null()) return std::nullopt;
  if constexpr (std::is_same_v<T, std::string>) {
    if (!it->is_string()) return std::nullopt;
  } else if constexpr (std::is_same_v<T, std::uint64_t>) {
    if (!it->is_number_unsigned()) return std::nullopt;
  } else {
    if (!it->is_number() || !std::isfinite(it->template get<double>())) return std::nullopt;
  }
  return it->get<T>();
}

// The string at `key`, or "" when absent or not a string (files on disk are untrusted).
std::string string_field(const json& object, const char* key) {
  return optional_field<std::string>(object, key).value_or("");
}

// Whether a session.json's writer told magcald's default chip from --chip ("default" from
// "configured"): format_version 2 says so; a version 1 file with "result_acceptance" was written
// after it too (that key came later than the third chip source).
bool tells_default_chip(const json& saved) {
  const auto version = optional_field<std::uint64_t>(saved, "format_version");
  if (version && *version >= Session::kFileFormatChipDefault) return true;
  return saved.contains("result_acceptance");
}

// coverage.hit: one '0' or '1' a region.
std::string hit_text(const std::vector<bool>& hit) {
  std::string text(hit.size(), '0');
  for (std::size_t i = 0; i < hit.size(); ++i)
    if (hit[i]) text[i] = '1';
  return text;
}

// hit_text read back into `hit`; false (and `hit` untouched) for a text of another length or
// with another character.
bool read_hit_text(const std::string& text, std::vector<bool>& hit) {
  if (text.size() != hit.size() || text.find_first_not_of("01") != std::string::npos) return false;
  for (std::size_t i = 0; i < text.size(); ++i) hit[i] = text[i] == '1';
  return true;
}

}  // namespace

std::string session_id(std::chrono::system_clock::time_point started, std::uint64_t number) {
  return format_utc(started, "%Y%m%d-%H%M%S") + "-" + std::to_string(number);
}

std::optional<SessionId> parse_session_id(const std::string& id) {
  const auto dash = id.rfind('-');
  if (dash == std::string::npos || dash + 1 >= id.size() || id.size() > 64) return std::nullopt;
  SessionId parsed;
  for (std::size_t i = dash + 1; i < id.size(); ++i) {
    if (id[i] < '0' || id[i] > '9') return std::nullopt;
    const auto digit = static_cast<std::uint64_t>(id[i] - '0');
    // Would wrap: not an id of ours.
    if (parsed.number > (UINT64_MAX - digit) / 10) return std::nullopt;
    parsed.number = parsed.number * 10 + digit;
  }
  int year = 0, month = 0, day = 0, hour = 0, minute = 0, second = 0;
  if (std::sscanf(id.c_str(), "%4d%2d%2d-%2d%2d%2d", &year, &month, &day, &hour, &minute,
                  &second) != 6)
    return std::nullopt;
  char text[32];
  std::snprintf(text, sizeof text, "%04d-%02d-%02dT%02d:%02d:%02dZ", year, month, day, hour, minute,
                second);
  const auto started = parse_utc_iso8601(text);
  if (!started) return std::nullopt;
  parsed.started = *started;
  return parsed;
}

Session::Session() : hit(fit::kCoverageRegions, false) {}

bool Session::duration_reached(Clock::time_point now) const {
  return duration_s && std::chrono::duration<double>(now - started_steady).count() >= *duration_s;
}

bool Session::adopt_chip(std::span<const protocol::Sample> batch) {
  if (sample_count > 0 || batch.empty()) return false;
  chip_named_by_samples = batch.front().chip.has_value();
  if (!chip_named_by_samples) return false;
  const std::string named = protocol::to_string(*batch.front().chip);
  if (named == chip && chip_source == ChipSource::device) return false;
  chip = named;
  chip_source = ChipSource::device;
  return true;
}

std::size_t Session::samples_of_its_chip(std::span<const protocol::Sample> batch) const {
  const std::optional<protocol::Chip> own = protocol::parse_chip(chip);
  for (std::size_t i = 0; i < batch.size(); ++i) {
    const std::optional<protocol::Chip>& named = batch[i].chip;
    if (named.has_value() != chip_named_by_samples || (named && named != own)) return i;
  }
  return batch.size();
}

void Session::adopt_gain(std::span<const protocol::Sample> batch) {
  if (sample_count == 0 && !batch.empty()) gain_code = batch.front().gain_code;
}

bool Session::joined_at_gains(std::span<const protocol::Sample> batch, std::size_t taken) {
  if (!gain_code) return false;
  for (const protocol::Sample& sample : batch.first(std::min(taken, batch.size()))) {
    if (sample.gain_code && sample.gain_code != gain_code) {
      gain_code.reset();
      return true;
    }
  }
  return false;
}

std::size_t Session::samples_of_its_gain(std::span<const protocol::Sample> batch) const {
  if (units != to_string(Unit::counts) || !gain_code) return batch.size();
  for (std::size_t i = 0; i < batch.size(); ++i)
    if (batch[i].gain_code && batch[i].gain_code != gain_code) return i;
  return batch.size();
}

double Session::coverage_fraction() const {
  return static_cast<double>(regions_hit) / static_cast<double>(hit.size());
}

std::optional<StopReason> Session::tick(Clock::time_point now) {
  if (!collecting) return std::nullopt;
  if (duration_reached(now)) return StopReason::duration;
  refresh_coverage();
  if (auto_stop_coverage && coverage_fraction() >= *auto_stop_coverage) return StopReason::coverage;
  return std::nullopt;
}

Session::SystemClock::time_point Session::on_start_timeline(Clock::time_point now) const {
  return started_at + std::chrono::duration_cast<SystemClock::duration>(now - started_steady);
}

void Session::arrived(Clock::time_point now) {
  // The steady clock's arrival on the system clock, from the start's pair of readings: a clock
  // step while collecting does not bend the rate.
  const SystemClock::time_point at = on_start_timeline(now);
  if (!first_sample_at) first_sample_at = at;
  last_sample_at = std::max(at, *first_sample_at);
  update_rate();
}

void Session::update_rate() {
  rate_hz = 0;
  if (!first_sample_at || !last_sample_at || sample_count < 2) return;
  const double span = std::chrono::duration<double>(*last_sample_at - *first_sample_at).count();
  if (span > 0) rate_hz = static_cast<double>(sample_count - 1) / span;
}

void Session::stop(StopReason reason, Clock::time_point now) {
  collecting = false;
  stopped_at = on_start_timeline(now);
  if (last_sample_at && *stopped_at < *last_sample_at) stopped_at = last_sample_at;
  stop_reason = reason;
  refresh_coverage();
}

void Session::refresh_coverage() {
  const std::size_t count = samples.size();
  if (count < 8) return;
  // Refit the center when the sample count grew by 10 % (at least 50): early on that is often,
  // later rarely, and a session of an hour costs a handful of fits per minute.
  const std::size_t refit_step = std::max<std::size_t>(50, center_fitted_for / 10);
  if (coverage_source != CoverageSource::estimate) return;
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
    const int region =
        fit::coverage_region(samples[classified], Eigen::Matrix3d::Identity(), *center);
    if (region < 0 || region >= static_cast<int>(hit.size())) continue;
    const auto index = static_cast<std::size_t>(region);
    if (!hit[index]) {
      hit[index] = true;
      ++regions_hit;
    }
  }
}

void Session::adopt_fit_coverage(const std::vector<bool>& fit_hit) {
  if (fit_hit.size() != hit.size()) return;
  hit = fit_hit;
  regions_hit = static_cast<int>(std::count(hit.begin(), hit.end(), true));
  coverage_source = CoverageSource::live_fit;
}

bool Session::adopt_result_coverage(const json& fitted) {
  if (!fitted.is_object() || !fitted.contains("coverage") || !fitted["coverage"].is_object())
    return false;
  std::vector<bool> result_hit(hit.size());
  if (!read_hit_text(string_field(fitted["coverage"], "hit"), result_hit)) return false;
  hit = std::move(result_hit);
  regions_hit = static_cast<int>(std::count(hit.begin(), hit.end(), true));
  coverage_source = CoverageSource::result;
  return true;
}

json Session::to_json() const {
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
      {"first_sample_at", first_sample_at ? json(utc_iso8601_ms(*first_sample_at)) : json(nullptr)},
      {"last_sample_at", last_sample_at ? json(utc_iso8601_ms(*last_sample_at)) : json(nullptr)},
      {"stop_reason", stop_reason ? json(to_string(*stop_reason)) : json(nullptr)},
      {"coverage",
       {{"fraction", coverage_fraction()},
        {"regions_total", hit.size()},
        {"regions_hit", regions_hit},
        {"hit", hit_text(hit)},
        {"source", to_string(coverage_source)}}},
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
      {"gain_code", optional_json(gain_code)},
  };
}

json Session::to_file_json() const {
  json saved = to_json();
  saved["format_version"] = kFileFormat;
  // Only when there is one: a reader from before it meets no key it does not know.
  if (unwritten)
    saved["unwritten_samples"] = {{"samples_on_disk", unwritten->samples_on_disk},
                                  {"why", unwritten->why}};
  return saved;
}

SessionFromJson Session::from_json(const json& saved) {
  SessionFromJson read;
  if (!saved.is_object()) return {std::nullopt, "not a JSON object", {}};
  const std::string id = string_field(saved, "id");
  const auto parsed_id = parse_session_id(id);
  if (!parsed_id) return {std::nullopt, "its id is no session id", {}};
  const auto state = optional_field<std::string>(saved, "state");
  if (!state) return {std::nullopt, "it has no state", {}};
  Session s;
  s.id = id;
  s.number = parsed_id->number;
  s.started_at = parsed_id->started;
  if (const auto started = optional_field<std::string>(saved, "started_at"))
    if (const auto when = parse_utc_iso8601(*started)) s.started_at = *when;
  if (const auto stopped = optional_field<std::string>(saved, "stopped_at"))
    s.stopped_at = parse_utc_iso8601(*stopped);
  // Anything but stopped is taken for collecting: the loader recovers it (daemon_restart).
  const auto known_state = parse_session_state(*state);
  s.collecting = known_state != SessionState::stopped;
  if (!known_state || *known_state == SessionState::idle)
    read.ignored.push_back("unknown state '" + *state + "', taken for collecting");
  if (const auto said = optional_field<std::string>(saved, "stop_reason")) {
    // A spelling of no row (a newer magcald's, a hand edit) is not served as if it were one.
    s.stop_reason = parse_stop_reason(*said);
    if (!s.stop_reason)
      read.ignored.push_back("unknown stop_reason '" + *said +
                             "' (known: " + spellings(kStopReasonNames) + "); loaded as null");
  }
  s.label = optional_field<std::string>(saved, "label");
  s.max_samples = optional_field<std::uint64_t>(saved, "max_samples");
  s.duration_s = optional_field<double>(saved, "duration_s");
  s.auto_stop_coverage = optional_field<double>(saved, "auto_stop_coverage");
  s.rate_hz = optional_field<double>(saved, "rate_hz").value_or(0);
  if (const auto first = optional_field<std::string>(saved, "first_sample_at"))
    s.first_sample_at = parse_utc_iso8601(*first);
  if (const auto last = optional_field<std::string>(saved, "last_sample_at"))
    s.last_sample_at = parse_utc_iso8601(*last);
  if (saved.contains("bridge") && saved["bridge"].is_object()) s.bridge = saved["bridge"];
  s.chip = string_field(saved, "chip");
  if (!s.chip.empty())
    s.chip_source =
        recorded_chip_source(string_field(saved, "chip_source"), tells_default_chip(saved));
  s.units = string_field(saved, "units");
  // Absent in a file saved before it was recorded: the gain is unknown.
  if (const auto gain = saved.find("gain_code"); gain != saved.end() && !gain->is_null()) {
    const auto chip = protocol::parse_chip(s.chip);
    const auto codes = chip ? protocol::supported_gain_codes(*chip) : std::vector<unsigned>{};
    if (gain->is_number_unsigned() &&
        std::find(codes.begin(), codes.end(), gain->get<std::uint64_t>()) != codes.end())
      s.gain_code = static_cast<std::uint8_t>(gain->get<std::uint64_t>());
    else
      read.ignored.push_back("gain_code " + gain->dump() + " is no gain code of " +
                             (s.chip.empty() ? std::string("its chip (none)") : s.chip) +
                             "; loaded as null");
  }
  s.sample_count = optional_field<std::uint64_t>(saved, "samples").value_or(0);
  if (const auto record = saved.find("unwritten_samples");
      record != saved.end() && !record->is_null()) {
    const auto on_disk = record->is_object()
                             ? optional_field<std::uint64_t>(*record, "samples_on_disk")
                             : std::nullopt;
    const auto why =
        record->is_object() ? optional_field<std::string>(*record, "why") : std::nullopt;
    if (on_disk && why)
      s.unwritten = UnwrittenSamples{*on_disk, *why};
    else  // the samples routes then take a short file for one cut or edited
      read.ignored.push_back("unwritten_samples " + record->dump() +
                             " is not {samples_on_disk, why}; loaded as none");
  }
  if (saved.contains("coverage") && saved["coverage"].is_object() &&
      read_hit_text(string_field(saved["coverage"], "hit"), s.hit))
    s.regions_hit = static_cast<int>(std::count(s.hit.begin(), s.hit.end(), true));
  read.session = std::move(s);
  return read;
}

}  // namespace magcal::daemon
