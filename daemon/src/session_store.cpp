#include "session_store.hpp"

#include <algorithm>
#include <cstdlib>
#include <iterator>
#include <span>

#include "log.hpp"
#include "storage.hpp"
#include "utc_time.hpp"

namespace magcal::daemon {

namespace fs = std::filesystem;
using nlohmann::json;
using SystemClock = std::chrono::system_clock;

namespace {

// Unwritten sample bytes kept for a broken disk before giving up on the file (~2 M samples).
constexpr std::size_t kMaxPendingBytes = 64u << 20;

// kMaxPendingBytes, or MAGCAL_UNWRITTEN_LIMIT_BYTES when set: a test lowers it to reach the
// give-up on a small full disk without sending 64 MiB of samples. Unset, read once.
std::size_t max_pending_bytes() {
  static const std::size_t limit = [] {
    const char* text = std::getenv("MAGCAL_UNWRITTEN_LIMIT_BYTES");
    const unsigned long long asked = text != nullptr ? std::strtoull(text, nullptr, 10) : 0;
    return asked > 0 ? static_cast<std::size_t>(asked) : kMaxPendingBytes;
  }();
  return limit;
}

// Who named a session's chip, for its /samples line and its results. The loader gives every
// session with a chip one (StateDir, recorded_chip_source); a session with none has no chip.
ChipSource chip_source_of(const Session& s) {
  return s.chip_source.value_or(ChipSource::unrecorded);
}

}  // namespace

struct SessionStore::Stored : Session {
  Stored() = default;
  explicit Stored(Session&& loaded) : Session(std::move(loaded)) {}
  // Under mutex_:
  std::string pending;              // sample lines not yet handed to the writer
  std::uint64_t version = 0;        // bumped by every change session.json shows
  std::uint64_t saved_version = 0;  // the version session.json on disk has
  bool close_log = false;           // stopped: close samples.csv once everything is written
  // A session.json of it is on disk (written, or loaded with its directory): its directory may
  // take a result.json or verification.json, which a crash would otherwise leave in a
  // directory without a session.json.
  bool session_on_disk = false;
  // The sample lines the writer knows reached samples.csv (a loaded session: all it recorded,
  // or what its `unwritten` record says). Fewer than sample_count while a disk error keeps the
  // rest unwritten, or for good once the writer gave up on the file (then `unwritten` says so
  // in session.json); `unwritten_why` is the error that kept the last ones out.
  std::uint64_t samples_on_disk = 0;
  std::string unwritten_why;
  // The error (code, message) of the last fit refused since its last stored one.
  std::optional<std::pair<std::string, std::string>> refused_fit;
  // Its directory was removed by hand once its files were closed: it is deleted, so nothing of
  // it is written again (a write would make the directory anew); served from memory until
  // the restart.
  bool folder_removed = false;
  // Under write_mutex_: the writer's side, samples.csv's fd, whose bytes are `pending`.
  SessionFiles files;
};

SessionStore::SessionStore(fs::path state_dir, std::uint64_t default_max_samples)
    : state_dir_(std::move(state_dir)), default_max_samples_(default_max_samples) {}

SessionStore::~SessionStore() = default;

SessionStore::Stored* SessionStore::current_locked() {
  return sessions_.empty() ? nullptr : sessions_.back().get();
}

SessionStore::Stored* SessionStore::find_locked(const std::string& id) {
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
  if (!storage_ok_) log::notice("storage: writing to " + state_dir_.root().string() + " again");
  storage_ok_ = true;
  storage_error_.reset();
}

void SessionStore::changed_locked(Stored& s) {
  ++s.version;
}

void SessionStore::sync() {
  {
    std::lock_guard writer(write_mutex_);
    // A samples file found deleted in a pass is rewritten by the next one, at once.
    if (sync_pass()) sync_pass();
  }
  std::lock_guard hook(after_sync_mutex_);
  if (after_sync_) after_sync_();
}

void SessionStore::set_after_sync(std::function<void()> hook) {
  std::lock_guard lock(after_sync_mutex_);
  after_sync_ = std::move(hook);
}

bool SessionStore::sync_pass() {
  std::vector<Stored*> sessions;  // of each job
  std::vector<SyncJob> jobs;
  std::vector<DocumentKey> documents;  // results, verifications, self-tests not on disk yet
  {
    std::lock_guard lock(mutex_);
    for (auto& owned : sessions_) {
      if (auto job = take_sync_job_locked(*owned)) {
        sessions.push_back(owned.get());
        jobs.push_back(std::move(*job));
      }
    }
    for (const auto& [key, content] : unsaved_documents_) documents.push_back(key);
  }
  if (jobs.empty() && documents.empty()) return false;

  std::vector<SyncOutcome> outcomes;
  std::vector<std::string> errors;
  std::vector<std::string> rewritten;  // what the rewrites did, for /status and the log
  bool deleted_found = false;
  for (std::size_t i = 0; i < jobs.size(); ++i) {
    Stored& s = *sessions[i];
    outcomes.push_back(write_session_files(state_dir_, jobs[i], s.files, [&] {
      std::lock_guard lock(mutex_);  // now, so this pass's documents may follow it
      s.session_on_disk = true;
    }));
    SyncOutcome& outcome = outcomes.back();
    deleted_found |= outcome.deleted_found;
    errors.insert(errors.end(), outcome.errors.begin(), outcome.errors.end());
    for (auto& message : outcome.rewritten) rewritten.push_back(std::move(message));
  }
  // After session.json, which says the session has a result.
  for (const auto& [session_id, file] : documents)
    if (auto error = write_document(session_id, file)) errors.push_back(*error);

  std::lock_guard lock(mutex_);
  for (std::size_t i = 0; i < jobs.size(); ++i)
    record_sync_job_locked(*sessions[i], jobs[i], outcomes[i]);
  for (const auto& error : errors) storage_failed_locked(error);
  for (auto& message : rewritten) {
    log::warning("storage: " + message);
    rewritten_.push_back(std::move(message));
  }
  if (errors.empty()) storage_succeeded_locked();
  return deleted_found;
}

std::optional<SyncJob> SessionStore::take_sync_job_locked(Stored& s) {
  if (s.folder_removed) {
    s.pending.clear();
    return std::nullopt;
  }
  SyncJob job;
  job.session_id = s.id;
  job.samples_header = storage::samples_header(s.units);
  job.units = s.units;
  job.open_files = !s.files.files_ready && !s.files.log_broken && !s.files.log_deleted &&
                   (s.collecting || !s.pending.empty());
  // Opened at the start, before the first samples said their unit (add_samples_locked): the
  // header must name theirs. Only a session without samples changes unit, so all are in memory.
  if (s.files.files_ready && !s.files.log_broken && s.files.log_units != s.units &&
      s.samples.size() == s.sample_count) {
    job.rewrite = s.samples.view(0, SIZE_MAX);
    job.relabel = true;
    s.pending.clear();
  }
  if (s.files.log_deleted) {
    // Every sample of the session is in memory: the new file gets them all, so what waited
    // for the old one is not written twice.
    if (s.samples.size() == s.sample_count) {
      job.rewrite = s.samples.view(0, SIZE_MAX);
      s.pending.clear();
    } else if (!s.files.log_broken) {
      s.files.log_broken = true;
      s.pending.clear();
      log::error("storage: the samples file of session " + s.id +
                 " was deleted and its samples are no longer all in memory; it is not "
                 "rewritten");
    }
  }
  if (s.version != s.saved_version || job.open_files || job.rewrite) {
    job.session_file = s.to_file_json().dump(2) + "\n";
    job.version = s.version;
  }
  if (!s.files.log_broken) job.bytes = std::move(s.pending);
  s.pending.clear();
  job.close = s.close_log;
  job.make_directory = !s.session_on_disk || s.files.log.is_open() || job.rewrite;
  if (job.session_file || !job.bytes.empty() || (job.close && s.files.log.is_open())) return job;
  return std::nullopt;
}

void SessionStore::record_sync_job_locked(Stored& s, const SyncJob& job,
                                          const SyncOutcome& outcome) {
  if (outcome.folder_removed) {
    folder_removed_locked(s);
    return;
  }
  if (outcome.session_saved) s.saved_version = std::max(s.saved_version, job.version);
  if (outcome.file_samples) s.samples_on_disk = *outcome.file_samples;
  s.samples_on_disk += outcome.written_samples;
  // The last error is the samples' write, or what kept samples.csv from being opened.
  if (outcome.written < job.bytes.size() && !outcome.errors.empty())
    s.unwritten_why = outcome.errors.back();
  // Unwritten bytes go back in front of what arrived meanwhile: the file never gets a hole.
  if (outcome.written < job.bytes.size()) s.pending.insert(0, job.bytes, outcome.written);
  if (s.pending.size() > max_pending_bytes()) {
    s.pending.clear();
    s.pending.shrink_to_fit();
    s.files.log_broken = true;
    s.files.log.close();
    // Into session.json (once the disk takes it), so a restart does not take the short file
    // for one cut or edited.
    s.unwritten = UnwrittenSamples{s.samples_on_disk, s.unwritten_why};
    changed_locked(s);
    log::error("storage: giving up on the samples file of session " + s.id +
               "; its samples are kept in memory only");
  }
}

void SessionStore::folder_removed_locked(Stored& s) {
  if (s.folder_removed) return;
  s.folder_removed = true;
  s.pending.clear();
  for (auto it = unsaved_documents_.begin(); it != unsaved_documents_.end();)
    it = it->first.first == s.id ? unsaved_documents_.erase(it) : std::next(it);
  removed_.push_back(s.id);
  log::warning("storage: " + state_dir_.session_directory(s.id).full().string() +
               " was removed: session " + s.id +
               " is deleted, so nothing of it is written again (served from memory until "
               "magcald restarts)");
}

bool SessionStore::folder_removed(const std::string& id) {
  std::lock_guard lock(mutex_);
  const Stored* s = find_locked(id);
  return s != nullptr && s->folder_removed;
}

void SessionStore::stop_locked(Stored& s, StopReason reason) {
  s.stop(reason, Clock::now());
  s.close_log = true;  // sync() closes samples.csv once the rest is written
  changed_locked(s);
  log::info("session " + s.id + " stopped (" + to_string(reason) + "), " +
            std::to_string(s.sample_count) + " samples");
}

void SessionStore::add_samples(const std::vector<protocol::Sample>& samples, protocol::Units units,
                               Clock::time_point now) {
  {
    std::lock_guard lock(mutex_);
    Stored* s = current_locked();
    if (s == nullptr || !s->collecting) return;
    try {
      add_samples_locked(*s, samples, units, now);
    } catch (const std::exception& error) {
      // e.g. bad_alloc of a new chunk: the I/O thread goes on collecting; this batch is lost.
      log::error(std::string("session ") + s->id + ": samples dropped: " + error.what());
    }
    if (s->collecting) return;
  }
  sync();  // a limit stopped it: its last samples and session.json to disk now
}

void SessionStore::add_samples_locked(Stored& s, const std::vector<protocol::Sample>& samples,
                                      protocol::Units units, Clock::time_point now) {
  const std::string unit = protocol::to_string(units);
  if (!samples.empty() && s.units != unit) {
    if (s.sample_count > 0) {
      // Another device at the same path, or another format: a fit of both would be wrong.
      log::error("session " + s.id + ": samples in " + unit + " arrived after " +
                 std::to_string(s.sample_count) + " in " + s.units +
                 "; stopped so they are not mixed");
      stop_locked(s, StopReason::units_changed);
      return;
    }
    // Started before the format was known (--format auto hands on --units until the first
    // line): every sample of the session is in the unit of its first ones.
    log::info("session " + s.id + ": its samples are in " + unit + " (recorded " +
              (s.units.empty() ? std::string("none") : s.units) + " at its start)");
    s.units = unit;
    changed_locked(s);
  }
  const std::string recorded = s.chip + " (" + to_string(chip_source_of(s)) + ")";
  const std::string recorded_chip = s.chip;
  if (s.adopt_chip(samples)) {
    if (s.chip != recorded_chip)
      log::info("session " + s.id + ": its samples are of " + s.chip + " (recorded " + recorded +
                " at its start)");
    changed_locked(s);
  }
  s.adopt_gain(samples);
  const std::size_t of_its_chip = s.samples_of_its_chip(samples);
  const std::size_t of_its_gain = s.samples_of_its_gain(samples);
  const std::size_t taken = std::min(of_its_chip, of_its_gain);
  const std::uint64_t count_before = s.sample_count;
  const auto stop_reason =
      s.add(std::span(samples).first(taken), now, [&](const Eigen::Vector3d& value) {
        storage::append_sample_line(s.pending, value);
        ++samples_total_;
      });
  // session.json gets the first sample's time (and gain) now: a daemon that dies later is
  // recovered with the rate measured from it, and with the gain its samples were taken at.
  const auto added = static_cast<std::size_t>(s.sample_count - count_before);
  if ((count_before == 0 && added > 0) || s.joined_at_gains(samples, added)) changed_locked(s);
  if (stop_reason) {
    stop_locked(s, *stop_reason);
  } else if (of_its_gain < of_its_chip) {
    // Counts of two gains are two scales: one fit of both would be wrong, and silently so.
    log::error("session " + s.id + ": frames at gain code " +
               std::to_string(*samples[taken].gain_code) + " arrived after " +
               std::to_string(s.sample_count) + " in counts at gain code " +
               std::to_string(*s.gain_code) + "; stopped so they are not mixed");
    stop_locked(s, StopReason::gain_changed);
  } else if (taken < samples.size()) {
    // Another bridge at the same path, or this one re-identified: exports take one chip's axes.
    const auto& other = samples[taken].chip;
    const std::string ours =
        s.chip_named_by_samples ? " of " + s.chip : " text lines, which name no chip";
    log::error("session " + s.id + ": samples of " +
               (other ? protocol::to_string(*other) : "an unnamed chip (text lines)") +
               " arrived after " + std::to_string(s.sample_count) + ours +
               "; stopped so they are not mixed");
    stop_locked(s, StopReason::chip_changed);
  }
}

void SessionStore::tick(Clock::time_point now) {
  {
    std::lock_guard lock(mutex_);
    tick_locked(now);
  }
  try {
    sync();
  } catch (const std::exception& error) {
    // The I/O thread must go on collecting whatever a file call threw.
    std::lock_guard lock(mutex_);
    storage_failed_locked(std::string("unexpected: ") + error.what());
  }
}

void SessionStore::tick_locked(Clock::time_point now) {
  // What failed to write (e.g. the state dir was unreadable) stays marked and sync() tries it
  // again after every tick, so a restart does not see a stopped session as collecting.
  Stored* s = current_locked();
  if (s == nullptr) return;
  if (const auto stop_reason = s->tick(now)) stop_locked(*s, *stop_reason);
}

void SessionStore::flush() {
  sync();
}

std::optional<json> SessionStore::start(const StartRequest& request) {
  std::optional<json> session;
  {
    std::lock_guard lock(mutex_);
    session = start_locked(request);
  }
  if (session) sync();  // its directory, session.json and samples.csv, before the reply
  return session;
}

std::optional<json> SessionStore::start_locked(const StartRequest& request) {
  Stored* previous = current_locked();
  if (previous != nullptr && previous->collecting) return std::nullopt;
  if (previous != nullptr) {
    // Only the newest session keeps its samples in memory; the older ones are on disk.
    previous->samples.clear();
  }
  auto s = std::make_unique<Stored>();
  s->number = next_session_number_++;
  s->started_at = SystemClock::now();
  s->started_steady = Clock::now();
  s->id = session_id(s->started_at, s->number);
  while (find_locked(s->id) != nullptr) {  // a dir of that name already exists (made by hand)
    s->number = next_session_number_++;
    s->id = session_id(s->started_at, s->number);
  }
  s->label = request.label;
  // Memory is the bound: every session has a sample limit, the default unless asked otherwise.
  s->max_samples = request.max_samples.value_or(default_max_samples_);
  s->duration_s = request.duration_s;
  s->auto_stop_coverage = request.auto_stop_coverage;
  s->bridge = request.bridge;
  s->chip = request.chip;
  s->chip_source = request.chip_source;
  s->units = request.units;
  s->collecting = true;
  changed_locked(*s);
  log::info("session " + s->id + " started" + (s->label ? " (" + *s->label + ")" : ""));
  sessions_.push_back(std::move(s));
  return sessions_.back()->to_json();
}

std::optional<json> SessionStore::stop() {
  std::optional<json> session;
  {
    std::lock_guard lock(mutex_);
    Stored* s = current_locked();
    if (s == nullptr || !s->collecting) return std::nullopt;
    stop_locked(*s, StopReason::requested);
    session = s->to_json();
  }
  sync();  // its samples and session.json on disk before the reply
  return session;
}

std::optional<FitSnapshot> SessionStore::snapshot() {
  return copy_samples(0, SIZE_MAX);
}

std::optional<FitSnapshot> SessionStore::copy_samples(std::size_t from, std::size_t to) {
  FitSnapshot snapshot;
  SampleChunks::View view;
  {
    std::lock_guard lock(mutex_);
    const Stored* s = current_locked();
    if (s == nullptr) return std::nullopt;
    snapshot = FitSnapshot{
        s->id, {}, s->chip, s->units, chip_source_of(*s), s->samples_unavailable, s->gain_code};
    view = s->samples.view(from, to);  // chunk pointers only: the copy is made unlocked
  }
  snapshot.samples = view.copy();
  return snapshot;
}

std::optional<SessionStore::SampleExtent> SessionStore::sample_extent() {
  std::lock_guard lock(mutex_);
  const Stored* s = current_locked();
  if (s == nullptr) return std::nullopt;
  return SampleExtent{s->id,    s->samples.size(),     s->chip, chip_source_of(*s),
                      s->units, s->samples_unavailable};
}

namespace {

// What the writer knows of an older session's samples.csv, taken under the store's lock.
struct WrittenSamples {
  std::uint64_t recorded = 0;  // the samples the session recorded (session.json's count)
  std::uint64_t on_disk = 0;   // ... of them the writer put in the file
  bool given_up = false;       // the writer gave up on the file: the rest never reach it
  std::string why;             // the error that kept the rest out
};

// A loaded session the writer gave up on before a restart has its record only (unwritten).
WrittenSamples written_of(const SessionFiles& files, const Session& s, std::uint64_t on_disk,
                          const std::string& why) {
  return {s.sample_count, std::min(on_disk, s.sample_count),
          files.log_broken || s.unwritten.has_value(),
          why.empty() ? std::string("a storage error") : why};
}

// Why an older session's samples.csv, read as `loaded` (`samples` of them), cannot stand for the
// session as `written` says it was recorded; nullopt when it can.
std::optional<std::string> samples_unavailable(const fs::path& file,
                                               const storage::LoadedSamples& loaded,
                                               std::size_t samples, const WrittenSamples& written) {
  const std::uint64_t recorded = written.recorded;
  // Both counts, as a short file's: what the file should hold is what an operator restores.
  const std::string of_recorded =
      recorded > 0 ? " (0 of the " + std::to_string(recorded) + " samples the session recorded)"
                   : "";
  if (loaded.error) return *loaded.error + of_recorded;
  if (!loaded.exists) return file.string() + " is missing" + of_recorded;
  if (samples >= recorded) return std::nullopt;
  // Verifying or exporting part of a session would pass for the whole.
  std::string why = file.string() + " holds " + std::to_string(samples) + " of the " +
                    std::to_string(recorded) + " samples the session recorded";
  const std::string malformed =
      loaded.bad_lines > 0 ? " (" + std::to_string(loaded.bad_lines) + " malformed lines)" : "";
  if (written.on_disk == recorded) return why + malformed;  // all written: cut or edited since
  // A disk error kept some out: the file is as the writer left it, not cut.
  const std::string unwritten =
      written.given_up
          ? " were never written (magcald gave up on the file after: " + written.why + ")"
          : " are not written yet (" + written.why +
                "; magcald writes them once the disk takes them)";
  if (samples >= written.on_disk)
    return why + ": the other " + std::to_string(recorded - samples) + unwritten +
           "; see /status storage";
  return why + malformed + ", fewer than the " + std::to_string(written.on_disk) +
         " written to it (cut or edited since), and the other " +
         std::to_string(recorded - written.on_disk) + unwritten + "; see /status storage";
}

}  // namespace

std::variant<FitSnapshot, std::string> SessionStore::session_samples(const std::string& id) {
  fs::path file;
  FitSnapshot snapshot;
  WrittenSamples written;  // recorded: 0 for sessions that kept no count
  {
    std::lock_guard lock(mutex_);
    const Stored* s = find_locked(id);
    if (s == nullptr) return "no session '" + id + "'";
    snapshot =
        FitSnapshot{id, {}, s->chip, s->units, chip_source_of(*s), std::nullopt, s->gain_code};
    if (s == current_locked() && !s->samples_unavailable) {
      snapshot.samples = s->samples.view(0, SIZE_MAX).copy();
      return snapshot;
    }
    file = state_dir_.session_file(s->id, StateDir::kSamplesFile).full();
    written = written_of(s->files, *s, s->samples_on_disk, s->unwritten_why);
  }
  // An older session is on disk only; reading it must not hold up the I/O thread or /status.
  storage::LoadedSamples loaded = storage::read_samples_csv(file, written.recorded);
  if (auto why = samples_unavailable(file, loaded, loaded.samples.size(), written))
    return std::move(*why);
  snapshot.samples = std::move(loaded.samples);
  return snapshot;
}

std::variant<SessionStore::SamplesFile, std::string> SessionStore::session_samples_file(
    const std::string& id, std::size_t from, std::size_t to) {
  fs::path path;
  SamplesFile found;
  WrittenSamples written;
  {
    std::lock_guard lock(mutex_);
    const Stored* s = find_locked(id);
    if (s == nullptr) return "no session '" + id + "'";
    found = SamplesFile{id, s->chip, s->units, chip_source_of(*s), 0, nullptr, std::nullopt};
    if (s == current_locked() && !s->samples_unavailable) return found;
    path = state_dir_.session_file(s->id, StateDir::kSamplesFile).full();
    written = written_of(s->files, *s, s->samples_on_disk, s->unwritten_why);
  }
  // Counted as read_samples_csv loads it, so the check refuses what session_samples refuses.
  auto reader = std::make_shared<storage::SamplesReader>(path);
  SamplesFile::Bytes rows;
  std::size_t seen = 0;
  storage::LoadedSamples counted = storage::read_samples(*reader, [&](const Eigen::Vector3d&) {
    if (seen == from) rows.begin = reader->line_begin();
    if (seen < to) rows.end = reader->complete_bytes();
    ++seen;
  });
  const std::size_t samples = counted.sample_count;
  if (from >= std::min(to, samples)) rows.begin = rows.end;
  // Only a malformed line among the rows makes the reply parse them again, to leave it out.
  const bool rows_whole = counted.bad_lines == 0;
  if (!counted.error && !rows_whole && reader->is_open() && !reader->rewind())
    counted.error = reader->error();
  if (auto why = samples_unavailable(path, counted, samples, written)) return std::move(*why);
  found.samples = samples;
  found.file = std::move(reader);
  if (rows_whole) found.rows = rows;
  return found;
}

std::vector<SessionStore::ResultEntry> SessionStore::results_since(
    std::uint64_t since_seq, const std::optional<std::string>& since_time, std::size_t limit,
    std::uint64_t& latest_seq) {
  std::vector<ResultEntry> entries;
  std::lock_guard lock(mutex_);
  latest_seq = result_seq_;
  // fitted_at and verified_at are always "YYYY-MM-DDTHH:MM:SSZ" (utc_iso8601), so text order
  // is time order.
  const auto newer = [&](std::uint64_t seq, const std::string& at) {
    return since_time ? at > *since_time : seq > since_seq;
  };
  for (const auto& s : sessions_) {
    if (s->result && newer(s->result_seq, s->fitted_at))
      entries.push_back({false, s->id, s->result_seq, s->fitted_at, *s->result});
    if (s->verification && newer(s->verification_seq, s->verified_at))
      entries.push_back({true, s->id, s->verification_seq, s->verified_at, *s->verification});
  }
  std::sort(entries.begin(), entries.end(),
            [](const auto& a, const auto& b) { return a.result_seq < b.result_seq; });
  if (entries.size() > limit) entries.resize(limit);
  return entries;
}

bool SessionStore::result_stored(std::uint64_t seq) {
  std::lock_guard lock(mutex_);
  return std::any_of(sessions_.begin(), sessions_.end(), [&](const auto& s) {
    return (s->result && s->result_seq == seq) || (s->verification && s->verification_seq == seq);
  });
}

std::uint64_t SessionStore::store_result(const std::string& session_id, const json& result,
                                         const std::string& verdict) {
  std::uint64_t seq = 0;
  {
    std::lock_guard lock(mutex_);
    seq = store_result_locked(session_id, result, verdict);
  }
  if (seq != 0) sync();  // result.json, latest_result.json, session.json; outside the lock
  return seq;
}

std::uint64_t SessionStore::store_result_locked(const std::string& session_id, const json& result,
                                                const std::string& verdict) {
  Stored* s = find_locked(session_id);
  if (s == nullptr) return 0;
  const std::uint64_t seq = ++result_seq_;
  s->refused_fit.reset();
  s->result = result;
  s->result_seq = seq;
  s->fitted_at = utc_iso8601(SystemClock::now());
  latest_ = LatestResult{s->id, s->fitted_at, verdict, seq, result};
  s->adopt_result_coverage(result);  // the history says what the result says
  json content = sequenced_document_json(kFitDocument, seq, s->fitted_at, result);
  content["verdict"] = verdict;
  unsaved_documents_[{s->id, kFitDocument.file}] = {std::move(content)};  // until written
  changed_locked(*s);                                                     // has_result
  return seq;
}

void SessionStore::note_refused_fit(const std::string& session_id, const std::string& code,
                                    const std::string& message) {
  std::lock_guard lock(mutex_);
  Stored* s = find_locked(session_id);
  if (s != nullptr) s->refused_fit = {code, message};
}

bool SessionStore::publish_live_fit(const std::string& session_id, json live,
                                    const std::vector<bool>* fit_hit) {
  std::lock_guard lock(mutex_);
  Stored* s = find_locked(session_id);
  if (s == nullptr || !s->collecting) return false;
  if (fit_hit != nullptr) {
    s->adopt_fit_coverage(*fit_hit);
    changed_locked(*s);
  }
  live_fit_ = std::move(live);
  return true;
}

json SessionStore::live_fit_json() {
  std::lock_guard lock(mutex_);
  return live_fit_;
}

std::uint64_t SessionStore::store_verification(const std::string& session_id,
                                               const json& verification) {
  std::uint64_t seq = 0;
  {
    std::lock_guard lock(mutex_);
    Stored* s = find_locked(session_id);
    if (s == nullptr) return 0;
    seq = ++result_seq_;
    s->verification = verification;
    s->verification_seq = seq;
    s->verified_at = utc_iso8601(SystemClock::now());
    unsaved_documents_[{s->id, kVerificationDocument.file}] = {
        sequenced_document_json(kVerificationDocument, seq, s->verified_at, verification)};
  }
  // Written now, without write_mutex_: a sync pass stuck on samples does not hold up the reply.
  // A failed write stays unsaved, and every sync pass tries it again; so does one of a session
  // whose session.json is not on disk yet.
  if (auto error = write_document(session_id, kVerificationDocument.file)) {
    std::lock_guard lock(mutex_);
    storage_failed_locked(*error);
  }
  return seq;
}

std::optional<std::string> SessionStore::write_document(const std::string& session_id,
                                                        const std::string& file) {
  // One writer at a time, and it writes what is unsaved when it starts: of two stores of one
  // document the file ends with the newer, whichever thread gets here first.
  std::lock_guard writing(document_mutex_);
  json content;
  bool latest = false;
  bool collecting = false;
  {
    std::lock_guard lock(mutex_);
    const auto it = unsaved_documents_.find({session_id, file});
    if (it == unsaved_documents_.end()) return std::nullopt;  // written meanwhile
    Stored* s = find_locked(session_id);
    if (s == nullptr || s->folder_removed) {
      unsaved_documents_.erase(it);  // nowhere to keep it
      return std::nullopt;
    }
    if (!s->session_on_disk) {
      it->second.waited_for_session = true;  // the pass that writes session.json writes it
      return std::nullopt;
    }
    collecting = s->collecting;
    content = it->second.content;
    // latest_result.json names the newest fit only: an older result must not replace it.
    latest = file == kFitDocument.file && latest_ && latest_->session_id == session_id &&
             latest_->result_seq == content.value("result_seq", std::uint64_t{0});
  }
  // Its session.json reached the disk, so its directory was made: gone now, it was removed.
  // A collecting session's is made anew with its samples file (write_session_files), and the
  // document follows; a stopped session's stays deleted.
  if (session_directory_removed(state_dir_, session_id)) {
    std::lock_guard lock(mutex_);
    if (Stored* s = find_locked(session_id); s != nullptr && !collecting) folder_removed_locked(*s);
    return std::nullopt;
  }
  auto error = storage::write_file_atomic(state_dir_.session_file(session_id, file.c_str()),
                                          content.dump(2) + "\n");
  if (!error && latest) {
    json latest_file = content;
    latest_file["session_id"] = session_id;
    error = storage::write_file_atomic(state_dir_.latest_result_file(), latest_file.dump(2) + "\n");
  }
  std::lock_guard lock(mutex_);
  const auto it = unsaved_documents_.find({session_id, file});
  // Unless a newer one came in meanwhile (its own store, or the next pass, writes that one).
  if (it == unsaved_documents_.end() || it->second.content != content) return error;
  if (error) {
    ++it->second.failed_writes;
    return error;
  }
  // Named by its file without ".json": "the result", "the verification", "the selftest".
  const std::string saved =
      "storage: saved the " + file.substr(0, file.rfind('.')) + " of session " + session_id;
  if (it->second.failed_writes > 0)
    log::notice(saved + ", written late after " + std::to_string(it->second.failed_writes) +
                " failed " + (it->second.failed_writes == 1 ? "write" : "writes"));
  else if (it->second.waited_for_session)
    log::info(saved + ", written after its session.json");
  else if (!storage_ok_)
    log::notice(saved + ", written at once (other writes are failing: " +
                storage_error_.value_or("") + ")");
  unsaved_documents_.erase(it);
  return std::nullopt;
}

bool SessionStore::store_document(const std::string& session_id, const char* file,
                                  const json& content) {
  {
    std::lock_guard lock(mutex_);
    if (find_locked(session_id) == nullptr) return false;
    unsaved_documents_[{session_id, file}] = {content};
  }
  // As a verification: written now, outside the lock (a slow disk never holds up collection),
  // or by the sync pass that writes its session.json, or retried by every pass after a failure.
  if (auto error = write_document(session_id, file)) {
    std::lock_guard lock(mutex_);
    storage_failed_locked(*error);
  }
  return true;
}

bool SessionStore::document_unsaved(const std::string& session_id, const char* file) {
  std::lock_guard lock(mutex_);
  return unsaved_documents_.count({session_id, file}) != 0;
}

SessionState SessionStore::state_locked() const {
  return sessions_.empty() ? SessionState::idle : sessions_.back()->state();
}

SessionState SessionStore::state() {
  std::lock_guard lock(mutex_);
  return state_locked();
}

json SessionStore::status_json() {
  std::lock_guard lock(mutex_);
  // Why the newest session has no fit, when one was refused: the page says what it asks.
  json refusal = nullptr;
  if (!sessions_.empty() && sessions_.back()->refused_fit)
    refusal = {{"session_id", sessions_.back()->id},
               {"code", sessions_.back()->refused_fit->first},
               {"message", sessions_.back()->refused_fit->second}};
  return {{"state", to_string(state_locked())},
          {"session", sessions_.empty() ? json(nullptr) : sessions_.back()->to_json()},
          {"fit_refusal", std::move(refusal)},
          {"storage", storage_json_locked()},
          {"latest_result", latest_result_summary_locked()},
          {"live_fit", live_fit_}};
}

json SessionStore::current_session_json() {
  std::lock_guard lock(mutex_);
  const Stored* s = current_locked();
  if (s == nullptr) return nullptr;
  return s->to_json();
}

json SessionStore::sessions_json() {
  std::lock_guard lock(mutex_);
  json list = json::array();
  for (auto it = sessions_.rbegin(); it != sessions_.rend(); ++it) list.push_back((*it)->to_json());
  return {{"sessions", list}};
}

std::optional<json> SessionStore::session_json(const std::string& id) {
  std::lock_guard lock(mutex_);
  const Stored* s = find_locked(id);
  if (s == nullptr) return std::nullopt;
  return s->to_json();
}

std::optional<json> SessionStore::latest_result() {
  std::lock_guard lock(mutex_);
  if (!latest_) return std::nullopt;
  return latest_->result;
}

SessionStore::NewestResult SessionStore::newest_result() {
  std::lock_guard lock(mutex_);
  NewestResult newest;
  if (sessions_.empty()) return newest;
  const Stored& s = *sessions_.back();
  newest.session_id = s.id;
  if (s.result) {
    newest.result = *s.result;
    return newest;
  }
  newest.collecting = s.collecting;
  newest.refused = s.refused_fit;
  for (auto it = std::next(sessions_.rbegin()); it != sessions_.rend(); ++it)
    if ((*it)->result) {
      newest.older_fitted = (*it)->id;
      break;
    }
  return newest;
}

std::optional<json> SessionStore::session_result(const std::string& id) {
  std::lock_guard lock(mutex_);
  const Stored* s = find_locked(id);
  if (s == nullptr || !s->result) return std::nullopt;
  return *s->result;
}

json SessionStore::latest_result_summary() {
  std::lock_guard lock(mutex_);
  return latest_result_summary_locked();
}

json SessionStore::latest_result_summary_locked() const {
  if (!latest_) return nullptr;
  return {{"session_id", latest_->session_id},
          {"fitted_at", latest_->fitted_at},
          {"verdict", latest_->verdict},
          {"result_seq", latest_->result_seq}};
}

json SessionStore::storage_json() {
  std::lock_guard lock(mutex_);
  return storage_json_locked();
}

void SessionStore::note_unreadable(const std::string& why) {
  std::lock_guard lock(mutex_);
  if (std::find(unreadable_.begin(), unreadable_.end(), why) == unreadable_.end())
    unreadable_.push_back(why);
}

void SessionStore::forget_unreadable(const std::string& why) {
  std::lock_guard lock(mutex_);
  std::erase(unreadable_, why);
}

std::string SessionStore::set_aside(const std::filesystem::path& file) {
  const auto moved = storage::set_aside(file);  // not under mutex_: it renames and fsyncs
  std::lock_guard lock(mutex_);
  // As StateDir::load lists them: the old name when the rename failed.
  set_aside_.push_back(moved ? moved->string() : file.string());
  return moved ? moved->string() : std::string("(rename failed)");
}

json SessionStore::storage_json_locked() const {
  json skipped = json::array();
  for (const auto& [name, reason] : skipped_)
    skipped.push_back({{"name", name}, {"reason", reason}});
  return {{"ok", storage_ok_},
          {"state_dir", state_dir_.root().string()},
          {"error", storage_error_ ? json(*storage_error_) : json(nullptr)},
          {"set_aside", set_aside_},
          {"unreadable", unreadable_},
          {"incomplete", incomplete_},
          {"skipped", std::move(skipped)},
          {"rewritten", rewritten_},
          {"removed", removed_},
          {"torn_lines_dropped", torn_lines_dropped_}};
}

StoreFigures SessionStore::figures() {
  std::lock_guard lock(mutex_);
  StoreFigures figures;
  if (const Stored* s = current_locked()) {
    figures.collecting = s->collecting;
    figures.session_samples = s->sample_count;
  }
  figures.samples_total = samples_total_;
  figures.sessions = sessions_.size();
  figures.result_seq = result_seq_;
  figures.storage_ok = storage_ok_;
  figures.torn_lines_dropped = torn_lines_dropped_;
  figures.files_set_aside = set_aside_.size();
  figures.samples_files_rewritten = rewritten_.size();
  return figures;
}

void SessionStore::load() {
  StateDir::Loaded loaded = state_dir_.load();
  {
    std::lock_guard lock(mutex_);
    for (auto& entry : loaded.sessions) {
      auto s = std::make_unique<Stored>(std::move(entry.session));
      // What the loader read, or session.json's count; or what its record says reached the
      // file when magcald gave up on it, and why the rest never did.
      s->samples_on_disk = s->unwritten ? s->unwritten->samples_on_disk : s->sample_count;
      if (s->unwritten) s->unwritten_why = s->unwritten->why;
      // sync() below rewrites a recovered session's session.json, unless a file of it could
      // not be read: what was read of it is not the session.
      if (entry.recovered && !entry.keep_files) changed_locked(*s);
      // A verification numbered at load keeps its number: sync() writes it into the file.
      if (entry.result_restored && !entry.keep_files) {
        json content =
            sequenced_document_json(kFitDocument, s->result_seq, s->fitted_at, *s->result);
        content["verdict"] = loaded.latest ? loaded.latest->verdict : "";
        unsaved_documents_[{s->id, kFitDocument.file}] = {std::move(content)};
      }
      if (entry.verification_numbered && !entry.keep_files)
        unsaved_documents_[{s->id, kVerificationDocument.file}] = {sequenced_document_json(
            kVerificationDocument, s->verification_seq, s->verified_at, *s->verification)};
      s->session_on_disk = true;  // its directory is there: what it holds is its own
      sessions_.push_back(std::move(s));
    }
    latest_ = std::move(loaded.latest);
    result_seq_ = std::max(result_seq_, loaded.result_seq);
    next_session_number_ = std::max(next_session_number_, loaded.next_session_number);
    set_aside_ = std::move(loaded.set_aside);
    unreadable_ = std::move(loaded.unreadable);
    incomplete_ = std::move(loaded.incomplete);
    skipped_ = std::move(loaded.skipped);
    torn_lines_dropped_ = loaded.torn_lines_dropped;
    for (const auto& error : loaded.errors) storage_failed_locked(error);
  }
  sync();  // the recovered sessions' session.json, the verifications numbered at load
}

}  // namespace magcal::daemon
