// scripts/demo.sh must drive only the daemon it started: a port someone else listens on is
// refused before anything is installed or built, and that listener never sees a request.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstdlib>
#include <string>

#include <gtest/gtest.h>

#include "daemon_harness.hpp"
#include "process_run.hpp"

namespace {

using magcal::testing::run;
using magcal::testing::TempDir;

// A TCP listener on a free loopback port, standing in for another program's daemon.
struct Listener {
  int fd = -1;
  int port = 0;
  Listener() {
    // CLOEXEC: the script must not inherit the socket (it would hold the port itself);
    // NONBLOCK: received() takes the connections already made and does not wait for more.
    fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t len = sizeof addr;
    if (fd < 0 || ::bind(fd, reinterpret_cast<sockaddr*>(&addr), len) != 0 ||
        ::listen(fd, 16) != 0 || ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) != 0) {
      ADD_FAILURE() << "cannot listen on a loopback port";
      return;
    }
    port = ntohs(addr.sin_port);
  }
  ~Listener() {
    if (fd >= 0) ::close(fd);
  }
  // Bytes sent by the clients that connected so far (each has closed: the script has exited).
  std::string received() const {
    std::string bytes;
    for (;;) {
      const int client = ::accept4(fd, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
      if (client < 0) break;
      char buffer[4096];
      for (;;) {
        const ssize_t n = ::recv(client, buffer, sizeof buffer, 0);
        if (n > 0) {
          bytes.append(buffer, static_cast<std::size_t>(n));
          continue;
        }
        break;  // 0: the client closed; < 0: nothing more was sent before it closed
      }
      ::close(client);
    }
    return bytes;
  }
};

TEST(Demo, RefusesAPortAnotherProgramListensOnAndSendsItNoRequest) {
  TempDir scratch("magcal-demo");
  Listener other;
  ASSERT_GT(other.port, 0);
  ::setenv("MAGCAL_DEMO_PORT", std::to_string(other.port).c_str(), 1);
  ::setenv("MAGCAL_DEMO_SECONDS", "1", 1);
  const auto result = run({"/bin/bash", MAGCAL_DEMO_SH}, scratch.path());
  ::unsetenv("MAGCAL_DEMO_PORT");
  ::unsetenv("MAGCAL_DEMO_SECONDS");
  EXPECT_EQ(result.exit_code, 1) << result.err;
  EXPECT_NE(
      result.err.find("port " + std::to_string(other.port) + " on 127.0.0.1 is already taken"),
      std::string::npos)
      << result.err;
  // Refused before installing or building: nothing of that ran.
  EXPECT_EQ(result.err.find("== building"), std::string::npos) << result.err;
  EXPECT_EQ(other.received(), "");
}

}  // namespace
