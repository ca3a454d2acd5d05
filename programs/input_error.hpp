// InputError: a problem with what a command was given to work on (a file, a prior, a daemon's
// answer) rather than with its command line. Printed as "PROGRAM: MESSAGE", exit status 2. A
// wrong command line is cli::UsageError, printed with the usage line.
#pragma once

#include <stdexcept>

namespace magcal::programs {

class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace magcal::programs
