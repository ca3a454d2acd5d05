#include "storage.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <fstream>
#include <functional>
#include <sstream>
#include <system_error>
#include <utility>

#include "magcal/input/small_file.hpp"
#include "magcal/units.hpp"
#include "samples_reader.hpp"
#include "utc_time.hpp"

namespace magcal::daemon::storage {

namespace fs = std::filesystem;

namespace {

// "0,0,0\n": three one-digit numbers, two commas and a newline; no line of samples.csv that
// holds a sample is shorter, so a file of N bytes holds at most N / 6 samples.
constexpr std::uint64_t kShortestSampleLine = 6;

// MAGCAL_SYNC_DELAY_MS: every fsync/fdatasync first sleeps this long, a stand-in for a slow
// disk (the test machines have neither dm-delay nor a FUSE file system) for measuring what a
// slow sync holds up (scripts/status_latency.py). Unset, it costs one branch.
void slow_disk_delay() {
  static const long delay_ms = [] {
    const char* text = std::getenv("MAGCAL_SYNC_DELAY_MS");
    return text != nullptr ? std::strtol(text, nullptr, 10) : 0L;
  }();
  if (delay_ms <= 0) return;
  struct timespec pause = {delay_ms / 1000, (delay_ms % 1000) * 1'000'000};
  while (::nanosleep(&pause, &pause) != 0 && errno == EINTR) {
  }
}

// MAGCAL_SYNC_GATE=PATH: while PATH is a FIFO, every fdatasync (the samples' syncs; the
// atomic replacements use fsync) first waits in open() for a writer and reads it to EOF, a
// stand-in for a disk whose sync hangs, so a test can hold a sync pass for as long as it
// needs. Unset, it costs one branch.
void sync_gate() {
  static const char* const gate = std::getenv("MAGCAL_SYNC_GATE");
  if (gate == nullptr) return;
  struct stat info {};
  if (::stat(gate, &info) != 0 || !S_ISFIFO(info.st_mode)) return;
  const int fd = ::open(gate, O_RDONLY | O_CLOEXEC);
  if (fd < 0) return;
  char byte = 0;
  for (;;) {
    const ssize_t n = ::read(fd, &byte, 1);
    if (n > 0 || (n < 0 && errno == EINTR)) continue;
    break;  // EOF: the last writer closed it
  }
  ::close(fd);
}

int sync_fd(int fd) {
  slow_disk_delay();
  return ::fsync(fd);
}

int datasync_fd(int fd) {
  slow_disk_delay();
  sync_gate();
  return ::fdatasync(fd);
}

std::string errno_message(const std::string& what, int error_number) {
  return what + ": " + std::strerror(error_number);
}

std::optional<std::string> write_all(int fd, const char* data, std::size_t size,
                                     std::size_t* written = nullptr) {
  std::size_t done = 0;
  while (done < size) {
    const ssize_t n = ::write(fd, data + done, size - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      const int error = errno;
      if (written != nullptr) *written = done;
      return std::string(std::strerror(error));
    }
    done += static_cast<std::size_t>(n);
  }
  if (written != nullptr) *written = done;
  return std::nullopt;
}

// An owned file descriptor.
class Fd {
 public:
  explicit Fd(int fd = -1) : fd_(fd) {}
  ~Fd() {
    if (fd_ >= 0) ::close(fd_);
  }
  Fd(Fd&& other) noexcept : fd_(std::exchange(other.fd_, -1)) {}
  Fd& operator=(Fd&& other) noexcept {
    if (this != &other) {
      if (fd_ >= 0) ::close(fd_);
      fd_ = std::exchange(other.fd_, -1);
    }
    return *this;
  }
  int get() const { return fd_; }
  int release() { return std::exchange(fd_, -1); }

 private:
  int fd_;
};

// The message for a failed openat of `name` in `dir_fd` (full path `shown`): a symlink is named
// as such, since that is what someone planted.
std::string open_error(int dir_fd, const std::string& name, const fs::path& shown, int error) {
  struct stat info {};
  if ((error == ELOOP || error == ENOTDIR || error == EEXIST) &&
      ::fstatat(dir_fd, name.c_str(), &info, AT_SYMLINK_NOFOLLOW) == 0 && S_ISLNK(info.st_mode))
    return "refusing to follow the symlink " + shown.string();
  // ENXIO: a FIFO without a reader, refused by O_NONBLOCK.
  if (error == ENXIO && ::fstatat(dir_fd, name.c_str(), &info, AT_SYMLINK_NOFOLLOW) == 0 &&
      !S_ISREG(info.st_mode))
    return "refusing to write " + shown.string() + ": not a regular file";
  return errno_message("cannot open " + shown.string(), error);
}

// Opens `name` in `dir_fd` for writing (`flags` beside O_WRONLY) as a regular file only. A FIFO
// or a device planted there must not block the writer or be written: one seen beforehand is
// refused without an open, and O_NONBLOCK keeps one planted meanwhile from blocking the open
// (a FIFO without a reader fails with ENXIO, anything else opened is refused after fstat).
std::optional<std::string> open_regular_for_writing(int dir_fd, const std::string& name, int flags,
                                                    const fs::path& shown, Fd& out) {
  const std::string refusal = "refusing to write " + shown.string() + ": not a regular file";
  struct stat info {};
  if (::fstatat(dir_fd, name.c_str(), &info, AT_SYMLINK_NOFOLLOW) == 0 && !S_ISREG(info.st_mode) &&
      !S_ISLNK(info.st_mode))  // a symlink: refused by O_NOFOLLOW
    return refusal;
  Fd file(
      ::openat(dir_fd, name.c_str(), O_WRONLY | flags | O_NONBLOCK | O_NOFOLLOW | O_CLOEXEC, 0644));
  if (file.get() < 0) return open_error(dir_fd, name, shown, errno);
  if (::fstat(file.get(), &info) != 0) return errno_message("cannot stat " + shown.string(), errno);
  if (!S_ISREG(info.st_mode)) return refusal;
  // O_NONBLOCK means nothing to a regular file; cleared so the fd is an ordinary one.
  const int status_flags = ::fcntl(file.get(), F_GETFL);
  if (status_flags >= 0) ::fcntl(file.get(), F_SETFL, status_flags & ~O_NONBLOCK);
  out = std::move(file);
  return std::nullopt;
}

// Opens the directory `path.root / path.relative` (create: making what is missing). The root is
// opened as given; every component below it with O_NOFOLLOW.
std::optional<std::string> open_directory(const StatePath& path, bool create, Fd& out) {
  if (create) {
    std::error_code error;
    if (!fs::is_directory(path.root, error)) {
      // A dangling link in the way makes mkdir say "File exists", which names neither it nor
      // where it points.
      for (fs::path at = path.root; !at.empty(); at = at.parent_path()) {
        if (fs::is_symlink(at, error) && !fs::exists(at, error)) {
          return "cannot create directory " + path.root.string() + ": " + at.string() +
                 " is a symbolic link to " + fs::read_symlink(at, error).string() +
                 ", which does not exist";
        }
        if (at == at.parent_path()) break;
      }
      fs::create_directories(path.root, error);
      if (error) return "cannot create directory " + path.root.string() + ": " + error.message();
    }
  }
  Fd dir(::open(path.root.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC));
  if (dir.get() < 0) return errno_message("cannot open directory " + path.root.string(), errno);
  fs::path shown = path.root;
  for (const auto& component : path.relative) {
    const std::string name = component.string();
    if (name.empty() || name == ".") continue;
    shown /= component;
    bool made = false;
    if (create && ::mkdirat(dir.get(), name.c_str(), 0755) == 0)
      made = true;
    else if (create && errno != EEXIST)
      return errno_message("cannot create directory " + shown.string(), errno);
    Fd next(::openat(dir.get(), name.c_str(), O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC));
    if (next.get() < 0) return open_error(dir.get(), name, shown, errno);
    // A new directory survives a crash only once its parent's entry is on disk.
    if (made && sync_fd(dir.get()) != 0) return errno_message("fsync " + shown.string(), errno);
    dir = std::move(next);
  }
  out = std::move(dir);
  return std::nullopt;
}

// The directory holding `path`'s file, opened as above, and the file's name.
std::optional<std::string> open_parent(const StatePath& path, Fd& dir, std::string& name) {
  name = path.relative.filename().string();
  return open_directory(StatePath(path.root, path.relative.parent_path()), false, dir);
}

std::optional<std::string> fsync_directory(const fs::path& directory) {
  const int fd = ::open(directory.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return errno_message("cannot open directory " + directory.string(), errno);
  std::optional<std::string> error;
  if (sync_fd(fd) != 0) error = errno_message("fsync " + directory.string(), errno);
  ::close(fd);
  return error;
}

// How replace_file syncs the new file before its rename.
enum class FileSync { full, data };

// Writes `path` anew beside it (its name + ".tmp"): `write` writes the new file's fd and returns
// write_all's error; the file is synced, renamed over `path` and the directory synced, so a crash
// leaves the old file or the new one, whole. A failure before the rename removes the new file.
// `flags` are added to O_CREAT | O_TRUNC; `file` holds the new file's fd afterwards.
std::optional<std::string> replace_file(const StatePath& path, int flags, FileSync sync,
                                        const std::function<std::optional<std::string>(int)>& write,
                                        Fd& file) {
  Fd dir;
  std::string name;
  if (auto error = open_parent(path, dir, name)) return error;
  const std::string temp = name + ".tmp";
  const fs::path shown = path.full().string() + ".tmp";
  if (auto error =
          open_regular_for_writing(dir.get(), temp, O_CREAT | O_TRUNC | flags, shown, file))
    return error;
  const auto fail = [&](std::string message) {
    ::unlinkat(dir.get(), temp.c_str(), 0);
    return std::optional<std::string>(std::move(message));
  };
  if (auto error = write(file.get())) return fail("cannot write " + shown.string() + ": " + *error);
  if ((sync == FileSync::full ? sync_fd(file.get()) : datasync_fd(file.get())) != 0) {
    const int error = errno;
    return fail(
        errno_message((sync == FileSync::full ? "fsync " : "fdatasync ") + shown.string(), error));
  }
  // renameat replaces a symlink at `name` itself, never what it points to.
  if (::renameat(dir.get(), temp.c_str(), dir.get(), name.c_str()) != 0) {
    const int error = errno;
    return fail(errno_message("cannot rename " + shown.string(), error));
  }
  if (sync_fd(dir.get()) != 0)
    return errno_message("fsync " + path.full().parent_path().string(), errno);
  return std::nullopt;
}

}  // namespace

std::optional<std::string> write_file_atomic(const StatePath& path, const std::string& content) {
  Fd file;
  return replace_file(
      path, 0, FileSync::full,
      [&](int fd) { return write_all(fd, content.data(), content.size()); }, file);
}

std::optional<std::string> make_directory(const StatePath& path) {
  Fd dir;
  return open_directory(path, true, dir);
}

std::optional<fs::path> set_aside(const fs::path& path) {
  const std::string stamp = format_utc(std::chrono::system_clock::now(), "%Y%m%dT%H%M%SZ");
  const fs::path target = path.string() + ".corrupt-" + stamp;
  std::error_code error;
  fs::rename(path, target, error);  // rename(2) moves a symlink itself, never its target
  if (error) return std::nullopt;
  fsync_directory(path.parent_path());
  return target;
}

void append_sample_line(std::string& out, const Eigen::Vector3d& sample) {
  char buffer[96];
  char* cursor = buffer;
  char* const end = buffer + sizeof buffer;
  for (int axis = 0; axis < 3; ++axis) {
    // Shortest round-trip form: reading the file back gives bit-identical samples.
    cursor = std::to_chars(cursor, end, sample[axis]).ptr;
    *cursor++ = axis < 2 ? ',' : '\n';
  }
  out.append(buffer, static_cast<std::size_t>(cursor - buffer));
}

std::string samples_header(const std::string& session_units) {
  const std::optional<Unit> unit = parse_unit(session_units);
  if (!unit || *unit == Unit::unknown) return "x,y,z\n";
  return axis_columns_header(*unit) + "\n";
}

SampleLog::~SampleLog() {
  close();
}

std::optional<std::string> SampleLog::open(const StatePath& path, const std::string& header) {
  close();
  Fd dir;
  std::string name;
  if (auto error = open_parent(path, dir, name)) return error;
  Fd file;
  if (auto error = open_regular_for_writing(dir.get(), name, O_CREAT | O_APPEND, path.full(), file))
    return error;
  struct stat info {};
  if (::fstat(file.get(), &info) != 0)
    return errno_message("cannot stat " + path.full().string(), errno);
  if (info.st_size == 0) {
    if (auto error = write_all(file.get(), header.data(), header.size()))
      return "cannot write " + path.full().string() + ": " + *error;
  }
  fd_ = file.release();
  return std::nullopt;
}

std::optional<std::string> SampleLog::write_synced(const std::string& bytes, std::size_t& written) {
  written = 0;
  if (fd_ < 0) return std::string("samples file is not open");
  if (bytes.empty()) return std::nullopt;
  if (auto error = write_all(fd_, bytes.data(), bytes.size(), &written))
    return "cannot write samples: " + *error;
  if (datasync_fd(fd_) != 0) return errno_message("fdatasync samples", errno);
  return std::nullopt;
}

bool SampleLog::unlinked() const {
  struct stat info {};
  return fd_ >= 0 && ::fstat(fd_, &info) == 0 && info.st_nlink == 0;
}

std::optional<std::string> SampleLog::replace(const StatePath& path, const std::string& header,
                                              const std::function<bool(std::string&)>& next_block) {
  close();
  const auto write_blocks = [&](int fd) -> std::optional<std::string> {
    std::string block = header;
    bool more = true;
    while (more) {
      more = next_block(block);
      if (auto error = write_all(fd, block.data(), block.size())) return error;
      block.clear();
    }
    return std::nullopt;
  };
  // O_APPEND: after the rename this fd is samples.csv's, and later samples go on the end.
  Fd file;
  if (auto error = replace_file(path, O_APPEND, FileSync::data, write_blocks, file)) return error;
  fd_ = file.release();
  return std::nullopt;
}

void SampleLog::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

LoadedSamples read_samples_csv(const fs::path& path, std::uint64_t recorded) {
  SamplesReader reader(path);
  std::vector<Eigen::Vector3d> samples;
  if (reader.is_open())
    samples.reserve(static_cast<std::size_t>(
        std::min<std::uint64_t>(recorded, reader.size_at_open() / kShortestSampleLine)));
  LoadedSamples loaded =
      read_samples(reader, [&](const Eigen::Vector3d& sample) { samples.push_back(sample); });
  if (!loaded.error) loaded.samples = std::move(samples);
  return loaded;
}

LoadedSamples read_samples_csv(const fs::path& path,
                               const std::function<void(const Eigen::Vector3d&)>& on_sample) {
  // A block at a time: the samples are held, never the file's text beside them as well.
  SamplesReader reader(path);
  return read_samples(reader, on_sample);
}

LoadedSamples read_samples(SamplesReader& reader,
                           const std::function<void(const Eigen::Vector3d&)>& on_sample) {
  LoadedSamples loaded;
  if (!reader.is_open()) {
    loaded.exists = reader.exists();
    loaded.error = reader.error();
    loaded.not_a_file = reader.not_a_file();
    return loaded;
  }
  Eigen::Vector3d sample;
  for (;;) {
    switch (reader.next(sample)) {
      case SamplesReader::Line::header:
        loaded.header_unit = reader.header_unit();
        break;
      case SamplesReader::Line::sample:
        on_sample(sample);
        ++loaded.sample_count;
        break;
      case SamplesReader::Line::bad:
        ++loaded.bad_lines;
        break;
      case SamplesReader::Line::torn:
        ++loaded.torn_lines;
        break;
      case SamplesReader::Line::end:
        loaded.complete_bytes = reader.complete_bytes();
        return loaded;
      case SamplesReader::Line::error: {  // as a file that could not be read at all
        LoadedSamples unread;
        unread.error = reader.error();
        return unread;
      }
    }
  }
}

std::optional<std::string> truncate_file(const StatePath& path, std::size_t size) {
  Fd dir;
  std::string name;
  if (auto error = open_parent(path, dir, name)) return error;
  Fd file;
  if (auto error = open_regular_for_writing(dir.get(), name, 0, path.full(), file)) return error;
  if (::ftruncate(file.get(), static_cast<off_t>(size)) != 0)
    return errno_message("cannot truncate " + path.full().string(), errno);
  if (datasync_fd(file.get()) != 0)
    return errno_message("fdatasync " + path.full().string(), errno);
  return std::nullopt;
}

StateFileText read_state_file(const fs::path& path) {
  // input::read_file opens with O_NONBLOCK: a FIFO planted in the state dir must not block
  // start-up in open(). No bound: samples.csv holds up to max_samples lines.
  // Nor follow a symlink, as the writes do not.
  input::SmallFileRead read = input::read_file(path.string(), std::nullopt, input::Links::refuse);
  StateFileText file;
  switch (read.status) {
    case input::SmallFileStatus::read:
      file.text = std::move(read.text);
      break;
    case input::SmallFileStatus::missing:
      break;
    case input::SmallFileStatus::not_regular:
      file.not_a_file = true;
      if (read.symlink) {
        file.error = read.message;
        break;
      }
      file.error =
          "cannot read " + path.string() + ": " +
          (read.error_number != 0 ? std::strerror(read.error_number) : "not a regular file");
      break;
    case input::SmallFileStatus::too_large:  // no bound was set; kept apart all the same
    case input::SmallFileStatus::error:
      file.error = read.error_number != 0
                       ? errno_message("cannot read " + path.string(), read.error_number)
                       : read.message;
      break;
  }
  return file;
}

std::optional<std::string> read_small_file(const fs::path& path) {
  return read_state_file(path).text;
}

}  // namespace magcal::daemon::storage
