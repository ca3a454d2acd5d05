// One calibration session in memory: its state, limits, samples, live coverage and rate. No
// files and no locks — SessionStore owns the sessions, guards them with its mutex and has them
// written to disk — so every rule here is unit-testable on its own.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "magcal/chip_source.hpp"
#include "magcal/enum_names.hpp"
#include "magcal/protocol/decoder.hpp"
#include "sample_chunks.hpp"

namespace magcal::daemon {

// Why a session stopped collecting ("stop_reason" in the API and session.json).
enum class StopReason {
  requested,       // POST /stop
  max_samples,     // its sample limit
  duration,        // its duration_s
  coverage,        // its auto_stop_coverage
  daemon_restart,  // it was collecting when magcald died; recovered at the next start
  units_changed,   // samples of another unit came (another device at the same path)
  chip_changed,    // samples of another chip came (another device at the same path)
  gain_changed,    // frames at another gain came in a session in counts
};

// The spellings of session.json and the API; web/API.md lists them (daemon_unit_test checks).
inline constexpr EnumName<StopReason> kStopReasonNames[] = {
    {StopReason::requested, "requested"},
    {StopReason::max_samples, "max_samples"},
    {StopReason::duration, "duration"},
    {StopReason::coverage, "coverage"},
    {StopReason::daemon_restart, "daemon_restart"},
    {StopReason::units_changed, "units_changed"},
    {StopReason::chip_changed, "chip_changed"},
    {StopReason::gain_changed, "gain_changed"},
};

inline const char* to_string(StopReason reason) {
  return name_of(kStopReasonNames, reason, "unknown");
}
inline std::optional<StopReason> parse_stop_reason(std::string_view text) {
  return parse_name(kStopReasonNames, text);
}

// "state" of a session (collecting or stopped) and of the store in /status (idle before any
// session, else its newest session's).
enum class SessionState {
  idle,
  collecting,
  stopped,
};

inline constexpr EnumName<SessionState> kSessionStateNames[] = {
    {SessionState::idle, "idle"},
    {SessionState::collecting, "collecting"},
    {SessionState::stopped, "stopped"},
};

inline const char* to_string(SessionState state) {
  return name_of(kSessionStateNames, state, "unknown");
}
inline std::optional<SessionState> parse_session_state(std::string_view text) {
  return parse_name(kSessionStateNames, text);
}

// A session id, "YYYYMMDD-HHMMSS-N": its UTC start time to the second, then a counter each start
// takes above every earlier one's. The counter orders sessions; the time does not (the wall
// clock may be stepped back between two starts).
struct SessionId {
  std::uint64_t number = 0;
  std::chrono::system_clock::time_point started;
};
std::string session_id(std::chrono::system_clock::time_point started, std::uint64_t number);
// nullopt for a name that is no session id (a directory made by hand or another program).
std::optional<SessionId> parse_session_id(const std::string& id);

// Whose count session.coverage is (coverage.source in the API). A fit's coverage — the regions
// of its inliers' calibrated directions K (m - b) — is the one LOW_COVERAGE, coverage_min and
// ready_to_stop read; the estimate only stands in before a session has one.
enum class CoverageSource {
  estimate,  // no fit yet: raw directions around a sphere fit's centre (K = I), every sample
  live_fit,  // the latest live fit's coverage, as /status live_fit.coverage says it
  result,    // the session's stored result's coverage
};

inline constexpr EnumName<CoverageSource> kCoverageSourceNames[] = {
    {CoverageSource::estimate, "estimate"},
    {CoverageSource::live_fit, "live_fit"},
    {CoverageSource::result, "result"},
};

inline const char* to_string(CoverageSource source) {
  return name_of(kCoverageSourceNames, source, "unknown");
}

struct SessionFromJson;

// What reached a session's samples.csv once magcald gave up writing it (a full disk for too
// long): the rest of its samples were never written. Kept in session.json, so a restart still
// tells such a file from one cut or edited since.
struct UnwrittenSamples {
  std::uint64_t samples_on_disk = 0;  // the first this many samples are in the file
  std::string why;                    // the error that kept the rest out
  bool operator==(const UnwrittenSamples&) const = default;
};

class Session {
 public:
  using Clock = std::chrono::steady_clock;
  using SystemClock = std::chrono::system_clock;

  // session.json's "format_version", as written; from version 2 on, its "chip_source" tells
  // magcald's default chip ("default") from --chip's ("configured").
  static constexpr std::uint64_t kFileFormat = 2;
  static constexpr std::uint64_t kFileFormatChipDefault = 2;

  Session();

  // Appends samples up to max_samples (counts; the rest are dropped). `on_sample` sees each kept
  // one (the store appends its CSV line). Returns why the session must stop now, if it must:
  // max_samples or duration.
  template <class OnSample>
  std::optional<StopReason> add(std::span<const protocol::Sample> batch, Clock::time_point now,
                                OnSample&& on_sample) {
    const std::uint64_t count_before = sample_count;
    for (const auto& sample : batch) {
      if (max_samples && sample_count >= *max_samples) break;
      const Eigen::Vector3d value(sample.x, sample.y, sample.z);
      samples.push_back(value);
      on_sample(value);
      ++sample_count;
    }
    if (sample_count > count_before) arrived(now);
    if (max_samples && sample_count >= *max_samples) return StopReason::max_samples;
    if (duration_reached(now)) return StopReason::duration;
    return std::nullopt;
  }
  // One session, one chip: each chip has its own axes and driver, so a fit or an export of two
  // chips' samples would be wrong. The chip that counts is the samples' own (a binary frame's
  // chip id; a text line names none), not identify's answer or --chip, which only say what the
  // session starts with. The first samples fix it: a frame's chip replaces the start's (no
  // sample is of that one yet), text lines keep it. True when `chip` or `chip_source` changed.
  bool adopt_chip(std::span<const protocol::Sample> batch);
  // How many of `batch`'s first samples are of the session's chip; the rest must not be added.
  // Not of it: a frame naming another chip (another bridge at the same path, or this one
  // re-identified), a text line in a session whose frames named their chip (its chip is
  // unknown), and a frame in a session of text lines, even one naming its --chip or default
  // chip: a binary bridge plugged in where a sketch printed lines is another device, whose
  // chip the lines never said.
  std::size_t samples_of_its_chip(std::span<const protocol::Sample> batch) const;
  // One session in counts, one gain: a count is a field only at its gain, so counts of two
  // gains lie on no one ellipsoid (other units convert each frame by its own gain). The first
  // frame's gain code is the session's; text lines carry none.
  void adopt_gain(std::span<const protocol::Sample> batch);
  // `batch`'s first `taken` samples joined the session: in a physical unit a frame at another
  // gain than gain_code leaves the session of no one gain. True when gain_code changed.
  bool joined_at_gains(std::span<const protocol::Sample> batch, std::size_t taken);
  // How many of `batch`'s first samples may join the session by their gain: all but in
  // counts, where a frame at another gain code than the session's (a replugged bridge back at
  // its default range, /device/config) and the rest must not be added.
  std::size_t samples_of_its_gain(std::span<const protocol::Sample> batch) const;
  // Every ~0.5 s while collecting: the duration and coverage limits and the coverage.
  // Returns why the session must stop now (duration or coverage), if it must.
  std::optional<StopReason> tick(Clock::time_point now);
  // Collecting → stopped with `reason` at `now` (steady); the final coverage. stopped_at is
  // started_at plus the steady time since the start, as the samples' times are: a wall clock
  // stepped meanwhile never puts it before started_at or before the last sample.
  void stop(StopReason reason, Clock::time_point now);
  // The estimate: classifies new samples by region (fit::coverage_region) with K = I around a
  // sphere fit's centre (refitted as the session grows). Nothing once a fit's coverage is the
  // session's: the session shows that fit's figure, not one of its own beside it.
  void refresh_coverage();
  // The live fit's coverage (its `hit`, one per region) becomes the session's, as it is.
  void adopt_fit_coverage(const std::vector<bool>& fit_hit);
  // A stored result (result JSON) of this session: its coverage becomes the session's. False
  // when the result carries no usable coverage (the session's is kept).
  bool adopt_result_coverage(const nlohmann::json& fitted);
  double coverage_fraction() const;
  SessionState state() const {
    return collecting ? SessionState::collecting : SessionState::stopped;
  }
  // The session object of the API (web/API.md).
  nlohmann::json to_json() const;
  // session.json: the session object, its format_version and `unwritten` (unwritten_samples).
  nlohmann::json to_file_json() const;
  // A session.json read back (every format_version written so far): what to_file_json wrote,
  // but `result` and `verification` (their own files), and what follows from them
  // (has_result, result_acceptance). A value of no row (stop_reason "banana") is read as null
  // and named in `ignored`; a document that is no session (no object, no session id, no state)
  // is a reason.
  static SessionFromJson from_json(const nlohmann::json& saved);

  std::string id;            // "YYYYMMDD-HHMMSS-N"
  std::uint64_t number = 0;  // N: orders the sessions (SessionId)
  std::optional<std::string> label;
  bool collecting = false;
  SystemClock::time_point started_at;
  std::optional<SystemClock::time_point> stopped_at;
  Clock::time_point started_steady;  // for duration_s and the rate while collecting
  std::optional<StopReason> stop_reason;
  std::optional<std::uint64_t> max_samples;
  std::optional<double> duration_s;          // seconds
  std::optional<double> auto_stop_coverage;  // fraction 0..1
  // Which bridge, chip and sample unit the session was collected from, as they were at its
  // start (device_identity_json; "hmc5883l"...; "uT"...). Null/empty for sessions saved before.
  nlohmann::json bridge;
  std::string chip, units;
  // Who named `chip`: the device, --chip, or nobody (its default); "unrecorded" for a session
  // saved before "default" was written (recorded_chip_source), nullopt for one without a chip.
  std::optional<ChipSource> chip_source;
  // The session's samples name their chip (binary frames), as its first did. In memory only: a
  // session read back from disk never collects again.
  bool chip_named_by_samples = false;
  // The gain code every sample of the session was taken at (samples_of_its_gain), kept in
  // session.json: in counts its first frame's; nullopt for text lines, before the first frame,
  // in a physical unit once a frame at another came (each converted by its own), and for a
  // session saved before it was recorded.
  std::optional<std::uint8_t> gain_code;

  std::uint64_t sample_count = 0;  // authoritative (old sessions release their samples)
  // Set when magcald gave up writing samples.csv; nullopt while every sample reached it or may
  // still. Not in the session object: the samples routes' refusal says it.
  std::optional<UnwrittenSamples> unwritten;
  SampleChunks samples;  // held for the newest session only, counts
  // Why the samples.csv of a session loaded as the newest does not hold the samples its
  // session.json recorded (cut, emptied, unreadable, not a file): then `samples` is empty,
  // sample_count stays the recorded one, and its samples are refused (409
  // SAMPLES_UNAVAILABLE) as an older session's short file is. In memory only (StateDir::load).
  std::optional<std::string> samples_unavailable;
  // When the first and the latest sample arrived (system clock, kept to the millisecond in
  // session.json): rate_hz is the rate between them, so the time before the first sample and
  // after the last (an unplugged device, a stop later) does not dilute it.
  std::optional<SystemClock::time_point> first_sample_at, last_sample_at;
  double rate_hz = 0;
  // rate_hz from sample_count, first_sample_at and last_sample_at: (samples - 1) over the span,
  // 0 before two samples arrived apart.
  void update_rate();

  // session.coverage: a fit's regions, or the estimate's of every sample (CoverageSource).
  CoverageSource coverage_source = CoverageSource::estimate;
  std::vector<bool> hit;
  int regions_hit = 0;
  // The estimate's state: the centre it is seen from, how far it has classified.
  std::optional<Eigen::Vector3d> center;
  std::size_t classified = 0;         // samples[0, classified) are in `hit`
  std::size_t center_fitted_for = 0;  // sample count of the last center estimate

  std::optional<nlohmann::json> result;  // latest fit of this session (result JSON)
  std::uint64_t result_seq = 0;
  std::string fitted_at;
  // Latest verification of this session's samples (POST /verify), its own result_seq.
  std::optional<nlohmann::json> verification;
  std::uint64_t verification_seq = 0;
  std::string verified_at;

 private:
  bool duration_reached(Clock::time_point now) const;
  // `now` (steady) as a wall time: started_at plus the steady time since the start.
  SystemClock::time_point on_start_timeline(Clock::time_point now) const;
  // Samples arrived at `now` (steady): the latest arrival, the first too if it is the first.
  void arrived(Clock::time_point now);
};

// What Session::from_json made of a document: the session, or why the document is none.
struct SessionFromJson {
  std::optional<Session> session;
  std::string error;                 // when there is no session
  std::vector<std::string> ignored;  // values read as null, in words, for the log
};

}  // namespace magcal::daemon
