// magcal-client: the commands of `magcal` that talk to magcald over HTTP (`magcal run`,
// `magcal verify --daemon`); `magcal` runs this program for them (client_exec.cpp).
#include <cstdio>
#include <cstring>

#include "commands.hpp"

int main(int argc, char** argv) {
  if (argc >= 2 && std::strcmp(argv[1], "run") == 0)
    return magcal::programs::run_run_command(argc - 1, argv + 1);
  if (argc >= 2 && std::strcmp(argv[1], "verify") == 0)
    return magcal::programs::run_verify_daemon_command(argc - 1, argv + 1);
  std::fputs("usage: magcal run ... | magcal verify --daemon URL ... (run through magcal)\n",
             stderr);
  return 2;
}
