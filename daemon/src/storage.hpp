// File primitives of the state dir: atomic replacement of small files, an append-only sample
// log flushed to disk in batches, a tolerant reader for it, and setting damaged files aside.
// Errors are values (a message), never exceptions: a full disk must not stop collection.
#pragma once

#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace magcal::daemon::storage {

// Writes `content` to a temp file next to `path`, fsyncs it, renames it over `path` and fsyncs
// the directory, so a crash leaves either the old or the new file, never a mix.
// Returns an error message, or nullopt on success.
std::optional<std::string> write_file_atomic(const std::filesystem::path& path,
                                             const std::string& content);

// mkdir -p, then fsync of the parent so the new directory survives a crash.
std::optional<std::string> make_directory(const std::filesystem::path& path);

// Renames a damaged file or directory to "<name>.corrupt-<UTC time>"; returns the new path.
std::optional<std::filesystem::path> set_aside(const std::filesystem::path& path);

// One CSV line "x,y,z\n" with the shortest text that reads back to the same doubles.
void append_sample_line(std::string& out, const Eigen::Vector3d& sample);
inline constexpr const char* kSamplesHeader = "x,y,z\n";

// Append-only samples.csv. Bytes not yet on disk stay pending and are retried, so a temporarily
// full disk delays the file but never leaves a hole in it.
class SampleLog {
 public:
  SampleLog() = default;
  ~SampleLog();
  SampleLog(const SampleLog&) = delete;
  SampleLog& operator=(const SampleLog&) = delete;

  // Creates the file with its header (or appends to an existing one).
  std::optional<std::string> open(const std::filesystem::path& path);
  bool is_open() const { return fd_ >= 0; }
  void append(const Eigen::Vector3d& sample) { append_sample_line(pending_, sample); }
  // write() what is pending and fdatasync(); error message on failure (pending kept).
  std::optional<std::string> flush();
  void close();
  std::size_t pending_bytes() const { return pending_.size(); }
  // Drops what is pending (when it grew past what memory should hold for a broken disk).
  void discard_pending() { pending_.clear(); }

 private:
  int fd_ = -1;
  std::string pending_;
};

struct LoadedSamples {
  std::vector<Eigen::Vector3d> samples;
  std::size_t torn_lines = 0;  // an unterminated last line (the process died mid-write): dropped
  std::size_t bad_lines = 0;   // malformed complete lines: dropped (the file is damaged)
  std::optional<std::string> error;  // the file could not be read at all
};

LoadedSamples read_samples_csv(const std::filesystem::path& path);

// Reads a whole small file; nullopt if it cannot be read.
std::optional<std::string> read_small_file(const std::filesystem::path& path);

}  // namespace magcal::daemon::storage
