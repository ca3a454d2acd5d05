// Subcommands of the `magcal` tool. Each returns the process exit status:
// 0 success, 1 the data could not be calibrated/decoded, 2 usage or input error, 3 a result
// that fails its acceptance limits (--accept).
#pragma once

namespace magcal::programs {
int run_fit_command(int argc, char** argv);     // argv[0] == "fit"
int run_decode_command(int argc, char** argv);  // argv[0] == "decode"
int run_run_command(int argc, char** argv);     // argv[0] == "run"; the rig client
int run_verify_command(int argc, char** argv);  // "verify"; 3 fails --accept, 4 field mismatch
// magcal-client (the commands that talk HTTP, client_main.cpp):
int run_verify_daemon_command(int argc, char** argv);  // argv[0] == "verify", with --daemon
// In magcal: runs magcal-client with these arguments (argv[0] the command); 2 if it cannot.
int exec_client(int argc, char** argv);
}  // namespace magcal::programs
