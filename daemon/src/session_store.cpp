#include "session_store.hpp"

#include <sys/stat.h>

#include <algorithm>
#include <cmath>
#include <deque>

#include "log.hpp"
#include "magcal/fit/fit.hpp"
#include "storage.hpp"
#include "utc_time.hpp"

namespace magcal::daemon {

namespace fs = std::filesystem;
using nlohmann::json;
using SystemClock = std::chrono::system_clock;

namespace {

// The center estimate for live coverage is a sphere fit of at most this many samples (evenly
// strided): enough for a center good to well under 1 % of the radius, cheap on the I/O thread.
constexpr std::size_t kCenterFitSamples = 2000;
// Re-classify every sample when the center moved more than this share of the radius; otherwise
// only new samples are classified.
constexpr double kCenterMoveFraction = 0.01;
// Unwritten sample bytes kept for a broken disk before giving up on the file (~2 M samples).
constexpr std::size_t kMaxPendingBytes = 64u << 20;
// Window of the live rate estimate.
constexpr auto kRateWindow = std::chrono::seconds(2);

std::optional<SystemClock::time_point> parse_iso8601(const std::string& text) {
  struct tm parts {};
  int year = 0, month = 0, day = 0, hour = 0, minute = 0, second = 0;
  char zulu = 0;
  if (std::sscanf(text.c_str(), "%4d-%2d-%2dT%2d:%2d:%2d%c", &year, &month, &day, &hour, &minute,
                  &second, &zulu) != 7 ||
      zulu != 'Z')
    return std::nullopt;
  parts.tm_year = year - 1900;
  parts.tm_mon = month - 1;
  parts.tm_mday = day;
  parts.tm_hour = hour;
  parts.tm_min = minute;
  parts.tm_sec = second;
  return SystemClock::from_time_t(timegm(&parts));
}

// Session ids are "YYYYMMDD-HHMMSS-N" (UTC start time, then a counter that only grows).
std::optional<std::uint64_t> session_number(const std::string& id) {
  const auto dash = id.rfind('-');
  if (dash == std::string::npos || dash + 1 >= id.size() || id.size() > 64) return std::nullopt;
  std::uint64_t number = 0;
  for (std::size_t i = dash + 1; i < id.size(); ++i) {
    if (id[i] < '0' || id[i] > '9') return std::nullopt;
    number = number * 10 + static_cast<std::uint64_t>(id[i] - '0');
  }
  return number;
}

std::optional<SystemClock::time_point> time_of_session_id(const std::string& id) {
  int year = 0, month = 0, day = 0, hour = 0, minute = 0, second = 0;
  if (std::sscanf(id.c_str(), "%4d%2d%2d-%2d%2d%2d", &year, &month, &day, &hour, &minute,
                  &second) != 6)
    return std::nullopt;
  char text[32];
  std::snprintf(text, sizeof text, "%04d-%02d-%02dT%02d:%02d:%02dZ", year, month, day, hour, minute,
                second);
  return parse_iso8601(text);
}

std::optional<SystemClock::time_point> modification_time(const fs::path& path) {
  struct stat info {};
  if (::stat(path.c_str(), &info) != 0) return std::nullopt;
  return SystemClock::from_time_t(info.st_mtime);
}

double seconds_between(SystemClock::time_point from, SystemClock::time_point to) {
  return std::chrono::duration<double>(to - from).count();
}

}  // namespace

struct SessionStore::Session {
  std::string id;
  std::uint64_t number = 0;
  std::optional<std::string> label;
  bool collecting = false;
  SystemClock::time_point started_at;
  std::optional<SystemClock::time_point> stopped_at;
  Clock::time_point started_steady;  // for duration_s and the rate while collecting
  std::optional<std::string> stop_reason;
  std::optional<std::uint64_t> max_samples;
  std::optional<double> duration_s;
  std::optional<double> auto_stop_coverage;

  std::uint64_t sample_count = 0;        // authoritative (old sessions release their samples)
  std::vector<Eigen::Vector3d> samples;  // held for the newest session only, counts
  double rate_hz = 0;
  std::deque<std::pair<Clock::time_point, std::uint64_t>> rate_window;

  // Live coverage: directions of (m - center) of every sample, by region.
  std::optional<Eigen::Vector3d> center;
  std::vector<bool> hit = std::vector<bool>(fit::kCoverageRegions, false);
  int regions_hit = 0;
  std::size_t classified = 0;         // samples[0, classified) are in `hit`
  std::size_t center_fitted_for = 0;  // sample count of the last center estimate

  std::optional<json> result;  // latest fit of this session (result JSON)
  std::uint64_t result_seq = 0;
  std::string fitted_at;

  fs::path directory;
  bool files_ready = false;  // directory, session.json and samples.csv exist
  storage::SampleLog log;
  bool log_broken = false;  // gave up writing samples.csv (disk broken too long)
};

SessionStore::SessionStore(fs::path state_dir) : state_dir_(std::move(state_dir)) {}
SessionStore::~SessionStore() = default;

SessionStore::Session* SessionStore::current_locked() {
  return sessions_.empty() ? nullptr : sessions_.back().get();
}

SessionStore::Session* SessionStore::find_locked(const std::string& id) {
  for (auto& session : sessions_)
    if (session->id == id) return session.get();
  return nullptr;
}

void SessionStore::storage_failed_locked(const std::string& message) {
  if (storage_ok_ || storage_error_ != message)
    log::warning("storage: " + message + " (collection goes on in memory)");
  storage_ok_ = false;
  storage_error_ = message;
}

void SessionStore::storage_succeeded_locked() {
  if (!storage_ok_) log::notice("storage: writing to " + state_dir_.string() + " again");
  storage_ok_ = true;
  storage_error_.reset();
}

json SessionStore::session_object_locked(const Session& s) const {
  std::string hit(s.hit.size(), '0');
  for (std::size_t i = 0; i < s.hit.size(); ++i)
    if (s.hit[i]) hit[i] = '1';
  const double regions = static_cast<double>(s.hit.size());
  auto optional_json = [](const auto& value) -> json {
    if (value) return *value;
    return nullptr;
  };
  return {
      {"id", s.id},
      {"label", optional_json(s.label)},
      {"state", s.collecting ? "collecting" : "stopped"},
      {"started_at", utc_iso8601(s.started_at)},
      {"stopped_at", s.stopped_at ? json(utc_iso8601(*s.stopped_at)) : json(nullptr)},
      {"samples", s.sample_count},
      {"rate_hz", std::round(s.rate_hz * 100) / 100},
      {"stop_reason", optional_json(s.stop_reason)},
      {"coverage",
       {{"fraction", static_cast<double>(s.regions_hit) / regions},
        {"regions_total", s.hit.size()},
        {"regions_hit", s.regions_hit},
        {"hit", hit}}},
      {"has_result", s.result.has_value()},
      {"max_samples", optional_json(s.max_samples)},
      {"duration_s", optional_json(s.duration_s)},
      {"auto_stop_coverage", optional_json(s.auto_stop_coverage)},
  };
}

void SessionStore::persist_session_locked(Session& s) {
  if (auto error = storage::make_directory(s.directory)) {
    storage_failed_locked(*error);
    return;
  }
  json saved = session_object_locked(s);
  saved["format_version"] = 1;
  if (auto error = storage::write_file_atomic(s.directory / "session.json", saved.dump(2) + "\n"))
    storage_failed_locked(*error);
}

void SessionStore::ensure_files_locked(Session& s) {
  if (s.files_ready || s.log_broken) return;
  persist_session_locked(s);
  if (!fs::exists(s.directory / "session.json")) return;
  if (auto error = s.log.open(s.directory / "samples.csv")) {
    storage_failed_locked(*error);
    return;
  }
  s.files_ready = true;
}

void SessionStore::flush_locked(Session& s) {
  if (s.log_broken) return;
  ensure_files_locked(s);
  if (!s.files_ready) {
    if (s.log.pending_bytes() > kMaxPendingBytes) {
      s.log.discard_pending();
      s.log_broken = true;
      log::error("storage: giving up on the samples file of session " + s.id +
                 "; its samples are kept in memory only");
    }
    return;
  }
  if (auto error = s.log.flush()) {
    storage_failed_locked(*error);
    if (s.log.pending_bytes() > kMaxPendingBytes) {
      s.log.discard_pending();
      s.log.close();
      s.log_broken = true;
      log::error("storage: giving up on " + (s.directory / "samples.csv").string() +
                 "; the session's samples are kept in memory only");
    }
    return;
  }
  storage_succeeded_locked();
}

void SessionStore::refresh_coverage_locked(Session& s) {
  const std::size_t count = s.samples.size();
  if (count < 8) return;
  // Refit the center when the sample count grew by 10 % (at least 50): early on that is often,
  // later rarely, and a session of an hour costs a handful of fits per minute.
  const std::size_t refit_step = std::max<std::size_t>(50, s.center_fitted_for / 10);
  if (!s.center || count >= s.center_fitted_for + refit_step) {
    s.center_fitted_for = count;
    const std::size_t stride = std::max<std::size_t>(1, count / kCenterFitSamples);
    std::vector<Eigen::Vector3d> subset;
    subset.reserve(count / stride + 1);
    for (std::size_t i = 0; i < count; i += stride) subset.push_back(s.samples[i]);
    const auto sphere = fit::fit_sphere(subset);
    if (sphere && std::isfinite(sphere->radius) && sphere->radius > 0 &&
        sphere->center.allFinite()) {
      if (!s.center || (sphere->center - *s.center).norm() > kCenterMoveFraction * sphere->radius) {
        s.center = sphere->center;
        std::fill(s.hit.begin(), s.hit.end(), false);
        s.regions_hit = 0;
        s.classified = 0;
      }
    }
  }
  if (!s.center) return;
  for (; s.classified < count; ++s.classified) {
    const Eigen::Vector3d direction = s.samples[s.classified] - *s.center;
    if (direction.squaredNorm() == 0) continue;
    const int region = fit::region_of_direction(direction);
    if (region < 0 || region >= static_cast<int>(s.hit.size())) continue;
    const auto index = static_cast<std::size_t>(region);
    if (!s.hit[index]) {
      s.hit[index] = true;
      ++s.regions_hit;
    }
  }
}

void SessionStore::stop_locked(Session& s, const std::string& reason) {
  s.collecting = false;
  s.stopped_at = SystemClock::now();
  s.stop_reason = reason;
  const double elapsed = std::chrono::duration<double>(Clock::now() - s.started_steady).count();
  if (elapsed > 0) s.rate_hz = static_cast<double>(s.sample_count) / elapsed;
  refresh_coverage_locked(s);
  flush_locked(s);
  s.log.close();
  persist_session_locked(s);
  log::info("session " + s.id + " stopped (" + reason + "), " + std::to_string(s.sample_count) +
            " samples");
}

void SessionStore::add_samples(const std::vector<protocol::Sample>& samples,
                               Clock::time_point now) {
  std::lock_guard lock(mutex_);
  Session* s = current_locked();
  if (s == nullptr || !s->collecting) return;
  for (const auto& sample : samples) {
    if (s->max_samples && s->sample_count >= *s->max_samples) break;
    const Eigen::Vector3d value(sample.x, sample.y, sample.z);
    s->samples.push_back(value);
    s->log.append(value);
    ++s->sample_count;
    ++samples_total_;
  }
  if (s->max_samples && s->sample_count >= *s->max_samples) {
    stop_locked(*s, "max_samples");
  } else if (s->duration_s &&
             std::chrono::duration<double>(now - s->started_steady).count() >= *s->duration_s) {
    stop_locked(*s, "duration");
  }
}

void SessionStore::tick(Clock::time_point now) {
  std::lock_guard lock(mutex_);
  if (!unsaved_results_.empty()) retry_unsaved_results_locked();
  Session* s = current_locked();
  if (s == nullptr || !s->collecting) return;
  if (s->duration_s &&
      std::chrono::duration<double>(now - s->started_steady).count() >= *s->duration_s) {
    stop_locked(*s, "duration");
    return;
  }
  refresh_coverage_locked(*s);
  if (s->auto_stop_coverage &&
      static_cast<double>(s->regions_hit) / static_cast<double>(s->hit.size()) >=
          *s->auto_stop_coverage) {
    stop_locked(*s, "coverage");
    return;
  }
  s->rate_window.emplace_back(now, s->sample_count);
  while (s->rate_window.size() > 2 && now - s->rate_window.front().first > kRateWindow)
    s->rate_window.pop_front();
  const auto& [then, count_then] = s->rate_window.front();
  const double span = std::chrono::duration<double>(now - then).count();
  if (span >= 0.4) {
    s->rate_hz = static_cast<double>(s->sample_count - count_then) / span;
  } else {
    const double elapsed = std::chrono::duration<double>(now - s->started_steady).count();
    if (elapsed > 0) s->rate_hz = static_cast<double>(s->sample_count) / elapsed;
  }
  flush_locked(*s);
}

void SessionStore::flush() {
  std::lock_guard lock(mutex_);
  Session* s = current_locked();
  if (s != nullptr && s->collecting) flush_locked(*s);
}

std::optional<json> SessionStore::start(const StartRequest& request) {
  std::lock_guard lock(mutex_);
  Session* previous = current_locked();
  if (previous != nullptr && previous->collecting) return std::nullopt;
  if (previous != nullptr) {
    // Only the newest session keeps its samples in memory; the older ones are on disk.
    previous->samples.clear();
    previous->samples.shrink_to_fit();
  }
  auto s = std::make_unique<Session>();
  s->number = next_session_number_++;
  s->started_at = SystemClock::now();
  s->started_steady = Clock::now();
  s->id = format_utc(s->started_at, "%Y%m%d-%H%M%S") + "-" + std::to_string(s->number);
  s->label = request.label;
  s->max_samples = request.max_samples;
  s->duration_s = request.duration_s;
  s->auto_stop_coverage = request.auto_stop_coverage;
  s->collecting = true;
  s->directory = state_dir_ / "sessions" / s->id;
  ensure_files_locked(*s);
  if (s->files_ready) storage_succeeded_locked();
  log::info("session " + s->id + " started" + (s->label ? " (" + *s->label + ")" : ""));
  sessions_.push_back(std::move(s));
  return session_object_locked(*sessions_.back());
}

std::optional<json> SessionStore::stop() {
  std::lock_guard lock(mutex_);
  Session* s = current_locked();
  if (s == nullptr || !s->collecting) return std::nullopt;
  stop_locked(*s, "requested");
  return session_object_locked(*s);
}

std::optional<FitSnapshot> SessionStore::snapshot() {
  std::lock_guard lock(mutex_);
  Session* s = current_locked();
  if (s == nullptr) return std::nullopt;
  return FitSnapshot{s->id, s->samples};
}

bool SessionStore::write_result_files_locked(Session& s, const json& session_file) {
  if (auto error = storage::make_directory(s.directory)) {
    storage_failed_locked(*error);
    return false;
  }
  if (auto error =
          storage::write_file_atomic(s.directory / "result.json", session_file.dump(2) + "\n")) {
    storage_failed_locked(*error);
    return false;
  }
  // latest_result.json names the newest fit only: an older retried result must not replace it.
  if (latest_ && latest_->session_id == s.id &&
      latest_->result_seq == session_file.value("result_seq", std::uint64_t{0})) {
    json latest = session_file;
    latest["session_id"] = s.id;
    if (auto error =
            storage::write_file_atomic(state_dir_ / "latest_result.json", latest.dump(2) + "\n")) {
      storage_failed_locked(*error);
      return false;
    }
  }
  return true;
}

void SessionStore::retry_unsaved_results_locked() {
  // A fit made while the disk was failing is written once it takes writes again, so a restart
  // after the disk recovered does not lose it.
  for (auto it = unsaved_results_.begin(); it != unsaved_results_.end();) {
    Session* s = find_locked(it->first);
    if (s == nullptr) {
      it = unsaved_results_.erase(it);
      continue;
    }
    if (!write_result_files_locked(*s, it->second)) return;  // still failing: next tick
    persist_session_locked(*s);                              // has_result
    log::notice("storage: saved the result of session " + s->id + " written late");
    it = unsaved_results_.erase(it);
  }
  const Session* current = current_locked();
  if (current == nullptr || !current->collecting) storage_succeeded_locked();
}

std::uint64_t SessionStore::store_result(const std::string& session_id, const json& result,
                                         const std::string& verdict) {
  std::lock_guard lock(mutex_);
  Session* s = find_locked(session_id);
  if (s == nullptr) return 0;
  const std::uint64_t seq = ++result_seq_;
  s->result = result;
  s->result_seq = seq;
  s->fitted_at = utc_iso8601(SystemClock::now());
  latest_ = LatestResult{s->id, s->fitted_at, verdict, seq, result};
  const json session_file = {
      {"result_seq", seq}, {"fitted_at", s->fitted_at}, {"verdict", verdict}, {"result", result}};
  unsaved_results_.erase(s->id);
  if (!write_result_files_locked(*s, session_file)) unsaved_results_[s->id] = session_file;
  persist_session_locked(*s);  // has_result
  return seq;
}

bool SessionStore::store_verification(const std::string& session_id, const json& verification) {
  std::lock_guard lock(mutex_);
  Session* s = find_locked(session_id);
  if (s == nullptr) return false;
  if (auto error = storage::make_directory(s->directory)) {
    storage_failed_locked(*error);
    return false;
  }
  const json file = {{"verified_at", utc_iso8601(SystemClock::now())},
                     {"verification", verification}};
  if (auto error =
          storage::write_file_atomic(s->directory / "verification.json", file.dump(2) + "\n")) {
    storage_failed_locked(*error);
    return false;
  }
  return true;
}

std::string SessionStore::state() {
  std::lock_guard lock(mutex_);
  const Session* s = current_locked();
  if (s == nullptr) return "idle";
  return s->collecting ? "collecting" : "stopped";
}

json SessionStore::current_session_json() {
  std::lock_guard lock(mutex_);
  const Session* s = current_locked();
  if (s == nullptr) return nullptr;
  return session_object_locked(*s);
}

json SessionStore::sessions_json() {
  std::lock_guard lock(mutex_);
  json list = json::array();
  for (auto it = sessions_.rbegin(); it != sessions_.rend(); ++it)
    list.push_back(session_object_locked(**it));
  return {{"sessions", list}};
}

std::optional<json> SessionStore::session_json(const std::string& id) {
  std::lock_guard lock(mutex_);
  const Session* s = find_locked(id);
  if (s == nullptr) return std::nullopt;
  return session_object_locked(*s);
}

std::optional<json> SessionStore::latest_result() {
  std::lock_guard lock(mutex_);
  if (!latest_) return std::nullopt;
  return latest_->result;
}

std::optional<json> SessionStore::session_result(const std::string& id) {
  std::lock_guard lock(mutex_);
  const Session* s = find_locked(id);
  if (s == nullptr || !s->result) return std::nullopt;
  return *s->result;
}

json SessionStore::latest_result_summary() {
  std::lock_guard lock(mutex_);
  if (!latest_) return nullptr;
  return {{"session_id", latest_->session_id},
          {"fitted_at", latest_->fitted_at},
          {"verdict", latest_->verdict},
          {"result_seq", latest_->result_seq}};
}

json SessionStore::storage_json() {
  std::lock_guard lock(mutex_);
  return {{"ok", storage_ok_},
          {"state_dir", state_dir_.string()},
          {"error", storage_error_ ? json(*storage_error_) : json(nullptr)},
          {"set_aside", set_aside_},
          {"torn_lines_dropped", torn_lines_dropped_}};
}

StoreFigures SessionStore::figures() {
  std::lock_guard lock(mutex_);
  StoreFigures figures;
  if (const Session* s = current_locked()) {
    figures.collecting = s->collecting;
    figures.session_samples = s->sample_count;
  }
  figures.samples_total = samples_total_;
  figures.sessions = sessions_.size();
  figures.result_seq = result_seq_;
  figures.storage_ok = storage_ok_;
  figures.torn_lines_dropped = torn_lines_dropped_;
  figures.files_set_aside = set_aside_.size();
  return figures;
}

// ---------------------------------------------------------------- loading

namespace {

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
  if (!object.is_object()) return {};
  const auto it = object.find(key);
  return it != object.end() && it->is_string() ? it->get<std::string>() : std::string();
}

}  // namespace

void SessionStore::load_session_locked(const fs::path& directory) {
  const std::string id = directory.filename().string();
  const auto number = session_number(id);
  const auto id_time = time_of_session_id(id);
  if (!number || !id_time) {
    log::warning("state dir: ignoring " + directory.string() + " (not a session directory)");
    return;
  }
  auto s = std::make_unique<Session>();
  s->id = id;
  s->number = *number;
  s->directory = directory;
  s->started_at = *id_time;
  bool needs_recovery = false;  // the session was collecting, or its session.json is unusable

  const fs::path session_file = directory / "session.json";
  const auto text = storage::read_small_file(session_file);
  const json saved = text ? json::parse(*text, nullptr, false) : json();
  const bool valid = saved.is_object() && string_field(saved, "id") == id &&
                     saved.contains("state") && saved["state"].is_string();
  if (!valid) {
    if (text) {
      const auto moved = storage::set_aside(session_file);
      log::warning("state dir: " + session_file.string() + " is damaged; set aside as " +
                   (moved ? moved->string() : std::string("(rename failed)")) +
                   ", the session is rebuilt from its samples");
      set_aside_.push_back(moved ? moved->string() : session_file.string());
    } else {
      log::warning("state dir: " + session_file.string() +
                   " is missing; the session is rebuilt from its samples");
    }
    needs_recovery = true;
  } else {
    s->label = optional_field<std::string>(saved, "label");
    if (const auto started = optional_field<std::string>(saved, "started_at"))
      if (const auto when = parse_iso8601(*started)) s->started_at = *when;
    if (const auto stopped = optional_field<std::string>(saved, "stopped_at"))
      s->stopped_at = parse_iso8601(*stopped);
    s->stop_reason = optional_field<std::string>(saved, "stop_reason");
    s->max_samples = optional_field<std::uint64_t>(saved, "max_samples");
    s->duration_s = optional_field<double>(saved, "duration_s");
    s->auto_stop_coverage = optional_field<double>(saved, "auto_stop_coverage");
    s->rate_hz = optional_field<double>(saved, "rate_hz").value_or(0);
    s->sample_count = optional_field<std::uint64_t>(saved, "samples").value_or(0);
    if (saved.contains("coverage") && saved["coverage"].is_object()) {
      const std::string hit = string_field(saved["coverage"], "hit");
      if (hit.size() == s->hit.size()) {
        for (std::size_t i = 0; i < hit.size(); ++i) s->hit[i] = hit[i] == '1';
        s->regions_hit = static_cast<int>(std::count(s->hit.begin(), s->hit.end(), true));
      }
    }
    needs_recovery = saved["state"] != "stopped";
  }
  s->collecting = needs_recovery;  // sorted out in load() once we know which session is newest

  const fs::path result_file = directory / "result.json";
  if (const auto result_text = storage::read_small_file(result_file)) {
    const json stored = json::parse(*result_text, nullptr, false);
    if (stored.is_object() && stored.contains("result") && stored["result"].is_object() &&
        stored.contains("result_seq") && stored["result_seq"].is_number_unsigned()) {
      s->result = stored["result"];
      s->result_seq = stored["result_seq"].get<std::uint64_t>();
      s->fitted_at = string_field(stored, "fitted_at");
      result_seq_ = std::max(result_seq_, s->result_seq);
    } else {
      const auto moved = storage::set_aside(result_file);
      log::warning("state dir: " + result_file.string() + " is damaged; set aside as " +
                   (moved ? moved->string() : std::string("(rename failed)")));
      set_aside_.push_back(moved ? moved->string() : result_file.string());
    }
  }
  next_session_number_ = std::max(next_session_number_, s->number + 1);
  sessions_.push_back(std::move(s));
}

void SessionStore::load() {
  std::lock_guard lock(mutex_);
  const fs::path sessions_dir = state_dir_ / "sessions";
  if (auto error = storage::make_directory(sessions_dir)) {
    storage_failed_locked(*error);
    return;
  }
  std::error_code error;
  for (const auto& entry : fs::directory_iterator(sessions_dir, error)) {
    const std::string name = entry.path().filename().string();
    if (!entry.is_directory() || name.find(".corrupt-") != std::string::npos) continue;
    load_session_locked(entry.path());
  }
  if (error) storage_failed_locked("cannot list " + sessions_dir.string() + ": " + error.message());
  std::sort(sessions_.begin(), sessions_.end(),
            [](const auto& a, const auto& b) { return a->number < b->number; });

  for (std::size_t index = 0; index < sessions_.size(); ++index) {
    Session& s = *sessions_[index];
    const bool newest = index + 1 == sessions_.size();
    if (!newest && !s.collecting) continue;  // older stopped sessions: metadata is enough
    const fs::path samples_file = s.directory / "samples.csv";
    storage::LoadedSamples loaded = storage::read_samples_csv(samples_file);
    if (loaded.error && fs::exists(samples_file)) {
      // Unreadable (e.g. not a regular file): set it aside like any damaged file.
      const auto moved = storage::set_aside(samples_file);
      log::warning("state dir: " + *loaded.error + "; set aside as " +
                   (moved ? moved->string() : std::string("(rename failed)")));
      set_aside_.push_back(moved ? moved->string() : samples_file.string());
    }
    if (loaded.torn_lines > 0) {
      torn_lines_dropped_ += loaded.torn_lines;
      log::notice("state dir: " + samples_file.string() +
                  ": dropped an unterminated last line (the daemon was stopped mid-write)");
    }
    if (loaded.bad_lines > 0) {
      // Keep what parses; the damaged original is set aside for a person to look at.
      const auto moved = storage::set_aside(samples_file);
      std::string rewritten = storage::kSamplesHeader;
      for (const auto& sample : loaded.samples) storage::append_sample_line(rewritten, sample);
      if (auto write_error = storage::write_file_atomic(samples_file, rewritten))
        storage_failed_locked(*write_error);
      log::warning("state dir: " + samples_file.string() + " had " +
                   std::to_string(loaded.bad_lines) + " malformed lines; original set aside as " +
                   (moved ? moved->string() : std::string("(rename failed)")));
      set_aside_.push_back(moved ? moved->string() : samples_file.string());
    }
    s.sample_count = loaded.samples.size();
    s.samples = std::move(loaded.samples);
    if (s.collecting) {
      // It was collecting when the daemon died: what reached the disk is the session.
      s.collecting = false;
      s.stop_reason = "daemon_restart";
      s.stopped_at = modification_time(samples_file).value_or(SystemClock::now());
      if (*s.stopped_at < s.started_at) s.stopped_at = s.started_at;
      const double seconds = seconds_between(s.started_at, *s.stopped_at);
      s.rate_hz = seconds > 0 ? static_cast<double>(s.sample_count) / seconds : 0;
      refresh_coverage_locked(s);
      persist_session_locked(s);
      log::notice("session " + s.id +
                  " was collecting when the daemon stopped; recovered as "
                  "stopped (daemon_restart) with " +
                  std::to_string(s.sample_count) + " samples");
    } else {
      refresh_coverage_locked(s);
    }
    if (!newest) {
      s.samples.clear();
      s.samples.shrink_to_fit();
    }
  }

  // The latest result: latest_result.json, else the newest result of any session.
  const fs::path latest_file = state_dir_ / "latest_result.json";
  if (const auto text = storage::read_small_file(latest_file)) {
    const json stored = json::parse(*text, nullptr, false);
    if (stored.is_object() && stored.contains("result") && stored["result"].is_object() &&
        stored.contains("result_seq") && stored["result_seq"].is_number_unsigned() &&
        stored.contains("session_id") && stored["session_id"].is_string()) {
      latest_ = LatestResult{stored["session_id"].get<std::string>(),
                             string_field(stored, "fitted_at"), string_field(stored, "verdict"),
                             stored["result_seq"].get<std::uint64_t>(), stored["result"]};
      result_seq_ = std::max(result_seq_, latest_->result_seq);
    } else {
      const auto moved = storage::set_aside(latest_file);
      log::warning("state dir: " + latest_file.string() + " is damaged; set aside as " +
                   (moved ? moved->string() : std::string("(rename failed)")));
      set_aside_.push_back(moved ? moved->string() : latest_file.string());
    }
  }
  for (const auto& s : sessions_) {
    if (s->result && (!latest_ || s->result_seq > latest_->result_seq)) {
      latest_ = LatestResult{s->id, s->fitted_at, "", s->result_seq, *s->result};
      if (s->result->contains("quality") && (*s->result)["quality"].is_object())
        latest_->verdict = string_field((*s->result)["quality"], "verdict");
    }
  }
  log::info("state dir " + state_dir_.string() + ": " + std::to_string(sessions_.size()) +
            " sessions" + (latest_ ? ", latest result of " + latest_->session_id : ""));
}

}  // namespace magcal::daemon
