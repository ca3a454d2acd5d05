// `magcal SUBCOMMAND ...`: one tool per job, sharing the libraries the daemon uses.
#include <cstdio>
#include <cstring>

#include "commands.hpp"

namespace {
void print_usage(std::FILE* out) {
  std::fputs(
      "usage: magcal <command> [options]\n"
      "\n"
      "commands:\n"
      "  fit      fit a calibration to a file of samples and print the result JSON\n"
      "  decode   decode a bridge capture and print one sample per line\n"
      "  run      the rig client: collect, fit (and verify) one unit on magcald\n"
      "  verify   apply a stored calibration to a second rotation's samples and judge it\n"
      "\n"
      "`magcal <command> --help` describes a command's options.\n",
      out);
}
}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    print_usage(stderr);
    return 2;
  }
  const char* command = argv[1];
  if (std::strcmp(command, "fit") == 0)
    return magcal::programs::run_fit_command(argc - 1, argv + 1);
  if (std::strcmp(command, "decode") == 0)
    return magcal::programs::run_decode_command(argc - 1, argv + 1);
  if (std::strcmp(command, "run") == 0) return magcal::programs::exec_client(argc - 1, argv + 1);
  if (std::strcmp(command, "verify") == 0) {
    for (int i = 2; i < argc; ++i)
      if (std::strcmp(argv[i], "--daemon") == 0 || std::strncmp(argv[i], "--daemon=", 9) == 0)
        return magcal::programs::exec_client(argc - 1, argv + 1);
    return magcal::programs::run_verify_command(argc - 1, argv + 1);
  }
  if (std::strcmp(command, "--help") == 0 || std::strcmp(command, "-h") == 0) {
    print_usage(stdout);
    return 0;
  }
  if (std::strcmp(command, "--version") == 0) {
    std::printf("magcal %s\n", MAGCAL_VERSION);
    return 0;
  }
  std::fprintf(stderr, "magcal: unknown command '%s'\n", command);
  print_usage(stderr);
  return 2;
}
