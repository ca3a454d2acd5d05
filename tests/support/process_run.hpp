// Running a program the way a user's shell would, without a shell: fork/exec with stdout and
// stderr into files (a pipe could fill and block a chatty child), waited for with a deadline.
#pragma once

#include <sys/types.h>

#include <chrono>
#include <filesystem>
#include <string>
#include <vector>

namespace magcal::testing {

struct RunResult {
  int exit_code = -1;  // see exit_code() below; -1 when it was killed at the deadline
  std::string out;
  std::string err;
};

// Starts args[0] (a path, no PATH search) with stdout and stderr into `scratch`/stdout and
// `scratch`/stderr.
pid_t spawn(const std::vector<std::string>& args, const std::filesystem::path& scratch);
// Waits for a spawned program up to `timeout`, SIGKILLs it after that; reads what it wrote.
RunResult finish(pid_t pid, const std::filesystem::path& scratch,
                 std::chrono::milliseconds timeout = std::chrono::seconds(150));
RunResult run(const std::vector<std::string>& args, const std::filesystem::path& scratch,
              std::chrono::milliseconds timeout = std::chrono::seconds(150));

// A wait() status as a shell's $? reads it: the exit code, or 128 + the signal that ended it.
int exit_code(int wait_status);

}  // namespace magcal::testing
