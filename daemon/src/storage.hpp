// File primitives of the state dir: atomic replacement of small files, an append-only sample
// log, a tolerant reader for it, and setting damaged files aside.
// Errors are values (a message), never exceptions: a full disk must not stop collection.
//
// Writes never follow a symlink inside the state dir: every file is opened relative to a
// directory fd (openat/mkdirat/renameat), each component below the root with O_NOFOLLOW, so a
// symlink planted as "session.json.tmp" or "samples.csv" is refused and reported, never
// written through. The root itself may be a symlink (systemd's StateDirectory= with
// DynamicUser= makes /var/lib/<name> one): that is the operator's choice.
// Reads (read_state_file, SamplesReader) refuse a symlink at the file itself likewise: one
// planted as a session's samples.csv would serve another file (/etc/passwd, an older session's
// samples) as that session's.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "magcal/units.hpp"

namespace magcal::daemon::storage {

// A place in the state dir: `relative` (no symlinks allowed on its way) beneath `root`.
struct StatePath {
  std::filesystem::path root;
  std::filesystem::path relative;
  StatePath(std::filesystem::path root_dir, std::filesystem::path below)
      : root(std::move(root_dir)), relative(std::move(below)) {}
  // A file right in `directory` (the directory taken as the root).
  StatePath(const std::filesystem::path& file)  // NOLINT: implicit on purpose
      : root(file.parent_path()), relative(file.filename()) {}
  std::filesystem::path full() const { return root / relative; }
};

// Writes `content` to a temp file next to `path`, fsyncs it, renames it over `path` and fsyncs
// the directory, so a crash leaves either the old or the new file, never a mix.
// Returns an error message, or nullopt on success.
std::optional<std::string> write_file_atomic(const StatePath& path, const std::string& content);

// mkdir -p (the root as well), then fsync of each new directory's parent so it survives a crash.
std::optional<std::string> make_directory(const StatePath& path);

// Renames a damaged file or directory to "<name>.corrupt-<UTC time>"; returns the new path.
std::optional<std::filesystem::path> set_aside(const std::filesystem::path& path);

// One CSV line "x,y,z\n" with the shortest text that reads back to the same doubles.
void append_sample_line(std::string& out, const Eigen::Vector3d& sample);
// samples.csv's header line: its columns named with the session's unit ("x_uT,y_uT,z_uT\n", as
// GET /samples writes them, so `magcal fit` reads the unit from the file), or "x,y,z\n" for a
// session whose unit is not known. Files of older daemons have "x,y,z"; both load.
std::string samples_header(const std::string& session_units);

// Append-only samples.csv: the fd only. The caller keeps the bytes not yet written (SessionStore
// puts an unwritten rest back in front of what arrived since), so a temporarily full disk
// delays the file but never leaves a hole in it.
class SampleLog {
 public:
  SampleLog() = default;
  ~SampleLog();
  SampleLog(const SampleLog&) = delete;
  SampleLog& operator=(const SampleLog&) = delete;

  // Creates the file with `header` (or appends to an existing one).
  std::optional<std::string> open(const StatePath& path, const std::string& header);
  bool is_open() const { return fd_ >= 0; }
  // write() `bytes` and fdatasync(); `written` says how many reached the file (a prefix).
  std::optional<std::string> write_synced(const std::string& bytes, std::size_t& written);
  // True when the open file has no name left (its directory or the file was removed under the
  // daemon): what is written to it is gone at the next restart.
  bool unlinked() const;
  // Replaces the file at `path` with `header` and the blocks `next_block` appends until it
  // returns false (temp file, fdatasync, rename, fsync of the directory), then appends to it.
  std::optional<std::string> replace(const StatePath& path, const std::string& header,
                                     const std::function<bool(std::string&)>& next_block);
  void close();

 private:
  int fd_ = -1;
};

struct LoadedSamples {
  std::vector<Eigen::Vector3d> samples;  // empty when they were handed to a sink instead
  std::size_t sample_count = 0;          // the samples read (0 with `error`)
  std::size_t torn_lines = 0;  // an unterminated last line (the process died mid-write): dropped
  std::size_t bad_lines = 0;   // malformed complete lines: dropped (the file is damaged)
  std::size_t complete_bytes = 0;    // length of the file up to its last newline
  std::optional<std::string> error;  // the file is there but could not be read at all
  bool not_a_file = false;  // with error: it is no regular file (damage) rather than unreadable
  bool exists = true;       // false: there is no such file (no samples, and no error)
  std::optional<Unit> header_unit;  // the unit its header names ("x_uT,..."), none for "x,y,z"
};

// `recorded`, session.json's count (0: none kept), is reserved so the vector never doubles and
// copies, but only as many as the file's size leaves room for: a damaged or edited count must
// not allocate what the file cannot hold.
LoadedSamples read_samples_csv(const std::filesystem::path& path, std::uint64_t recorded = 0);
// The same, each sample handed to `on_sample` as it is read rather than kept, so a caller that
// keeps them elsewhere (SampleChunks) never holds them twice. With `error`, drop what it got.
LoadedSamples read_samples_csv(const std::filesystem::path& path,
                               const std::function<void(const Eigen::Vector3d&)>& on_sample);
class SamplesReader;
// The same through `reader` from where it is, which stays open (a second pass can rewind it).
LoadedSamples read_samples(SamplesReader& reader,
                           const std::function<void(const Eigen::Vector3d&)>& on_sample);

// Cuts `path` to `size` bytes (an unterminated last line off, so no restart counts it again).
std::optional<std::string> truncate_file(const StatePath& path, std::size_t size);

// A state file read whole. A file that is there but cannot be opened or read (EACCES, EIO) is
// a problem of access, not damage: `error` says why, and the caller leaves the file alone. A
// symlink is not followed (reads refuse one as writes do): not_a_file, "refusing to follow the
// symlink PATH".
struct StateFileText {
  std::optional<std::string> text;   // the content of a regular file
  std::optional<std::string> error;  // there, but not readable: "cannot read PATH: why"
  bool not_a_file = false;           // there, but a directory, FIFO, device, symlink: damage
};
StateFileText read_state_file(const std::filesystem::path& path);

// Reads a whole small file; nullopt if it is missing or cannot be read.
std::optional<std::string> read_small_file(const std::filesystem::path& path);

}  // namespace magcal::daemon::storage
