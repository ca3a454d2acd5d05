// What `magcal run` and `magcal verify --daemon` share to reach magcald: the token file's rules,
// and the client (web/'s DaemonClient: cpp-httplib stays in web/).
#pragma once

#include <string>

#include "magcal/web/daemon_client.hpp"

namespace magcal::programs {

using web::DaemonError;

// The token of --token-file, by magcald's own rules (magcal/input/token_file.hpp): the first
// line, trimmed; a file group or others may write is refused, one they may read is used with a
// warning on stderr. Throws DaemonError.
std::string read_token_file(const std::string& path);
// The same, for an option table's setter: throws cli::UsageError with that message.
std::string token_argument(const std::string& path);

using web::DaemonClient;
using web::error_text;

}  // namespace magcal::programs
