#include "magcal/input/token_file.hpp"

#include <sys/stat.h>

#include <cstdio>

#include "magcal/input/small_file.hpp"

namespace magcal::input {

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
  // Symlinks are followed: /etc often links configuration elsewhere; the mode checked is that
  // of the file actually read (fstat on the open descriptor, no race with a rename).
  SmallFile file;
  try {
    file = read_small_file(path, kMaxTokenFileBytes);
  } catch (const SmallFileError& error) {
    result.error = std::string("token file: ") + error.what();
    return result;
  }
  if ((file.mode & (S_IWGRP | S_IWOTH)) != 0) {
    result.error = "token file " + path + " is writable by group or others (mode " +
                   octal_mode(file.mode) + "); refusing it (chmod go-w, best 0600)";
    return result;
  }
  const std::string& text = file.text;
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
  if ((file.mode & (S_IRGRP | S_IROTH)) != 0) {
    result.warning = "token file " + path + " is readable by group or others (mode " +
                     octal_mode(file.mode) + "); chmod 0600 it";
  }
  result.token = std::move(line);
  return result;
}

}  // namespace magcal::input
