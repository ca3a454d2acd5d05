// Writing one session's files: its directory, session.json and samples.csv, from a sync job
// SessionStore took under its lock. Touches only the job, the session's writer-side state and the
// state dir; the store takes the jobs and records their outcomes under its lock.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "sample_chunks.hpp"
#include "state_dir.hpp"
#include "storage.hpp"

namespace magcal::daemon {

// The writer's side of a session's files: what is on disk of it and samples.csv's fd. Kept by
// the store beside each session, used under its write_mutex_ only.
struct SessionFiles {
  bool files_ready = false;  // directory, session.json and samples.csv exist
  std::string log_units;     // the unit samples.csv's header names
  storage::SampleLog log;    // its fd only; the bytes are the store's
  // Gave up writing samples.csv (disk broken too long). Set by the store under its lock as
  // well, so it reads it there too (the refusal of a short file says why it is short).
  bool log_broken = false;
  bool log_deleted = false;  // samples.csv was found deleted while open: rewrite it from memory
};

// What one session needs written, taken under the store's lock, written outside it.
struct SyncJob {
  std::string session_id;
  std::optional<std::string> session_file;    // session.json content
  std::uint64_t version = 0;                  // ... of this version
  bool open_files = false;                    // create the dir and open samples.csv first
  std::string samples_header;                 // ... whose header names the session's unit
  std::string units;                          // ... that unit
  std::optional<SampleChunks::View> rewrite;  // samples.csv was deleted: write these anew
  bool relabel = false;  // ... or its header names a unit the session no longer has
  std::string bytes;     // sample lines to append
  bool close = false;    // close samples.csv once all is written
  // The directory may be made: the session's session.json has not reached the disk yet, or
  // its samples file is open (a directory removed under a collecting session is made anew).
  // Else a missing directory is a session removed by hand: nothing of it is written again.
  bool make_directory = true;
};

// How a job's writing went.
struct SyncOutcome {
  bool session_saved = false;       // session.json was written
  std::size_t written = 0;          // bytes of the job's `bytes` that reached samples.csv
  std::size_t written_samples = 0;  // ... and the sample lines they end
  // samples.csv was written anew holding this many samples (the count starts again there).
  std::optional<std::size_t> file_samples;
  // samples.csv turned out deleted while open: the next pass rewrites it.
  bool deleted_found = false;
  std::vector<std::string> errors;     // storage failures, for /status and the log
  std::vector<std::string> rewritten;  // samples files rewritten after a deletion
  bool folder_removed = false;         // its directory is gone and may not be made: nothing written
};

// Whether session `id`'s directory is gone (removed by hand), not just unreadable.
bool session_directory_removed(const StateDir& state_dir, const std::string& id);

// Writes `job` into `state_dir`: its directory, session.json, then samples.csv (opened,
// rewritten or appended to) through `files`, the session's. `session_saved` runs as soon as
// session.json is on disk, so the pass's documents may follow it.
SyncOutcome write_session_files(const StateDir& state_dir, const SyncJob& job, SessionFiles& files,
                                const std::function<void()>& session_saved);

}  // namespace magcal::daemon
