#include "token_file.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

namespace magcal::daemon {

namespace {

// A token file is small; a larger one is a mistake (a wrong path), not a token.
constexpr std::size_t kMaxTokenFileBytes = 4096;

bool is_space(char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f';
}

std::string octal_mode(mode_t mode) {
  char text[8];
  std::snprintf(text, sizeof text, "%04o", static_cast<unsigned>(mode & 07777));
  return text;
}

}  // namespace

TokenFile read_token_file(const std::string& path) {
  TokenFile result;
  // O_NOFOLLOW is not used: /etc often links configuration elsewhere; the mode checked is that
  // of the file actually read (fstat on the open descriptor, no race with a rename).
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NOCTTY);
  if (fd < 0) {
    result.error = "cannot open token file " + path + ": " + std::strerror(errno);
    return result;
  }
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    result.error = "token file " + path + " is not a regular file";
    return result;
  }
  if ((st.st_mode & (S_IWGRP | S_IWOTH)) != 0) {
    ::close(fd);
    result.error = "token file " + path + " is writable by group or others (mode " +
                   octal_mode(st.st_mode) + "); refusing it (chmod go-w, best 0600)";
    return result;
  }
  std::string text(kMaxTokenFileBytes + 1, '\0');
  std::size_t used = 0;
  while (used < text.size()) {
    const ssize_t n = ::read(fd, text.data() + used, text.size() - used);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const int error = errno;
      ::close(fd);
      result.error = "cannot read token file " + path + ": " + std::strerror(error);
      return result;
    }
    if (n == 0) break;
    used += static_cast<std::size_t>(n);
  }
  ::close(fd);
  if (used > kMaxTokenFileBytes) {
    result.error = "token file " + path + " is larger than " + std::to_string(kMaxTokenFileBytes) +
                   " bytes; is it the right file?";
    return result;
  }
  text.resize(used);
  std::string line = text.substr(0, text.find('\n'));
  std::size_t begin = 0;
  while (begin < line.size() && is_space(line[begin])) ++begin;
  std::size_t end = line.size();
  while (end > begin && is_space(line[end - 1])) --end;
  line = line.substr(begin, end - begin);
  if (line.empty()) {
    result.error = "token file " + path + " has no token on its first line";
    return result;
  }
  for (const char c : line) {
    const auto byte = static_cast<unsigned char>(c);
    if (byte < 0x21 || byte == 0x7f) {
      result.error = "token file " + path +
                     ": the token contains a space or control character, which no HTTP "
                     "Authorization header can carry intact";
      return result;
    }
  }
  if ((st.st_mode & (S_IRGRP | S_IROTH)) != 0) {
    result.warning = "token file " + path + " is readable by group or others (mode " +
                     octal_mode(st.st_mode) + "); chmod 0600 it";
  }
  result.token = std::move(line);
  return result;
}

}  // namespace magcal::daemon
