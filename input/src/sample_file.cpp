// The sample-file reader's sources (the rules are in sample_file.hpp): text in memory, a stream
// (stdin), a file. Each runs the reader (sample_reader.hpp) over one LineStream, which inflates
// gzip data of any of them (gzip_file.cpp).
#include "magcal/input/sample_file.hpp"

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <string>
#include <string_view>
#include <system_error>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include "line_stream.hpp"
#include "sample_reader.hpp"
#include "sources.hpp"

namespace magcal::input {

using detail::LineStream;
using detail::SampleFileReader;

SampleFile read_sample_text(std::string_view all, const SampleFileOptions& options) {
  SampleFileReader reader(options);
  LineStream lines(reader);
  lines.run([&all](char* into, std::size_t room) {
    const std::size_t got = std::min(room, all.size());
    if (got > 0) std::memcpy(into, all.data(), got);
    all.remove_prefix(got);
    return got;
  });
  return reader.finish();
}

namespace {

// One read of at most `room` bytes of `in`. A stream buffer's own error (stdin's read(2) on a
// directory) comes with its reason: with badbit in exceptions(), istream rethrows what the
// buffer threw rather than only setting badbit.
std::size_t read_some_of(std::istream& in, char* into, std::size_t room) {
  const std::ios::iostate mask = in.exceptions();
  try {
    in.exceptions(std::ios::badbit);
    in.read(into, static_cast<std::streamsize>(room));
  } catch (const std::ios::failure&) {  // badbit set, nothing thrown beneath
    throw SampleFileError(0, "read error");
  } catch (const std::system_error& error) {
    throw SampleFileError(0, "read error: " + error.code().message());
  }
  in.exceptions(mask);
  return static_cast<std::size_t>(in.gcount());
}

}  // namespace

SampleFile read_sample_file(std::istream& in, const SampleFileOptions& options) {
  SampleFileReader reader(options);
  LineStream lines(reader);
  lines.run([&in](char* into, std::size_t room) { return read_some_of(in, into, room); });
  return reader.finish();
}

namespace detail {

struct stat stat_of(int fd, const std::string& path) {
  struct stat info {};
  if (::fstat(fd, &info) != 0) {
    throw SampleFileError(0, "cannot read '" + path + "': " + std::strerror(errno));
  }
  return info;
}

FileIdentity identity_of(const struct stat& info) {
  FileIdentity identity;
  identity.device = static_cast<std::uint64_t>(info.st_dev);
  identity.inode = static_cast<std::uint64_t>(info.st_ino);
  identity.size_bytes = static_cast<std::uint64_t>(info.st_size);
  identity.mtime_ns = static_cast<std::int64_t>(info.st_mtim.tv_sec) * 1'000'000'000 +
                      static_cast<std::int64_t>(info.st_mtim.tv_nsec);
  return identity;
}

int open_or_throw(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw SampleFileError(0, "cannot open '" + path + "': " + std::strerror(errno));
  return fd;
}

}  // namespace detail

namespace {

// The samples kept (sink null) or handed to the sink. gzip data is told by its first bytes.
SampleScan read_path(const std::string& path, const SampleFileOptions& options,
                     const SampleChunkSink* sink) {
  const int fd = detail::open_or_throw(path);
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  const struct stat info = detail::stat_of(fd, path);
  SampleFileReader reader(options, sink);
  if (S_ISREG(info.st_mode) && info.st_size > 0) {
    reader.expect_bytes(static_cast<std::size_t>(info.st_size));
  }
  LineStream lines(reader);
  lines.run([&](char* into, std::size_t room) {
    while (true) {
      const ssize_t got = ::read(fd, into, room);
      if (got >= 0) return static_cast<std::size_t>(got);
      if (errno != EINTR) {
        throw SampleFileError(0, "cannot read '" + path + "': " + std::strerror(errno));
      }
    }
  });
  SampleFile file = reader.finish();
  return {std::move(file), detail::identity_of(info),
          detail::identity_of(detail::stat_of(fd, path))};
}

}  // namespace

SampleFile read_sample_path(const std::string& path, const SampleFileOptions& options) {
  return read_path(path, options, nullptr).file;
}

SampleScan scan_sample_path(const std::string& path, const SampleFileOptions& options,
                            const SampleChunkSink& sink) {
  return read_path(path, options, &sink);
}

}  // namespace magcal::input
