// Placeholder until the fit command lands.
#include <cstdio>

#include "commands.hpp"

namespace magcal::tools {
int run_fit_command(int, char**) {
  std::fputs("magcal fit: not built yet\n", stderr);
  return 2;
}
}  // namespace magcal::tools
