// In `magcal`: `magcal run` and `magcal verify --daemon` are carried out by magcal-client, the
// one program that links cpp-httplib. Debian's libcpp-httplib pulls in OpenSSL and brotli, whose
// loading and relocation cost every `magcal fit` ~10 ms of CPU (perf stat of `magcal --help`:
// 15.5 ms with them, 5 ms for magcal-sim without), a seventh of a 1e5-line fit.
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include "commands.hpp"

namespace magcal::programs {

namespace {

// Next to this program (the build tree), else in the install's libexec dir.
std::filesystem::path client_path() {
  std::error_code error;
  const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", error);
  const std::filesystem::path dir = error ? std::filesystem::path(".") : self.parent_path();
  const std::filesystem::path sibling = dir / "magcal-client";
  if (access(sibling.c_str(), X_OK) == 0) return sibling;
  return dir / MAGCAL_CLIENT_FROM_BINDIR / "magcal-client";
}

}  // namespace

int exec_client(int argc, char** argv) {
  const std::filesystem::path path = client_path();
  std::vector<char*> args;
  std::string name = "magcal-client";
  args.push_back(name.data());
  for (int i = 0; i < argc; ++i) args.push_back(argv[i]);
  args.push_back(nullptr);
  execv(path.c_str(), args.data());
  std::fprintf(stderr, "magcal %s: cannot run %s: %s\n", argc > 0 ? argv[0] : "", path.c_str(),
               std::strerror(errno));
  return 2;
}

}  // namespace magcal::programs
