// magcal-client: the commands of `magcal` that talk to magcald over HTTP (`magcal run`,
// `magcal verify --daemon`); `magcal` runs this program for them (client_exec.cpp).
#include <cstdio>
#include <cstring>

#include "commands.hpp"

namespace {

constexpr const char* kUsage =
    "usage: magcal-client run ... | magcal-client verify --daemon URL ...\n"
    "The commands of magcal that talk to magcald; `magcal run` and `magcal verify --daemon` run\n"
    "this program. `magcal run --help` and `magcal verify --help` list their options.\n";

}  // namespace

int main(int argc, char** argv) {
  if (argc >= 2 && std::strcmp(argv[1], "run") == 0)
    return magcal::programs::run_run_command(argc - 1, argv + 1);
  if (argc >= 2 && std::strcmp(argv[1], "verify") == 0)
    return magcal::programs::run_verify_daemon_command(argc - 1, argv + 1);
  if (argc == 2 && (std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0)) {
    std::fputs(kUsage, stdout);
    return 0;
  }
  if (argc == 2 && std::strcmp(argv[1], "--version") == 0) {
    std::printf("magcal-client %s\n", MAGCAL_VERSION);
    return 0;
  }
  std::fputs(kUsage, stderr);
  return 2;
}
