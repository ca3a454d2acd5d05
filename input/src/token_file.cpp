#include "magcal/input/token_file.hpp"

#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <string_view>

#include "byte_order_marks.hpp"
#include "magcal/input/small_file.hpp"

namespace magcal::input {

namespace {

// A token file is small; a larger one is a mistake (a wrong path), not a token.
constexpr std::size_t kMaxTokenFileBytes = 4096;

// What works for a service that has no user of its own to give the file to: the advice both the
// refusal of an unreadable file and the warning about a readable one end with, since chmod 0600
// alone leads from the warning to the refusal.
const char* const kServiceAdvice =
    "a systemd service with DynamicUser= (as the packaged magcald.service), which has no fixed "
    "uid to own the file, takes the token as a credential instead: LoadCredential= in the unit, "
    "token-credential in magcald.conf";

bool is_space(char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f';
}

// "0xEF 0xBB 0xBF": bytes as a message names them.
std::string hex_bytes(std::string_view bytes) {
  std::string text;
  for (const char c : bytes) {
    char hex[8];
    std::snprintf(hex, sizeof hex, "0x%02X", static_cast<unsigned>(static_cast<unsigned char>(c)));
    text += (text.empty() ? "" : " ") + std::string(hex);
  }
  return text;
}

std::string octal_mode(mode_t mode) {
  char text[8];
  std::snprintf(text, sizeof text, "%04o", static_cast<unsigned>(mode & 07777));
  return text;
}

std::string reader_uid() {
  return "uid " + std::to_string(::geteuid());
}

// The checks and the trimming both readers share. `what` names the source in messages ("token
// file PATH"); `warn_readable`: warn when group or others may read it.
TokenFile accept(const SmallFileRead& file, const std::string& what, bool warn_readable) {
  TokenFile result;
  if ((file.mode & (S_IWGRP | S_IWOTH)) != 0) {
    result.error = what + " is writable by group or others (mode " + octal_mode(file.mode) +
                   "); refusing it (chmod go-w, best 0600)";
    return result;
  }
  const std::string& text = file.text;
  // Bytes no token has, though an editor shows none of them.
  if (const detail::ByteOrderMark* mark = detail::find_byte_order_mark(text)) {
    result.error = what + " starts with a " + std::string(mark->name) + " byte-order mark (" +
                   hex_bytes(mark->bytes) +
                   "), which an editor does not show but would be sent as part of the token; "
                   "save the file without it (UTF-8 without BOM, or plain ASCII)";
    return result;
  }
  std::string line = text.substr(0, text.find('\n'));
  std::size_t begin = 0;
  while (begin < line.size() && is_space(line[begin])) ++begin;
  std::size_t end = line.size();
  while (end > begin && is_space(line[end - 1])) --end;
  line = line.substr(begin, end - begin);
  if (line.empty()) {
    result.error = what + " has no token on its first line";
    return result;
  }
  for (std::size_t i = 0; i < line.size(); ++i) {
    const auto byte = static_cast<unsigned char>(line[i]);
    if (byte < 0x21 || byte == 0x7f) {
      result.error = what +
                     ": the token contains a space or control character, which no HTTP "
                     "Authorization header can carry intact";
      return result;
    }
    // Clients send a header's non-ASCII bytes as they please (UTF-8, Latin-1, refused), so
    // such a token matches from one client and not from the next.
    if (byte >= 0x80) {
      result.error = what + ": byte " + std::to_string(begin + i + 1) + " of the first line is " +
                     hex_bytes(line.substr(i, 1)) +
                     ", not ASCII, which HTTP clients do not send alike (as UTF-8, as Latin-1, "
                     "not at all); use ASCII letters, digits and punctuation only";
      return result;
    }
  }
  if (warn_readable && (file.mode & (S_IRGRP | S_IROTH)) != 0) {
    result.warning = what + " is readable by group or others (mode " + octal_mode(file.mode) +
                     "); make it the reading user's (" + reader_uid() + ") with mode 0600; " +
                     kServiceAdvice;
  }
  result.token = std::move(line);
  return result;
}

TokenFile refused(std::string error) {
  TokenFile result;
  result.error = std::move(error);
  return result;
}

}  // namespace

TokenFile read_token_file(const std::string& path) {
  // Symlinks are followed: /etc often links configuration elsewhere; the mode checked is that
  // of the file actually read (fstat on the open descriptor, no race with a rename).
  const SmallFileRead file = read_file(path, kMaxTokenFileBytes);
  if (file.status == SmallFileStatus::error && file.error_number == EACCES)
    return refused("token file: " + file.message + "; the user reading it (" + reader_uid() +
                   ") must own it (mode 0600); " + kServiceAdvice);
  if (!file.ok()) return refused("token file: " + file.message);
  return accept(file, "token file " + path, true);
}

TokenFile read_token_credential(const std::string& name) {
  const std::string what = "token credential " + name;
  if (name.empty() || name == "." || name == ".." || name.find('/') != std::string::npos)
    return refused(what + ": not a credential name (a file name, no '/')");
  const char* directory = std::getenv("CREDENTIALS_DIRECTORY");
  if (directory == nullptr || *directory == '\0')
    return refused(what +
                   ": $CREDENTIALS_DIRECTORY is not set; systemd sets it for a unit with "
                   "LoadCredential=" +
                   name + " (started otherwise, use token-file)");
  const std::string path = std::string(directory) + "/" + name;
  const SmallFileRead file = read_file(path, kMaxTokenFileBytes);
  if (file.status == SmallFileStatus::missing)
    return refused(what + ": systemd passed none (no " + path +
                   "); the unit needs LoadCredential=" + name + " (which reads /etc/credstore/" +
                   name + ", a file root may keep at mode 0600) or LoadCredential=" + name +
                   ":FILE");
  if (!file.ok()) return refused(what + ": " + file.message);
  return accept(file, what, false);
}

}  // namespace magcal::input
