// SessionStore: the sessions of calibration samples, their persistence in the state dir and
// their results. Thread-safe: the I/O thread adds samples and ticks, HTTP workers start, stop,
// snapshot and store results. Three locks:
//   mutex_           the sessions in memory; every public method takes it briefly and never
//                    does disk I/O under it (so /status never waits for a disk).
//   write_mutex_     the disk: sync() takes it, notes under mutex_ what is not on disk yet
//                    (pending sample lines, session.json versions, results), writes and fsyncs
//                    outside mutex_, then records the outcome under mutex_.
//   document_mutex_  one write of a result.json, verification.json or selftest.json
//                    (write_document), by a sync pass or by store_verification or
//                    store_document, which so never wait for a whole pass (samples,
//                    session.json), only for a document write in progress.
// Order: write_mutex_, document_mutex_, mutex_; none is taken while holding a later one.
// sync() calls its after-sync hook (set_after_sync) with none of them held.
// Fits and sample copies run on chunk views outside both. What one session is and how its
// limits, coverage and rate behave is Session (session.hpp, no files); where the files are and
// how they are read back and recovered is StateDir (state_dir.hpp); writing one session's files
// from a job is write_session_files (session_files.hpp); the store adds the writer's bookkeeping
// to them: which jobs to take, and what their outcomes leave pending.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <variant>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "magcal/protocol/decoder.hpp"
#include "magcal/units.hpp"
#include "sample_chunks.hpp"
#include "samples_reader.hpp"
#include "session.hpp"
#include "session_files.hpp"
#include "state_dir.hpp"
#include "storage.hpp"

namespace magcal::daemon {

struct StartRequest {
  std::optional<std::string> label;
  std::optional<std::uint64_t> max_samples;  // stop after this many samples
  std::optional<double> duration_s;          // stop after this long, seconds
  std::optional<double> auto_stop_coverage;  // stop when coverage fraction reaches this (0..1]
  nlohmann::json bridge;                     // device_identity_json of the device, at the start
  std::string chip, units;                   // the samples' chip and unit, at the start
  ChipSource chip_source = ChipSource::fallback;  // who named `chip`
};

struct FitSnapshot {
  std::string session_id;
  std::vector<Eigen::Vector3d> samples;  // in `units`
  std::string chip, units;  // the session's, from its start; empty for sessions older than that
  ChipSource chip_source = ChipSource::unrecorded;  // who named `chip` (magcal/chip_source.hpp)
  // Why `samples` is not the session's (Session::samples_unavailable): refuse, 409.
  std::optional<std::string> unavailable;
  std::optional<std::uint8_t> gain_code;  // the session's (Session::gain_code)

  // The unit `samples` are in: the recorded one (a restart under another --units keeps it), or
  // `device`, the device's, for a session older than that record.
  Unit unit_or(Unit device) const {
    const auto recorded = parse_unit(units);
    return recorded && *recorded != Unit::unknown ? *recorded : device;
  }
};

// Figures for /metrics.
struct StoreFigures {
  bool collecting = false;
  std::uint64_t session_samples = 0;  // samples of the current (or latest) session
  std::uint64_t samples_total = 0;    // samples collected since start-up, all sessions
  std::size_t sessions = 0;
  std::uint64_t result_seq = 0;
  bool storage_ok = true;
  std::uint64_t torn_lines_dropped = 0;
  std::size_t files_set_aside = 0;
  std::size_t samples_files_rewritten = 0;
};

class SessionStore {
 public:
  using Clock = std::chrono::steady_clock;

  // A session started without max_samples stops there, stop_reason "max_samples": at ~26 B a
  // sample in memory, 5 M samples are ~130 MB (7 h at 200 Hz, 28 h at 50 Hz).
  static constexpr std::uint64_t kDefaultMaxSamples = 5'000'000;

  explicit SessionStore(std::filesystem::path state_dir,
                        std::uint64_t default_max_samples = kDefaultMaxSamples);
  ~SessionStore();
  SessionStore(const SessionStore&) = delete;
  SessionStore& operator=(const SessionStore&) = delete;

  // Reloads sessions, the latest session's samples and the results from the state dir. A session
  // that was collecting comes back stopped with stop_reason "daemon_restart". Never throws for
  // bad files: they are set aside and reported.
  void load();

  // --- I/O thread ---
  // `units` is the unit the samples are in (the decoder's). A session takes the unit of its
  // first samples (it may have started before the format was known); samples of another unit
  // later stop it (stop_reason "units_changed") rather than be mixed with its own, and samples
  // of another chip likewise ("chip_changed", Session::samples_of_its_chip).
  void add_samples(const std::vector<protocol::Sample>& samples, protocol::Units units,
                   Clock::time_point now);
  // Every ~0.5 s: writes pending samples to disk, enforces duration and coverage limits,
  // refreshes the center estimate, the coverage and the rate.
  void tick(Clock::time_point now);
  // Writes everything pending (shutdown).
  void flush();
  // Writes to disk what memory holds and the disk does not yet; see the locks above.
  void sync();
  // Called at the end of every sync(), with no lock of the store held: how one who handed a
  // document to store_document learns that it reached the disk (document_unsaved). An empty
  // function clears it; set and cleared while sync() may run, it waits for a call under way.
  void set_after_sync(std::function<void()> hook);

  // --- HTTP workers ---
  // The new session object, or nullopt when one is already collecting.
  std::optional<nlohmann::json> start(const StartRequest& request);
  // The stopped session object, or nullopt when none is collecting.
  std::optional<nlohmann::json> stop();
  // The samples of the current (collecting, else latest) session; nullopt when there is none.
  std::optional<FitSnapshot> snapshot();
  // Its samples [from, to) (clamped to what it holds). Holds the lock only to take the chunk
  // pointers; the copy is made after, so a long copy does not block the I/O thread or /status.
  std::optional<FitSnapshot> copy_samples(std::size_t from, std::size_t to);
  // The current session's id and how many samples it holds now; nullopt when there is none.
  struct SampleExtent {
    std::string session_id;
    std::size_t samples = 0;
    std::string chip;  // the samples' chip at the session's start, empty for older sessions
    ChipSource chip_source = ChipSource::unrecorded;  // who named `chip` (magcal/chip_source.hpp)
    std::string units;  // the unit the session's samples are stored in, empty for older ones
    std::optional<std::string> unavailable;  // Session::samples_unavailable
  };
  std::optional<SampleExtent> sample_extent();
  // The samples of session `id`: from memory for the newest session, else read from its
  // samples.csv (outside the lock). Else why not: an unknown id, or a file that is missing,
  // unreadable or holds fewer samples than the session recorded.
  std::variant<FitSnapshot, std::string> session_samples(const std::string& id);
  // Session `id`'s samples.csv to be streamed (GET /sessions/{id}/samples): read through once,
  // the only parse of it, and refused as session_samples refuses it; a reply then sends the
  // bytes the check found its rows in, a block at a time, whatever the file's length. `file` is
  // null for the current session: it is served from memory.
  struct SamplesFile {
    std::string session_id, chip, units;  // as FitSnapshot's
    ChipSource chip_source = ChipSource::unrecorded;
    std::size_t samples = 0;  // the samples the check counted: the rows the stream sends
    std::shared_ptr<storage::SamplesReader> file;
    // Where in `file` its rows [from, to) (session_samples_file's, clamped) lie, every line
    // among them a sample the check parsed: sent as they are. Nullopt for a file with malformed
    // lines: `file` is rewound and its rows are parsed again as sent, the bad ones left out.
    struct Bytes {
      std::size_t begin = 0, end = 0;
    };
    std::optional<Bytes> rows;
  };
  std::variant<SamplesFile, std::string> session_samples_file(const std::string& id,
                                                              std::size_t from = 0,
                                                              std::size_t to = SIZE_MAX);
  // Fits and verifications stored after `since_seq` (a result_seq) or, when `since_time` is
  // given, made after that ISO 8601 UTC time, oldest first, at most `limit` of them; see GET
  // /results. Each session has its latest fit and its latest verification.
  struct ResultEntry {
    bool verification = false;  // else a fit
    std::string session_id;
    std::uint64_t result_seq = 0;
    std::string made_at;    // fitted_at or verified_at
    nlohmann::json result;  // the result or verification JSON
  };
  // `latest_seq` gets the newest result_seq when the list was taken (same lock).
  std::vector<ResultEntry> results_since(std::uint64_t since_seq,
                                         const std::optional<std::string>& since_time,
                                         std::size_t limit, std::uint64_t& latest_seq);
  // True when a session's latest fit or verification has this result_seq (/results serves it).
  bool result_stored(std::uint64_t seq);
  // Stores a fit of `session_id`'s samples; returns its result_seq (0 if the session is gone).
  std::uint64_t store_result(const std::string& session_id, const nlohmann::json& result,
                             const std::string& verdict);
  // Notes that a fit of `session_id` was refused with this error (code, message), until the
  // next stored fit: GET /result says why the newest session has none. Kept in memory only.
  void note_refused_fit(const std::string& session_id, const std::string& code,
                        const std::string& message);

  // Publishes a live fit of `session_id` (/status live_fit) and makes its coverage (`fit_hit`,
  // null for a refusal) the session's, in one step under the store's lock: one /status reads
  // the same regions in session.coverage and live_fit.coverage, and auto-stop reads them too.
  // False, and nothing published, when the session is gone or no longer collecting: the fit
  // is then of none of the session's figures (the last one it read, or its result, stands).
  bool publish_live_fit(const std::string& session_id, nlohmann::json live,
                        const std::vector<bool>* fit_hit);
  // The latest live fit published (web/API.md, "live_fit"), null before the first.
  nlohmann::json live_fit_json();

  // Stores `session_id`'s latest verification with the next result_seq, and writes it
  // (sessions/<id>/verification.json, replaced atomically) before returning, without waiting
  // for a sync pass. A failed write is logged and in /status storage, and retried by every sync
  // pass, as a fit's. Returns its result_seq, 0 when the session is gone.
  std::uint64_t store_verification(const std::string& session_id,
                                   const nlohmann::json& verification);
  // Keeps `document` as sessions/<id>/<file> (replaced atomically), not a result: written as a
  // verification is (at once, a failed write retried by every sync pass), and never before the
  // session's session.json is on disk, so a crash leaves no directory without one. False when
  // the session is gone.
  bool store_document(const std::string& session_id, const char* file,
                      const nlohmann::json& document);
  // Whether session `id`'s directory was removed by hand (after its files were closed):
  // nothing of it, a fit or verification of it neither, is written again (storage.removed).
  bool folder_removed(const std::string& id);
  // Whether sessions/<id>/<file> handed to store_document is not on disk yet.
  bool document_unsaved(const std::string& session_id, const char* file);

  SessionState state();                   // idle, collecting or stopped
  nlohmann::json current_session_json();  // null when idle
  nlohmann::json sessions_json();         // {"sessions": [...]} newest first
  std::optional<nlohmann::json> session_json(const std::string& id);
  std::optional<nlohmann::json> latest_result();  // the result JSON
  // GET /result: the newest session's fit, never an older session's, so a script that fits
  // unit B and downloads /result never writes unit A's calibration. Else why there is none.
  struct NewestResult {
    std::optional<nlohmann::json> result;  // the newest session's fit
    std::string session_id;                // the newest session, empty when there is none
    bool collecting = false;               // the newest session is collecting
    std::optional<std::pair<std::string, std::string>> refused;  // its last fit's refusal
    std::string older_fitted;  // the newest older session that has a fit, empty for none
  };
  NewestResult newest_result();
  std::optional<nlohmann::json> session_result(const std::string& id);  // the result JSON
  nlohmann::json latest_result_summary();  // /status latest_result, null before any fit
  nlohmann::json storage_json();           // /status storage
  // A state file read after load that cannot be read (why, "cannot read FILE: ..."): listed
  // in storage.unreadable with those load left in place, until forget_unreadable(why).
  void note_unreadable(const std::string& why);
  void forget_unreadable(const std::string& why);
  // Renames a damaged state file found after load to *.corrupt-* and lists it in
  // storage.set_aside (and files_set_aside) with those load set aside; returns the name to log.
  std::string set_aside(const std::filesystem::path& file);
  // /status's store part, {state, session, storage, latest_result}, from one look at the store
  // (one lock), so `state` and `session.state` always agree.
  nlohmann::json status_json();
  StoreFigures figures();

 private:
  struct Stored;
  // One write of what is pending (under write_mutex_): take each session's job under mutex_,
  // write its files, then the unsaved documents, and record the outcome under mutex_; true
  // when it found a samples file deleted, which the next pass rewrites.
  bool sync_pass();
  // What `session` needs written (its pending bytes move into the job); nullopt for nothing.
  std::optional<SyncJob> take_sync_job_locked(Stored& session);
  // What reached the disk (write_session_files' outcome of `job`): session.json's version,
  // unwritten bytes back in front.
  void record_sync_job_locked(Stored& session, const SyncJob& job, const SyncOutcome& outcome);
  // A document of a session (result, verification, self-tests): its id and the file's name.
  using DocumentKey = std::pair<std::string, std::string>;
  // Writes the unsaved document `file` of `session_id` (latest_result.json too for the newest
  // fit), under document_mutex_; nullopt when written, nothing was unsaved or the session's
  // session.json is not on disk yet (the sync pass that writes it writes the document after),
  // else the error.
  std::optional<std::string> write_document(const std::string& session_id, const std::string& file);
  Stored* current_locked();
  Stored* find_locked(const std::string& id);
  void stop_locked(Stored& session, StopReason reason);
  // Its directory is gone though its session.json had reached the disk: deleted by hand.
  void folder_removed_locked(Stored& session);
  nlohmann::json storage_json_locked() const;
  nlohmann::json latest_result_summary_locked() const;
  SessionState state_locked() const;
  // Marks the session's session.json as out of date (sync() writes it).
  static void changed_locked(Stored& session);
  void tick_locked(Clock::time_point now);
  std::optional<nlohmann::json> start_locked(const StartRequest& request);
  std::uint64_t store_result_locked(const std::string& session_id, const nlohmann::json& result,
                                    const std::string& verdict);
  void add_samples_locked(Stored& session, const std::vector<protocol::Sample>& samples,
                          protocol::Units units, Clock::time_point now);
  void storage_failed_locked(const std::string& message);
  void storage_succeeded_locked();

  const StateDir state_dir_;
  const std::uint64_t default_max_samples_;
  std::mutex write_mutex_;     // held by sync() while it writes; see the header comment
  std::mutex document_mutex_;  // held by write_document while it writes
  std::mutex mutex_;
  std::mutex after_sync_mutex_;  // guards after_sync_, held while it runs
  std::function<void()> after_sync_;
  std::vector<std::unique_ptr<Stored>> sessions_;  // oldest first
  std::uint64_t next_session_number_ = 1;
  std::uint64_t result_seq_ = 0;
  std::uint64_t samples_total_ = 0;
  std::optional<LatestResult> latest_;
  nlohmann::json live_fit_;  // publish_live_fit's; stays after its session stops
  // A document not written yet, and how its writing went so far (for the log).
  struct UnsavedDocument {
    nlohmann::json content;           // the file's content
    std::size_t failed_writes = 0;    // writes of it that failed
    bool waited_for_session = false;  // held back until its session.json was on disk
  };
  // Until write_document has written them.
  std::map<DocumentKey, UnsavedDocument> unsaved_documents_;
  // storage health
  bool storage_ok_ = true;
  std::optional<std::string> storage_error_;
  std::vector<std::string> set_aside_;   // files renamed *.corrupt-*
  std::vector<std::string> unreadable_;  // files left in place at load, unreadable (why)
  std::vector<std::string> incomplete_;  // the newest session's samples.csv short at load (why)
  std::vector<StateDir::Loaded::Skipped> skipped_;  // directories not loaded as sessions
  std::vector<std::string> rewritten_;  // samples files deleted while open and rewritten
  std::vector<std::string> removed_;    // sessions whose directory was removed (folder_removed)
  std::uint64_t torn_lines_dropped_ = 0;
};

}  // namespace magcal::daemon
