// Reading the HTTP bearer token from its file, with the checks ssh makes of a private key: a
// file others may write is refused (anyone who can write it can choose the token), one others
// may read is used with a warning. Whitespace around the token is trimmed at both ends, since an
// editor's stray space (or a Windows line end) would otherwise make a token no client can ever
// send. The token is ASCII: a byte-order mark or another byte >= 0x80 is refused, as clients
// send such bytes in a header each their own way. magcald reads its token with it, and so do its
// clients (`magcal run --token-file`), so a file one side takes the other takes too.
//
// A service whose user is made up when it starts (systemd's DynamicUser=, as magcald's packaged
// unit runs) cannot own a file ahead of time, and a root-only file is one it cannot open: such a
// service takes its token as a systemd credential (LoadCredential=), a copy systemd makes that
// only the service may read, in $CREDENTIALS_DIRECTORY.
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

// The credential `name` that systemd passed ($CREDENTIALS_DIRECTORY/name), read as a token file
// but without the warning about group or others: systemd sets the credential's access itself (an
// ACL on a private file system shows as group bits). Never throws.
TokenFile read_token_credential(const std::string& name);

}  // namespace magcal::input
