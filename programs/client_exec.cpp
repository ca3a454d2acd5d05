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

// Where magcal-client is looked for: next to this program (the build tree), else in the
// install's libexec dir relative to it. Not on PATH (libexec is not on it, and a magcal-client
// found there may be another version's, whose options differ) nor in a build tree's path
// compiled in (a copied binary would run a client rebuilt since).
std::vector<std::filesystem::path> client_paths() {
  std::error_code error;
  const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", error);
  const std::filesystem::path dir = error ? std::filesystem::path(".") : self.parent_path();
  return {dir / "magcal-client", dir / MAGCAL_CLIENT_FROM_BINDIR / "magcal-client"};
}

}  // namespace

int exec_client(int argc, char** argv) {
  const std::vector<std::filesystem::path> paths = client_paths();
  const std::filesystem::path& path = access(paths[0].c_str(), X_OK) == 0 ? paths[0] : paths[1];
  std::vector<char*> args;
  std::string name = "magcal-client";
  args.push_back(name.data());
  for (int i = 0; i < argc; ++i) args.push_back(argv[i]);
  args.push_back(nullptr);
  execv(path.c_str(), args.data());
  const int why = errno;
  std::fprintf(stderr,
               "magcal %s: cannot run magcal-client, which carries out magcal run and magcal "
               "verify --daemon: looked for %s (beside magcal, as in the build tree) and %s (an "
               "installed magcal's): %s. The magcal package installs it; a build has it beside "
               "magcal (build/programs/magcal-client): run that magcal, or copy magcal-client "
               "beside this one\n",
               argc > 0 ? argv[0] : "", paths[0].c_str(), paths[1].lexically_normal().c_str(),
               std::strerror(why));
  return 2;
}

}  // namespace magcal::programs
