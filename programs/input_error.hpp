// InputError: a problem with what a command was given to work on (a file, a prior, a daemon's
// answer) rather than with its command line. Printed as "PROGRAM: MESSAGE", exit status 2. A
// wrong command line is cli::UsageError, printed with the usage line.
#pragma once

#include <cstdio>
#include <exception>
#include <stdexcept>
#include <string>
#include <string_view>

#include "magcal/cli/option_table.hpp"
#include "magcal/input/small_file.hpp"

namespace magcal::programs {

class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The whole text of a side file of a command (a result JSON, acceptance limits, a token), when
// it is a regular file of at most `max_bytes`; otherwise an InputError "OPTION: PATH: why".
// A leading UTF-8 byte order mark is dropped (input::read_small_text_file).
inline std::string read_side_file(std::string_view option, const std::string& path,
                                  std::size_t max_bytes = input::kMaxJsonFileBytes) {
  try {
    return input::read_small_text_file(path, max_bytes).text;
  } catch (const input::SmallFileError& error) {
    throw InputError(std::string(option) + ": " + error.what());
  }
}

// Runs a command's body and turns what it throws into a message on stderr and exit status 2:
// a UsageError with the usage line, an InputError as "PROGRAM: MESSAGE", any other exception
// as "PROGRAM: OTHER_PREFIX MESSAGE" (magcal fit and verify call that an internal error).
template <class Body>
int run_reporting_errors(std::string_view program, std::string_view usage_line,
                         std::string_view other_prefix, Body body) {
  const auto print = [&](std::string_view prefix, const char* message) {
    std::fprintf(stderr, "%.*s: %.*s%s\n", static_cast<int>(program.size()), program.data(),
                 static_cast<int>(prefix.size()), prefix.data(), message);
  };
  try {
    return body();
  } catch (const cli::UsageError& error) {
    cli::print_usage_error(stderr, program, usage_line, error.what());
  } catch (const InputError& error) {
    print("", error.what());
  } catch (const std::exception& error) {
    print(other_prefix, error.what());
  }
  return 2;
}

}  // namespace magcal::programs
