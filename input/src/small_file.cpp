#include "magcal/input/small_file.hpp"

#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

#include "byte_order_marks.hpp"
#include "magcal/input/regular_file.hpp"

namespace magcal::input {

namespace {

const char* kind_of(mode_t mode) {
  if (S_ISDIR(mode)) return "a directory";
  if (S_ISFIFO(mode)) return "a FIFO";
  if (S_ISCHR(mode)) return "a character device";
  if (S_ISBLK(mode)) return "a block device";
  if (S_ISSOCK(mode)) return "a socket";
  return "not a file";
}

std::string size_text(std::size_t bytes) {
  if (bytes >= (1u << 20) && bytes % (1u << 20) == 0) return std::to_string(bytes >> 20) + " MiB";
  return std::to_string(bytes) + " bytes";
}

SmallFileRead failed(SmallFileStatus status, int error_number, std::string message) {
  SmallFileRead result;
  result.status = status;
  result.error_number = error_number;
  result.message = std::move(message);
  return result;
}

}  // namespace

SmallFileRead read_file(const std::string& path, std::optional<std::size_t> max_bytes,
                        Links links) {
  const OpenedFile opened = open_regular_file(path, links);
  const struct stat& info = opened.info;
  const auto refused = [&](SmallFileStatus status, std::string message) {
    SmallFileRead result = failed(status, 0, std::move(message));
    result.mode = info.st_mode;
    return result;
  };
  const auto cannot = [&](SmallFileStatus status, const char* verb) {
    return failed(
        status, opened.error_number,
        std::string("cannot ") + verb + " '" + path + "': " + std::strerror(opened.error_number));
  };
  switch (opened.status) {
    case OpenStatus::opened:
      break;
    case OpenStatus::missing:
      return cannot(SmallFileStatus::missing, "open");
    case OpenStatus::not_regular:
      if (opened.symlink) {
        SmallFileRead result = failed(SmallFileStatus::not_regular, opened.error_number,
                                      "refusing to follow the symlink " + path);
        result.symlink = true;
        return result;
      }
      if (opened.error_number != 0) return cannot(SmallFileStatus::not_regular, "open");  // ELOOP
      return refused(SmallFileStatus::not_regular,
                     path + ": not a regular file (" + kind_of(info.st_mode) + ")");
    case OpenStatus::error:
      return cannot(SmallFileStatus::error, opened.stat_failed ? "read" : "open");
  }
  const int fd = opened.fd.get();
  const auto too_large = [&] {
    return refused(SmallFileStatus::too_large,
                   path + ": larger than " + size_text(*max_bytes) + "; is it the right file?");
  };
  const std::size_t size = static_cast<std::size_t>(info.st_size);
  if (max_bytes && size > *max_bytes) return too_large();
  // Reads are capped one byte beyond the bound, which tells a file that grew past it since the
  // fstat; unbounded, the buffer grows as far as the file does.
  const std::size_t cap = max_bytes ? *max_bytes + 1 : SIZE_MAX;
  SmallFileRead file;
  file.mode = info.st_mode;
  file.text.resize(size + 1);
  std::size_t used = 0;
  while (true) {
    if (used == file.text.size()) {
      if (used >= cap) return too_large();
      file.text.resize(std::min(cap, used * 2 + 4096));
    }
    const ssize_t got = ::read(fd, file.text.data() + used, file.text.size() - used);
    if (got < 0 && errno == EINTR) continue;
    if (got < 0) {
      const int error = errno;
      SmallFileRead result =
          refused(SmallFileStatus::error, "cannot read '" + path + "': " + std::strerror(error));
      result.error_number = error;
      return result;
    }
    if (got == 0) break;
    used += static_cast<std::size_t>(got);
  }
  if (used >= cap) return too_large();
  file.text.resize(used);
  file.status = SmallFileStatus::read;
  return file;
}

SmallFile read_small_file(const std::string& path, std::size_t max_bytes) {
  SmallFileRead read = read_file(path, max_bytes);
  if (!read.ok()) throw SmallFileError(read.message);
  return SmallFile{std::move(read.text), read.mode};
}

SmallFile read_small_text_file(const std::string& path, std::size_t max_bytes) {
  SmallFile file = read_small_file(path, max_bytes);
  if (const detail::ByteOrderMark* mark = detail::find_byte_order_mark(file.text)) {
    if (mark->encoding != detail::kUtf8)
      throw SmallFileError(path + ": starts with a " + std::string(mark->name) +
                           " byte order mark; save it as UTF-8 (iconv -f " +
                           std::string(mark->encoding) + " -t UTF-8)");
    file.text.erase(0, mark->bytes.size());
  }
  return file;
}

}  // namespace magcal::input
