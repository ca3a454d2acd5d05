#include "storage.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>
#include <system_error>

#include "utc_time.hpp"

namespace magcal::daemon::storage {

namespace fs = std::filesystem;

namespace {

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

std::optional<std::string> fsync_directory(const fs::path& directory) {
  const int fd = ::open(directory.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return errno_message("cannot open directory " + directory.string(), errno);
  std::optional<std::string> error;
  if (::fsync(fd) != 0) error = errno_message("fsync " + directory.string(), errno);
  ::close(fd);
  return error;
}

}  // namespace

std::optional<std::string> write_file_atomic(const fs::path& path, const std::string& content) {
  const fs::path temp = path.string() + ".tmp";
  const int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return errno_message("cannot create " + temp.string(), errno);
  if (auto error = write_all(fd, content.data(), content.size())) {
    ::close(fd);
    ::unlink(temp.c_str());
    return "cannot write " + temp.string() + ": " + *error;
  }
  if (::fsync(fd) != 0) {
    const int error = errno;
    ::close(fd);
    ::unlink(temp.c_str());
    return errno_message("fsync " + temp.string(), error);
  }
  ::close(fd);
  if (::rename(temp.c_str(), path.c_str()) != 0) {
    const int error = errno;
    ::unlink(temp.c_str());
    return errno_message("cannot rename " + temp.string(), error);
  }
  return fsync_directory(path.parent_path());
}

std::optional<std::string> make_directory(const fs::path& path) {
  std::error_code error;
  if (fs::is_directory(path, error)) return std::nullopt;
  fs::create_directories(path, error);
  if (error) return "cannot create directory " + path.string() + ": " + error.message();
  return fsync_directory(path.parent_path());
}

std::optional<fs::path> set_aside(const fs::path& path) {
  const std::string stamp = format_utc(std::chrono::system_clock::now(), "%Y%m%dT%H%M%SZ");
  const fs::path target = path.string() + ".corrupt-" + stamp;
  std::error_code error;
  fs::rename(path, target, error);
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

SampleLog::~SampleLog() {
  close();
}

std::optional<std::string> SampleLog::open(const fs::path& path) {
  close();
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) return errno_message("cannot open " + path.string(), errno);
  struct stat info {};
  if (::fstat(fd, &info) == 0 && info.st_size == 0) {
    if (auto error = write_all(fd, kSamplesHeader, std::strlen(kSamplesHeader))) {
      ::close(fd);
      return "cannot write " + path.string() + ": " + *error;
    }
  }
  fd_ = fd;
  return std::nullopt;
}

std::optional<std::string> SampleLog::flush() {
  if (fd_ < 0) return std::string("samples file is not open");
  if (pending_.empty()) return std::nullopt;
  std::size_t written = 0;
  auto error = write_all(fd_, pending_.data(), pending_.size(), &written);
  pending_.erase(0, written);  // a partial write is a contiguous prefix: keep only the rest
  if (error) return "cannot write samples: " + *error;
  if (::fdatasync(fd_) != 0) return errno_message("fdatasync samples", errno);
  return std::nullopt;
}

void SampleLog::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

namespace {

bool parse_line(const char* begin, const char* end, Eigen::Vector3d& sample) {
  const char* cursor = begin;
  for (int axis = 0; axis < 3; ++axis) {
    double value = 0;
    const auto [next, error] = std::from_chars(cursor, end, value);
    if (error != std::errc() || !std::isfinite(value)) return false;
    sample[axis] = value;
    cursor = next;
    if (axis < 2) {
      if (cursor == end || *cursor != ',') return false;
      ++cursor;
    }
  }
  return cursor == end;
}

}  // namespace

LoadedSamples read_samples_csv(const fs::path& path) {
  LoadedSamples loaded;
  const auto text = read_small_file(path);
  if (!text) {
    loaded.error = "cannot read " + path.string();
    return loaded;
  }
  const char* cursor = text->data();
  const char* const end = cursor + text->size();
  bool first = true;
  while (cursor < end) {
    const char* newline =
        static_cast<const char*>(std::memchr(cursor, '\n', static_cast<std::size_t>(end - cursor)));
    if (newline == nullptr) {  // the last write was cut off
      ++loaded.torn_lines;
      break;
    }
    const bool header = first && std::string(cursor, newline) == "x,y,z";
    first = false;
    Eigen::Vector3d sample;
    if (!header) {
      if (parse_line(cursor, newline, sample))
        loaded.samples.push_back(sample);
      else
        ++loaded.bad_lines;
    }
    cursor = newline + 1;
  }
  return loaded;
}

std::optional<std::string> read_small_file(const fs::path& path) {
  // An ifstream opens a directory without complaint on Linux and the copy then fails with
  // EISDIR into the ostringstream's state, not the ifstream's: check both.
  std::error_code error;
  if (!fs::is_regular_file(path, error)) return std::nullopt;
  std::ifstream in(path, std::ios::binary);
  if (!in) return std::nullopt;
  std::ostringstream text;
  if (in.peek() != std::ifstream::traits_type::eof()) text << in.rdbuf();
  if (in.bad() || !text) return std::nullopt;
  return text.str();
}

}  // namespace magcal::daemon::storage
