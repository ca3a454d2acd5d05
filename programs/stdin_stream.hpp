// Standard input as a std::istream, for the sample reader (`magcal fit -`, `magcal verify -`).
#pragma once

#include <istream>

namespace magcal::programs {

// Reads descriptor 0 with read(2), as std::cin's buffer does, without <iostream>: with GCC 12's
// libstdc++ every file that includes it constructs the standard streams and the C++ locale at
// start-up, which took ~0.4 ms and a dozen page faults of every magcal run, most of which read
// no stdin. A read error throws inside the buffer, which the stream turns into badbit.
std::istream& stdin_stream();

}  // namespace magcal::programs
