// Reading the HTTP bearer token from its file, with the checks ssh makes of a private key: a
// file others may write is refused (anyone who can write it can choose the token), one others
// may read is used with a warning. Whitespace around the token is trimmed at both ends, since an
// editor's stray space (or a Windows line end) would otherwise make a token no client can ever
// send. magcald reads its token with it, and so do its clients (`magcal run --token-file`), so a
// file one side takes the other takes too.
#pragma once

#include <optional>
#include <string>

namespace magcal::input {

struct TokenFile {
  std::optional<std::string> token;    // set when the file was accepted
  std::string error;                   // why it was refused (token unset)
  std::optional<std::string> warning;  // accepted, but readable by group or others
};

// The first line of `path`, trimmed. Never throws.
TokenFile read_token_file(const std::string& path);

}  // namespace magcal::input
