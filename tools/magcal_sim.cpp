// Placeholder until magcal-sim lands.
#include <cstdio>
int main() {
  std::fputs("magcal-sim: not built yet\n", stderr);
  return 2;
}
