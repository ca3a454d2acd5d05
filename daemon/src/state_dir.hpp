// StateDir: where the sessions live on disk, reading them back at start-up (a session that was
// collecting when the daemon died comes back stopped, "daemon_restart"; one whose session.json
// is lost is rebuilt from what its other files say) and setting damaged files aside. It holds no
// sessions and no locks: SessionStore keeps the sessions in memory and calls it, once to load and
// on every write for a file's place.
//
// Layout (--state-dir):
//   sessions/<id>/session.json   the session object plus its limits (replaced atomically);
//                                written and read by Session (to_file_json, from_json)
//   sessions/<id>/samples.csv    "x_uT,y_uT,z_uT" header (older: "x,y,z"), one sample a line,
//                                appended, fdatasync'd <= 0.5 s
//   sessions/<id>/result.json    that session's latest fit {result_seq, fitted_at, verdict, result}
//   sessions/<id>/verification.json  its latest verification (POST /verify) against a calibration
//                                {result_seq, verified_at, verification}; one written before
//                                verifications had a result_seq is numbered at load (load())
//   sessions/<id>/selftest.json  its self-tests (POST /selftest) {self_tests: [...]}; read back
//                                by DeviceRoutes, not here: load() only sets the newest
//                                session's aside when damaged. Like result.json and
//                                verification.json, written only once session.json is on disk
//   pending_selftest.json        self-tests run while no session collected (DeviceRoutes; set
//                                aside by load() when damaged, as selftest.json)
//   latest_result.json           the newest fit of any session {session_id, ..., result};
//                                ignored at load when that session is not loaded (removed);
//                                restores that session's fit when its result.json is lost
//   on-result/<result_seq>.json  a run file of the on-result hook (ResultHook; not read here)
// Damaged files are renamed "<name>.corrupt-<time>", logged and listed in /status.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "session.hpp"
#include "storage.hpp"

namespace magcal::daemon {

// The newest fit of any session, as /status and latest_result.json name it.
struct LatestResult {
  std::string session_id;
  std::string fitted_at;
  std::string verdict;
  std::uint64_t result_seq = 0;
  nlohmann::json result;
};

class StateDir {
 public:
  // The file names of one session's directory.
  static constexpr const char* kSessionFile = "session.json";
  static constexpr const char* kSamplesFile = "samples.csv";
  static constexpr const char* kResultFile = "result.json";
  static constexpr const char* kVerificationFile = "verification.json";
  static constexpr const char* kSelfTestFile = "selftest.json";
  // The pending self-tests' file, beside sessions/.
  static constexpr const char* kPendingSelfTestFile = "pending_selftest.json";
  // session.json's layout and format_version are Session's (to_file_json, from_json).

  explicit StateDir(std::filesystem::path root) : root_(std::move(root)) {}

  const std::filesystem::path& root() const { return root_; }
  // Session `id`'s directory, and file `name` in it, reached without following symlinks.
  storage::StatePath session_directory(const std::string& id) const;
  storage::StatePath session_file(const std::string& id, const char* name) const;
  storage::StatePath latest_result_file() const;

  // What load() found.
  struct Loaded {
    struct Entry {
      Session session;
      bool recovered = false;   // stopped at load (it was collecting): rewrite its session.json
      bool keep_files = false;  // a file of it could not be read: write nothing of it at load
      // Its verification.json had no result_seq: load() numbered it; write that back.
      bool verification_numbered = false;
      // Its session.json could not be used (missing, damaged, unreadable, no regular file):
      // the session holds only what its other files say, the rest unknown (null).
      bool rebuilt = false;
      // Its result.json was missing or damaged and latest_result.json held its fit: write it.
      bool result_restored = false;
    };
    std::vector<Entry> sessions;  // oldest first by id counter; only the newest has samples
    std::optional<LatestResult> latest;
    std::uint64_t result_seq = 0;           // the highest result_seq of any file
    std::uint64_t next_session_number = 1;  // above every session id's counter
    std::vector<std::string> set_aside;     // files renamed *.corrupt-* (their new names)
    std::vector<std::string> unreadable;    // files left in place that could not be read (why)
    // The newest session's samples.csv holding fewer samples than it recorded (why).
    std::vector<std::string> incomplete;
    // Directories under sessions/ not loaded as sessions, left in place (/status lists them).
    struct Skipped {
      std::string name;    // the directory's name under sessions/
      std::string reason;  // in words, as the log says it
    };
    std::vector<Skipped> skipped;
    std::uint64_t torn_lines_dropped = 0;
    std::vector<std::string> errors;  // storage failures (the dir unreadable, a cut that failed)
  };

  // Reads the sessions, the newest session's samples and the results. Never throws for bad
  // files: each is set aside, logged and listed in Loaded::set_aside; a file that is there but
  // cannot be read (EACCES) is left alone, logged and listed in Loaded::unreadable; a directory
  // that is no session (its name is no session id, or it holds neither session.json nor
  // samples.csv) is left alone, logged and listed in Loaded::skipped.
  // A verification.json without a result_seq (written before verifications had one) gets the
  // next numbers above every stored one, in the sessions' order (oldest first), so /results
  // shows it once, to a collector too; Entry::verification_numbered asks to write that back.
  Loaded load() const;

 private:
  void load_session(const std::filesystem::path& directory, Loaded& into) const;
  void load_samples(Loaded::Entry& entry, bool newest, Loaded& into) const;
  void load_latest_result(Loaded& into) const;
  void check_self_tests(const std::filesystem::path& file, Loaded& into) const;

  const std::filesystem::path root_;
};

// The list of a self-tests file ({"self_tests": [{...}, ...]}: selftest.json,
// pending_selftest.json), nullopt when `text` is no such document (damaged).
std::optional<nlohmann::json> parse_self_tests(const std::string& text);

// A session's document kept with the result_seq it was made under:
// {"result_seq": N, <time_key>: "ISO 8601 UTC", <key>: {...}} (result.json adds "verdict").
// The one description of each, read by StateDir::load and written by SessionStore.
struct SequencedDocument {
  const char* file;         // in the session's directory
  const char* key;          // the document's field
  const char* time_key;     // when it was made
  bool seq_may_be_missing;  // files from before it had a result_seq exist: load them unnumbered
};
inline constexpr SequencedDocument kFitDocument{StateDir::kResultFile, "result", "fitted_at",
                                                false};
inline constexpr SequencedDocument kVerificationDocument{StateDir::kVerificationFile,
                                                         "verification", "verified_at", true};

// The file's content for `document`; StateDir::load reads it back.
nlohmann::json sequenced_document_json(const SequencedDocument& kind, std::uint64_t result_seq,
                                       const std::string& made_at, const nlohmann::json& document);

// What is wrong with one entry of a self-tests file (selftest.json, pending_selftest.json) as
// DeviceRoutes writes it (web/API.md POST /selftest), nullopt when nothing is: the fields a
// record of a test needs must be there with their types (`bridge`, `limits`, `round_trip_ms`
// and `not_taken` may be missing: files from before them exist).
std::optional<std::string> self_test_problem(const nlohmann::json& test);

}  // namespace magcal::daemon
