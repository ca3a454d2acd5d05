#include "state_dir.hpp"

#include <sys/stat.h>

#include <algorithm>
#include <chrono>
#include <system_error>
#include <tuple>

#include "log.hpp"
#include "utc_time.hpp"

namespace magcal::daemon {

namespace fs = std::filesystem;
using nlohmann::json;
using SystemClock = std::chrono::system_clock;

namespace {

// A fit stored by a magcald that wrote "configured" for its default chip too (or, earlier, no
// chip source) says that of its chip; its session reads "unrecorded" (recorded_chip_source), and
// so does the result served from memory, with its exports' "# chip:" line. Only that word is
// re-derived; the file keeps what was written.
void adopt_unrecorded_chip_source(const Session& s, json& result) {
  if (s.chip_source != ChipSource::unrecorded || !result.is_object() || !result.contains("chip"))
    return;
  const auto found = result.find("chip_source");
  if (found == result.end() || *found == to_string(ChipSource::configured))
    result["chip_source"] = to_string(ChipSource::unrecorded);
}

// A number at or above this is not taken for a session id's counter (a planted or hand-made
// directory name must not push it to wrap); a real rig never starts a trillion sessions.
constexpr std::uint64_t kCounterCeiling = 1'000'000'000'000;

std::optional<SystemClock::time_point> modification_time(const fs::path& path) {
  struct stat info {};
  if (::stat(path.c_str(), &info) != 0) return std::nullopt;
  return SystemClock::from_time_t(info.st_mtim.tv_sec) +
         std::chrono::duration_cast<SystemClock::duration>(
             std::chrono::nanoseconds(info.st_mtim.tv_nsec));
}

// The string at `key`, or "" when absent or not a string (files on disk are untrusted).
std::string string_field(const json& object, const char* key) {
  if (!object.is_object()) return {};
  const auto it = object.find(key);
  return it != object.end() && it->is_string() ? it->get<std::string>() : std::string();
}

// ", it holds a.json, b.json" for what `directory` holds, or "" when it is empty.
std::string files_in(const fs::path& directory) {
  std::vector<std::string> names;
  std::error_code error;
  for (fs::directory_iterator it(directory, error), end; !error && it != end; it.increment(error))
    names.push_back(it->path().filename().string());
  std::sort(names.begin(), names.end());
  std::string text;
  for (const auto& name : names) text += (text.empty() ? "it holds " : ", ") + name;
  return text.empty() ? "it is empty" : text;
}

// Renames a damaged `file` to *.corrupt-*, lists it for /status and returns the name to log.
std::string set_aside(const fs::path& file, StateDir::Loaded& into) {
  const auto moved = storage::set_aside(file);
  into.set_aside.push_back(moved ? moved->string() : file.string());
  return moved ? moved->string() : std::string("(rename failed)");
}

// A document's "result_seq", nullopt when it has none that is a number.
std::optional<std::uint64_t> result_seq_field(const json& stored) {
  const auto it = stored.is_object() ? stored.find("result_seq") : stored.end();
  if (it == stored.end() || !it->is_number_unsigned()) return std::nullopt;
  return it->get<std::uint64_t>();
}

// One sequenced document as read back: its result_seq is missing only where the kind allows it.
struct LoadedDocument {
  json document;
  std::optional<std::uint64_t> result_seq;
  std::string made_at;
};

// `kind`'s file in `directory`: nullopt when it is absent or damaged (then set aside). Raises
// the highest result_seq seen.
std::optional<LoadedDocument> load_sequenced_document(const fs::path& directory,
                                                      const SequencedDocument& kind,
                                                      StateDir::Loaded& into) {
  const fs::path file = directory / kind.file;
  const storage::StateFileText read = storage::read_state_file(file);
  if (read.not_a_file) {  // a folder, a FIFO, a symlink: damage, as a samples.csv of one is
    log::warning("state dir: " + *read.error + "; set aside as " + set_aside(file, into));
    return std::nullopt;
  }
  if (!read.text) return std::nullopt;
  const json stored = json::parse(*read.text, nullptr, false);
  const bool wrapped =
      stored.is_object() && stored.contains(kind.key) && stored[kind.key].is_object();
  const auto seq = wrapped ? result_seq_field(stored) : std::nullopt;
  // A result_seq that is there must be a number, even where a missing one is allowed.
  const bool seq_ok = seq || (kind.seq_may_be_missing && wrapped && !stored.contains("result_seq"));
  if (!seq_ok) {
    log::warning("state dir: " + file.string() + " is damaged; set aside as " +
                 set_aside(file, into));
    return std::nullopt;
  }
  if (seq) into.result_seq = std::max(into.result_seq, *seq);
  return LoadedDocument{stored[kind.key], seq, string_field(stored, kind.time_key)};
}

// The result_seq of the documents in a directory that is not loaded, kept taken as its id is:
// given out again, a /results?since= poller would miss the new one and the hook's
// on-result/<seq>.json would collide. Read only; a damaged file is left as it is.
void raise_result_seq_of(const fs::path& directory, StateDir::Loaded& into) {
  for (const SequencedDocument* kind : {&kFitDocument, &kVerificationDocument}) {
    const auto text = storage::read_small_file(directory / kind->file);
    if (!text) continue;
    const json stored = json::parse(*text, nullptr, false);
    if (const auto seq = result_seq_field(stored))
      into.result_seq = std::max(into.result_seq, *seq);
  }
}

// Neither session.json nor samples.csv: a session that died before its session.json reached
// the disk (the directory is made first).
bool never_reached_disk(const fs::path& directory, const storage::StateFileText& read) {
  std::error_code samples_error;
  return !read.text && !read.error &&
         fs::symlink_status(directory / StateDir::kSamplesFile, samples_error).type() ==
             fs::file_type::not_found;
}

// Raises the next session number above `id`'s counter: its id is never given again.
void keep_id_taken(const SessionId& id, StateDir::Loaded& into) {
  if (id.number < kCounterCeiling)
    into.next_session_number = std::max(into.next_session_number, id.number + 1);
}

// The session of `read` (session.json), or, when it is unusable, one rebuilt (Entry::rebuilt)
// from what the other files say: its id and start from the directory's name here, the rest in
// load_session and load_samples. Nothing says it was collecting (session.json is replaced
// atomically, so no crash leaves it missing or damaged): it is stopped, its stop reason, stop
// time and limits unknown (null). Says why in the log; a damaged file or one that is no regular
// file (a folder, a symlink) is set aside, an unreadable one left alone (keep_files).
Session read_session_file(const fs::path& file, const std::string& id, const SessionId& parsed,
                          const storage::StateFileText& read, StateDir::Loaded::Entry& entry,
                          StateDir::Loaded& into) {
  SessionFromJson from_file{std::nullopt, "", {}};
  if (read.text) {
    from_file = Session::from_json(json::parse(*read.text, nullptr, false));
    if (from_file.session && from_file.session->id != id) {
      from_file.session.reset();
      from_file.error = "its id is not its directory's name";
    }
  }
  if (from_file.session) {
    for (const std::string& ignored : from_file.ignored)
      log::warning("state dir: " + file.string() + ": " + ignored);
    return std::move(*from_file.session);
  }
  if (read.not_a_file) {
    log::warning("state dir: " + *read.error + "; set aside as " + set_aside(file, into) +
                 ", the session is rebuilt from its other files");
  } else if (read.error) {
    // Not readable by us (EACCES): served as rebuilt, but never written over.
    log::warning("state dir: " + *read.error + "; left in place, session " + id +
                 " is rebuilt from its other files in memory only");
    into.unreadable.push_back(*read.error);
    entry.keep_files = true;
  } else if (read.text) {
    log::warning("state dir: " + file.string() + " is damaged (" + from_file.error +
                 "); set aside as " + set_aside(file, into) +
                 ", the session is rebuilt from its other files");
  } else {
    log::warning("state dir: " + file.string() +
                 " is missing; the session is rebuilt from its other files");
  }
  entry.rebuilt = true;
  Session rebuilt;
  rebuilt.id = id;
  rebuilt.number = parsed.number;
  rebuilt.started_at = parsed.started;
  return rebuilt;
}

// What a rebuilt session's fit says of it: the label, chip and bridge the fit was made with,
// which were the session's (POST /fit copies them). Its unit is the fit's, not necessarily the
// samples' (a fit converts): the samples header says that one (load_samples).
void adopt_fit_identity(Session& s, const json& result) {
  if (const std::string label = string_field(result, "label"); !label.empty()) s.label = label;
  s.chip = string_field(result, "chip");
  if (!s.chip.empty())
    s.chip_source = recorded_chip_source(string_field(result, "chip_source"), true);
  if (result.contains("bridge") && result["bridge"].is_object()) s.bridge = result["bridge"];
}

// The session's result.json and verification.json, each set aside when damaged.
void load_documents(const fs::path& directory, StateDir::Loaded::Entry& entry,
                    StateDir::Loaded& into) {
  Session& s = entry.session;
  if (auto fit = load_sequenced_document(directory, kFitDocument, into)) {
    s.result = std::move(fit->document);
    adopt_unrecorded_chip_source(s, *s.result);
    s.result_seq = *fit->result_seq;
    s.fitted_at = std::move(fit->made_at);
  }
  if (auto verification = load_sequenced_document(directory, kVerificationDocument, into)) {
    s.verification = std::move(verification->document);
    s.verification_seq = verification->result_seq.value_or(0);
    entry.verification_numbered = !verification->result_seq;  // numbered in load()
    s.verified_at = std::move(verification->made_at);
  }
}

}  // namespace

std::optional<json> parse_self_tests(const std::string& text) {
  const json stored = json::parse(text, nullptr, false);
  const auto list = stored.is_object() ? stored.find("self_tests") : stored.end();
  if (list == stored.end() || !list->is_array() ||
      !std::all_of(list->begin(), list->end(), [](const json& test) { return test.is_object(); }))
    return std::nullopt;
  return *list;
}

namespace {

bool is_axes(const json& value) {
  if (!value.is_object()) return false;
  for (const char* axis : {"x", "y", "z"}) {
    const auto it = value.find(axis);
    if (it == value.end() || !it->is_number_integer()) return false;
  }
  return true;
}

}  // namespace

std::optional<std::string> self_test_problem(const json& test) {
  if (!test.is_object()) return "not an object";
  struct Field {
    const char* name;
    bool required;
    bool (*valid)(const json&);
    const char* type;
  };
  static constexpr Field kFields[] = {
      {"chip", true, [](const json& v) { return v.is_string(); }, "a string"},
      {"at", true,
       [](const json& v) { return v.is_string() && parse_utc_iso8601(v.get<std::string>()); },
       "a UTC time (2026-12-12T08:30:00.125Z)"},
      {"session_id", true, [](const json& v) { return v.is_string() || v.is_null(); },
       "a session id or null"},
      {"gain_code", true, [](const json& v) { return v.is_number_unsigned(); }, "a gain code"},
      {"positive_bias", true, is_axes, "{x, y, z} counts"},
      {"negative_bias", true, is_axes, "{x, y, z} counts"},
      {"pass", true, [](const json& v) { return v.is_boolean(); }, "true or false"},
      {"reasons", true,
       [](const json& v) {
         return v.is_array() &&
                std::all_of(v.begin(), v.end(), [](const json& r) { return r.is_string(); });
       },
       "a list of strings"},
      {"bridge", false, [](const json& v) { return v.is_object() || v.is_null(); },
       "an object or null"},
      {"limits", false, [](const json& v) { return v.is_object(); }, "an object"},
      {"round_trip_ms", false, [](const json& v) { return v.is_number(); }, "a number"},
      {"not_taken", false, [](const json& v) { return v.is_string(); }, "a string"},
  };
  for (const Field& field : kFields) {
    const auto it = test.find(field.name);
    if (it == test.end()) {
      if (field.required) return std::string("no '") + field.name + "'";
      continue;
    }
    if (!field.valid(*it)) return std::string("'") + field.name + "' is not " + field.type;
  }
  return std::nullopt;
}

json sequenced_document_json(const SequencedDocument& kind, std::uint64_t result_seq,
                             const std::string& made_at, const json& document) {
  return {{"result_seq", result_seq}, {kind.time_key, made_at}, {kind.key, document}};
}

storage::StatePath StateDir::session_directory(const std::string& id) const {
  return {root_, fs::path("sessions") / id};
}

storage::StatePath StateDir::session_file(const std::string& id, const char* name) const {
  return {root_, fs::path("sessions") / id / name};
}

storage::StatePath StateDir::latest_result_file() const {
  return {root_, "latest_result.json"};
}

void StateDir::load_session(const fs::path& directory, Loaded& into) const {
  const std::string id = directory.filename().string();
  const auto parsed = parse_session_id(id);
  if (!parsed) {
    // Kept apart from the sessions, by hand or by another program: not ours to load or move.
    const std::string reason = "not a session directory: its name is no session id";
    log::warning("state dir: ignoring " + directory.string() + " (" + reason + ")");
    into.skipped.push_back({id, reason});
    return;
  }
  const fs::path file = directory / kSessionFile;
  const storage::StateFileText read = storage::read_state_file(file);
  if (never_reached_disk(directory, read)) {
    // Nothing of it to serve; loaded, it would be an empty session shown as the newest.
    const std::string reason = std::string("no ") + kSessionFile + " and no " + kSamplesFile +
                               ": the session never reached the disk, " + files_in(directory);
    log::warning("state dir: skipping " + directory.string() + " (" + reason + "); left in place");
    into.skipped.push_back({id, reason});
    keep_id_taken(*parsed, into);
    raise_result_seq_of(directory, into);
    return;
  }
  Loaded::Entry entry;
  entry.session = read_session_file(file, id, *parsed, read, entry, into);
  load_documents(directory, entry, into);
  if (entry.rebuilt && entry.session.result)
    adopt_fit_identity(entry.session, *entry.session.result);
  keep_id_taken(*parsed, into);
  into.sessions.push_back(std::move(entry));
}

void StateDir::load_samples(Loaded::Entry& entry, bool newest, Loaded& into) const {
  Session& s = entry.session;
  const fs::path samples_file = session_file(s.id, kSamplesFile).full();
  // Read straight into the session's chunks: a vector beside them doubled the peak at start-up.
  s.samples.clear();
  storage::LoadedSamples loaded = storage::read_samples_csv(
      samples_file, [&](const Eigen::Vector3d& sample) { s.samples.push_back(sample); });
  if (loaded.error) s.samples.clear();
  // A rebuilt session's unit is what its samples header names (none for "x,y,z").
  if (entry.rebuilt && loaded.header_unit) s.units = to_string(*loaded.header_unit);
  if (loaded.error && loaded.not_a_file) {
    // Not a regular file: set it aside like any damaged file.
    log::warning("state dir: " + *loaded.error + "; set aside as " + set_aside(samples_file, into));
  } else if (loaded.error) {
    // Not readable by us (EACCES, EIO): the samples may be intact, so the file stays as it is
    // and the session is not rewritten from the nothing read; readable again, it loads whole.
    log::warning("state dir: " + *loaded.error + "; left in place, session " + s.id +
                 " is served without its samples until it is readable");
    into.unreadable.push_back(*loaded.error);
    entry.keep_files = true;
  }
  if (loaded.torn_lines > 0) {
    into.torn_lines_dropped += loaded.torn_lines;
    // Cut from the file too, or every restart would count it again.
    if (auto cut_error =
            storage::truncate_file(session_file(s.id, kSamplesFile), loaded.complete_bytes))
      into.errors.push_back(*cut_error);
    log::notice("state dir: " + samples_file.string() +
                ": dropped an unterminated last line (the daemon was stopped mid-write)");
  }
  if (loaded.bad_lines > 0) {
    // Keep what parses; the damaged original is set aside for a person to look at.
    const std::string moved = set_aside(samples_file, into);
    std::string rewritten = storage::samples_header(s.units);
    for (std::size_t i = 0; i < s.samples.size(); ++i)
      storage::append_sample_line(rewritten, s.samples[i]);
    if (auto write_error = storage::write_file_atomic(session_file(s.id, kSamplesFile), rewritten))
      into.errors.push_back(*write_error);
    log::warning("state dir: " + samples_file.string() + " had " +
                 std::to_string(loaded.bad_lines) + " malformed lines; original set aside as " +
                 moved);
  }
  // What session.json says reached the file (all it recorded, unless magcald gave up on it).
  const std::uint64_t recorded = s.unwritten ? s.unwritten->samples_on_disk : s.sample_count;
  if (newest && !s.collecting && !entry.rebuilt && (loaded.error || s.samples.size() < recorded)) {
    // Cut, emptied, swapped or unreadable: serving what was read would pass part of the session
    // (or nothing, or another file) for the whole. Refused as an older session's short file is,
    // its recorded count kept; the file is read again when asked for, as an older one's is.
    std::string why = loaded.error && !loaded.not_a_file
                          ? *loaded.error
                          : samples_file.string() + " holds " + std::to_string(s.samples.size()) +
                                " of the " + std::to_string(recorded) +
                                " samples the session recorded" +
                                (loaded.error     ? " (" + *loaded.error + ": set aside)"
                                 : !loaded.exists ? " (it is missing)"
                                                  : "");
    if (!loaded.error || loaded.not_a_file) {
      log::warning("state dir: " + why + "; session " + s.id +
                   "'s samples are refused until it holds them all");
      into.incomplete.push_back(why);
    }
    s.samples.clear();
    s.samples_unavailable = std::move(why);
  } else {
    s.sample_count = s.samples.size();
  }
  if (entry.rebuilt) {
    // Only what the files say: the count and unit from samples.csv, the label, chip and bridge
    // from result.json; no rate (no sample times are kept outside session.json), and the
    // coverage of its fit, else the estimate of its samples.
    s.rate_hz = 0;
    if (!s.result || !s.adopt_result_coverage(*s.result)) s.refresh_coverage();
    log::notice("session " + s.id + " rebuilt from its files: " + std::to_string(s.sample_count) +
                " samples" + (s.units.empty() ? "" : " in " + s.units) +
                (s.result ? ", its label, chip and bridge from its result.json" : "") +
                "; its stop reason, stop time, limits and rate are unknown");
  } else if (s.collecting) {
    // It was collecting when the daemon died: what reached the disk is the session.
    s.collecting = false;
    s.stop_reason = StopReason::daemon_restart;
    s.stopped_at = modification_time(samples_file).value_or(SystemClock::now());
    if (*s.stopped_at < s.started_at) s.stopped_at = s.started_at;
    // samples.csv is written within a tick (0.5 s) of its last line's arrival: that line's time,
    // unless session.json saw a later one. Files of an older magcald name no first sample: the
    // start stands in for it.
    if (s.sample_count > 0) {
      if (!s.first_sample_at) s.first_sample_at = s.started_at;
      if (!s.last_sample_at || *s.last_sample_at < *s.stopped_at) s.last_sample_at = *s.stopped_at;
    }
    s.update_rate();
    s.refresh_coverage();
    entry.recovered = true;
    log::notice("session " + s.id +
                " was collecting when the daemon stopped; recovered as stopped (" +
                to_string(StopReason::daemon_restart) + ") with " + std::to_string(s.sample_count) +
                " samples");
  } else if (!s.result || !s.adopt_result_coverage(*s.result)) {
    s.refresh_coverage();  // a fitted session keeps its result's coverage (saved with it)
  }
  if (!newest) s.samples.clear();
}

void StateDir::load_latest_result(Loaded& into) const {
  // latest_result.json, else the newest result of any session.
  const fs::path latest_file = latest_result_file().full();
  std::optional<std::string> removed;  // the session latest_result.json names, not loaded
  if (const auto text = storage::read_small_file(latest_file)) {
    const json stored = json::parse(*text, nullptr, false);
    if (stored.is_object() && stored.contains("result") && stored["result"].is_object() &&
        stored.contains("result_seq") && stored["result_seq"].is_number_unsigned() &&
        stored.contains("session_id") && stored["session_id"].is_string()) {
      const std::string session_id = stored["session_id"].get<std::string>();
      const auto result_seq = stored["result_seq"].get<std::uint64_t>();
      // Its number stays taken either way: a collector must never see it again.
      into.result_seq = std::max(into.result_seq, result_seq);
      const auto entry = std::find_if(into.sessions.begin(), into.sessions.end(),
                                      [&](const auto& e) { return e.session.id == session_id; });
      if (entry != into.sessions.end()) {
        into.latest = LatestResult{session_id, string_field(stored, "fitted_at"),
                                   string_field(stored, "verdict"), result_seq, stored["result"]};
        adopt_unrecorded_chip_source(entry->session, into.latest->result);
        Session& owner = entry->session;
        if (!owner.result || owner.result_seq < result_seq) {
          // Its result.json is missing, damaged (set aside) or older: this copy is the same fit
          // whole, so it is the session's again and written back; /result, /results and
          // /status then tell one story.
          owner.result = into.latest->result;
          owner.result_seq = result_seq;
          owner.fitted_at = into.latest->fitted_at;
          if (!owner.collecting) owner.adopt_result_coverage(*owner.result);
          entry->result_restored = true;
          if (entry->rebuilt) adopt_fit_identity(owner, *owner.result);
          log::warning("state dir: the fit of session " + session_id + " (result_seq " +
                       std::to_string(result_seq) + ") restored from " + latest_file.string() +
                       ", its " + kResultFile + " being missing or damaged");
        }
      } else {
        // Removing a session's directory is how an operator deletes it: its calibration must
        // not outlive it as /result.
        removed = session_id;
      }
    } else {
      log::warning("state dir: " + latest_file.string() + " is damaged; set aside as " +
                   set_aside(latest_file, into));
    }
  }
  for (const auto& entry : into.sessions) {
    const Session& s = entry.session;
    if (s.result && (!into.latest || s.result_seq > into.latest->result_seq)) {
      into.latest = LatestResult{s.id, s.fitted_at, "", s.result_seq, *s.result};
      if (s.result->contains("quality") && (*s.result)["quality"].is_object())
        into.latest->verdict = string_field((*s.result)["quality"], "verdict");
    }
  }
  if (removed) {
    log::warning("state dir: " + latest_file.string() + " is the fit of session " + *removed +
                 ", which is not in " + (root_ / "sessions").string() + "; " +
                 (into.latest ? "the latest result is session " + into.latest->session_id +
                                    "'s newest fit instead"
                              : std::string("no other session has a fit, so there is no result")));
  }
}

// Sets a damaged self-tests file aside here, so /status lists it with the others; DeviceRoutes
// reads what is left. One that cannot be read is DeviceRoutes' to report (it keeps the tests
// in memory until it can).
void StateDir::check_self_tests(const fs::path& file, Loaded& into) const {
  const storage::StateFileText read = storage::read_state_file(file);
  if (!read.text || parse_self_tests(*read.text)) return;
  log::warning("state dir: " + file.string() + " is damaged; set aside as " +
               set_aside(file, into) + ", its self-tests are not loaded");
}

StateDir::Loaded StateDir::load() const {
  Loaded loaded;
  const fs::path sessions_dir = root_ / "sessions";
  if (auto error = storage::make_directory({root_, "sessions"})) {
    loaded.errors.push_back(*error);
    return loaded;
  }
  std::error_code error;
  // error_code overloads throughout, increment included: a dir that turns unreadable mid-listing
  // is an error to report, not an exception.
  for (fs::directory_iterator it(sessions_dir, error), end; !error && it != end;
       it.increment(error)) {
    const std::string name = it->path().filename().string();
    std::error_code type_error;
    if (!it->is_directory(type_error) || name.find(".corrupt-") != std::string::npos) continue;
    load_session(it->path(), loaded);
  }
  if (error)
    loaded.errors.push_back("cannot list " + sessions_dir.string() + ": " + error.message());
  // In name order, not the listing's: /status says the same at every start.
  std::sort(loaded.skipped.begin(), loaded.skipped.end(),
            [](const auto& a, const auto& b) { return a.name < b.name; });
  // Oldest first by the id's counter, which each start takes above every one before it: the
  // wall clock may have been stepped back between two starts, so their recorded times may not
  // say which came first. A counter no start of ours gave (at or above the ceiling: planted)
  // ranks below all; the start time only breaks a tie (hand-made directories).
  const auto rank = [](const Session& s) { return s.number < kCounterCeiling ? s.number : 0; };
  std::sort(loaded.sessions.begin(), loaded.sessions.end(), [&](const auto& a, const auto& b) {
    return std::make_tuple(rank(a.session), a.session.started_at, a.session.id) <
           std::make_tuple(rank(b.session), b.session.started_at, b.session.id);
  });
  for (std::size_t index = 0; index < loaded.sessions.size(); ++index) {
    const bool newest = index + 1 == loaded.sessions.size();
    // Older stopped sessions: their metadata is enough; a rebuilt one's count is in the file.
    const Loaded::Entry& entry = loaded.sessions[index];
    if (newest || entry.session.collecting || entry.rebuilt)
      load_samples(loaded.sessions[index], newest, loaded);
  }
  load_latest_result(loaded);
  // The self-tests DeviceRoutes reads back at start: the pending ones and the newest session's.
  check_self_tests(root_ / kPendingSelfTestFile, loaded);
  if (!loaded.sessions.empty())
    check_self_tests(session_file(loaded.sessions.back().session.id, kSelfTestFile).full(), loaded);
  // Above every stored result_seq (latest_result.json's too), in the order just sorted: the
  // same numbers at every start until they are written back.
  for (auto& entry : loaded.sessions) {
    Session& s = entry.session;
    if (!entry.verification_numbered) continue;
    s.verification_seq = ++loaded.result_seq;
    entry.verification_numbered = true;
    log::notice("state dir: the verification of session " + s.id +
                " had no result_seq (written before verifications had one); numbered " +
                std::to_string(s.verification_seq));
  }
  log::info("state dir " + root_.string() + ": " + std::to_string(loaded.sessions.size()) +
            " sessions" + (loaded.latest ? ", latest result of " + loaded.latest->session_id : ""));
  return loaded;
}

}  // namespace magcal::daemon
