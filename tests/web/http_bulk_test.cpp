// Bulk replies (/samples) to clients that never read them must not hold stop(). Times are printed
// as "[ measured ]" lines, never asserted.
#include <sys/ioctl.h>

#include "web_test_support.hpp"

namespace magcal::web::test {
namespace {

class HttpBulkTest : public ::testing::Test {
 protected:
  RecordingService service;
};

// Waits until `done()` or `timeout`; true if done.
template <typename Done>
bool wait_for(Done done, std::chrono::milliseconds timeout) {
  const auto until = Clock::now() + timeout;
  while (!done()) {
    if (Clock::now() >= until) return false;
    std::this_thread::sleep_for(10ms);
  }
  return true;
}

int bytes_waiting(int fd) {
  int n = 0;
  return ::ioctl(fd, FIONREAD, &n) == 0 ? n : 0;
}

TEST_F(HttpBulkTest, StopResetsAReplyNobodyReads) {
  ServerOptions options;
  // Without the stop reaching the blocked write, stop() would wait this long for it.
  options.write_timeout = 60'000ms;
  auto server = std::make_unique<RunningServer>(service, options);
  service.set_samples_bytes(32 * 1024 * 1024);
  RawConnection reader(server->port(), 4096);
  reader.send(request_text("GET", "/samples"));
  // The reply has begun (bytes arrive) and, at 32 MB against a 4 KiB window, must block.
  ASSERT_TRUE(wait_for([&] { return bytes_waiting(reader.fd()) > 0; }, 20'000ms));
  const double stop_ms = server->stop();
  std::printf("[ measured ] stop() with an unread 32 MB /samples reply: %.1f ms\n", stop_ms);
  EXPECT_TRUE(reader.closed_by_server(5000ms));
}

}  // namespace
}  // namespace magcal::web::test
