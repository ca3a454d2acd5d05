// The rows every client of magcald has in its option table, written once: where the daemon is
// (--daemon URL) and the bearer token (--token-file F). `magcal run` and `magcal verify
// --daemon` both take them, so the two --help texts cannot drift apart.
#pragma once

#include <string>

#include "magcal/cli/option_table.hpp"

namespace magcal::cli {

// magcald's address as `url` gives it, http://HOST:PORT with one trailing '/' or the scheme
// left out, as http://HOST[:PORT]. Throws std::invalid_argument completing "--daemon 'URL' ..."
// for anything else: the HTTP client reads a path or another scheme as part of the host name and
// then says only that it cannot connect.
std::string daemon_base_url(const std::string& url);

// --daemon URL, stored in `Target::daemon` (a std::string) as daemon_base_url() makes it.
template <class Target>
Option<Target> daemon_url_row() {
  return {{"daemon", "URL", "",
           "magcald's address, http://HOST:PORT, e.g. http://127.0.0.1:8750 (required)"},
          [](Target& o, const std::string& v) { o.daemon = daemon_base_url(v); }};
}

// --token-file F, stored in `Target::token` as what `read_token` makes of the path (the reader
// is the program's: it throws UsageError naming the file when there is no token in it).
template <class Target, std::string (*read_token)(const std::string& path)>
Option<Target> token_file_row() {
  return {{"token-file", "F", "", "bearer token, first line of F"},
          [](Target& o, const std::string& v) { o.token = read_token(v); }};
}

}  // namespace magcal::cli
