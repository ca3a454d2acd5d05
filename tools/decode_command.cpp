// Placeholder until the decode command lands.
#include <cstdio>

#include "commands.hpp"

namespace magcal::tools {
int run_decode_command(int, char**) {
  std::fputs("magcal decode: not built yet\n", stderr);
  return 2;
}
}  // namespace magcal::tools
