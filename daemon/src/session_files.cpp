#include "session_files.hpp"

#include <algorithm>
#include <filesystem>
#include <system_error>

#include "log.hpp"

namespace magcal::daemon {

namespace fs = std::filesystem;

namespace {

// samples.csv anew from memory: it was deleted, or its header names another unit.
void rewrite_samples(const StateDir& state_dir, const SyncJob& job, SessionFiles& f,
                     SyncOutcome& outcome) {
  const SampleChunks::View& view = *job.rewrite;
  std::size_t next = view.from();
  const auto next_block = [&](std::string& block) {
    for (const std::size_t end = std::min(next + 4096, view.to()); next < end; ++next)
      storage::append_sample_line(block, view[next]);
    return next < view.to();
  };
  const storage::StatePath file = state_dir.session_file(job.session_id, StateDir::kSamplesFile);
  if (auto error = f.log.replace(file, job.samples_header, next_block)) {
    outcome.errors.push_back(*error);
    return;
  }
  f.files_ready = true;
  f.log_units = job.units;
  outcome.file_samples = view.size();
  if (job.relabel) {  // no damage: not a rewrite /status reports
    log::info("storage: " + file.full().string() + " of session " + job.session_id +
              " now headed in " + job.units + ", the unit of its first samples");
    return;
  }
  f.log_deleted = false;
  outcome.rewritten.push_back(file.full().string() + " of session " + job.session_id +
                              " was deleted under magcald; rewritten with its " +
                              std::to_string(view.size()) + " samples from memory");
}

}  // namespace

bool session_directory_removed(const StateDir& state_dir, const std::string& id) {
  std::error_code error;
  return fs::symlink_status(state_dir.session_directory(id).full(), error).type() ==
         fs::file_type::not_found;
}

SyncOutcome write_session_files(const StateDir& state_dir, const SyncJob& job, SessionFiles& f,
                                const std::function<void()>& session_saved) {
  const std::string& id = job.session_id;
  SyncOutcome outcome;
  // Made again, it would bring a deleted session back at the next start, without its samples.
  if (!job.make_directory && (job.session_file || job.rewrite) &&
      session_directory_removed(state_dir, id)) {
    outcome.folder_removed = true;
    outcome.written = job.bytes.size();  // there is no file for them
    return outcome;
  }
  bool directory_ok = true;
  if (job.session_file || job.rewrite) {
    if (auto error = storage::make_directory(state_dir.session_directory(id))) {
      outcome.errors.push_back(*error);
      directory_ok = false;
    }
  }
  if (directory_ok && job.session_file) {
    if (auto error = storage::write_file_atomic(state_dir.session_file(id, StateDir::kSessionFile),
                                                *job.session_file)) {
      outcome.errors.push_back(*error);
    } else {
      outcome.session_saved = true;
      session_saved();
    }
  }
  if (job.open_files && outcome.session_saved) {
    if (auto error =
            f.log.open(state_dir.session_file(id, StateDir::kSamplesFile), job.samples_header))
      outcome.errors.push_back(*error);
    else {
      f.files_ready = true;
      f.log_units = job.units;
    }
  }
  if (job.rewrite && outcome.session_saved) rewrite_samples(state_dir, job, f, outcome);
  if (f.files_ready && !job.bytes.empty()) {
    if (auto error = f.log.write_synced(job.bytes, outcome.written))
      outcome.errors.push_back(*error);
    const auto end = job.bytes.begin() + static_cast<std::ptrdiff_t>(outcome.written);
    outcome.written_samples = static_cast<std::size_t>(std::count(job.bytes.begin(), end, '\n'));
  }
  // Checked after each write: a deleted file takes writes without an error, and loses them.
  if (f.files_ready && f.log.is_open() && f.log.unlinked()) {
    outcome.errors.push_back(state_dir.session_file(id, StateDir::kSamplesFile).full().string() +
                             " of session " + id +
                             " was deleted while open; rewriting it from the samples in memory");
    f.log.close();
    f.files_ready = false;
    f.log_deleted = true;
    outcome.written = job.bytes.size();  // the rewrite writes every sample held
    outcome.deleted_found = true;
  }
  if (job.close && outcome.written == job.bytes.size()) f.log.close();
  return outcome;
}

}  // namespace magcal::daemon
