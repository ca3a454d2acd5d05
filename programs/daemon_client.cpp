#include "daemon_client.hpp"

#include <cstdio>

#include "magcal/cli/option_table.hpp"
#include "magcal/input/token_file.hpp"

namespace magcal::programs {

std::string read_token_file(const std::string& path) {
  const input::TokenFile file = input::read_token_file(path);
  if (!file.token) throw DaemonError("--token-file: " + file.error);
  if (file.warning) std::fprintf(stderr, "warning: --token-file: %s\n", file.warning->c_str());
  return *file.token;
}

std::string token_argument(const std::string& path) {
  try {
    return read_token_file(path);
  } catch (const DaemonError& error) {
    throw cli::UsageError(error.what());
  }
}

}  // namespace magcal::programs
