// Bulk replies (/samples) against everything else: clients that ask for a large session and never
// read must neither keep /status, /health and /metrics waiting nor hold stop(). Latencies are
// printed as "[ measured ]" lines, never asserted.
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

TEST_F(HttpBulkTest, DownloadsNobodyReadsLeaveStatusHealthAndMetricsAnswering) {
  ServerOptions options;  // 8 workers, 4 of them for /events: 2 downloads at a time
  // Long enough that, were the downloads holding every worker, /status would wait past the
  // deadline below instead of being freed by a write timeout.
  options.write_timeout = 60'000ms;
  RunningServer server(service, options);
  service.set_samples_bytes(16 * 1024 * 1024);
  std::vector<std::unique_ptr<RawConnection>> downloads;
  for (int i = 0; i < 8; ++i) {
    downloads.push_back(std::make_unique<RawConnection>(server.port(), 4096));
    downloads.back()->send(request_text("GET", "/samples"));
  }
  // Every download has been answered or refused (the refusals are small, so they arrive).
  ASSERT_TRUE(wait_for([&] { return service.count("samples") >= 2; }, 20'000ms));
  for (const auto& path : {"/status", "/health", "/metrics"}) {
    SCOPED_TRACE(path);
    const auto asked = Clock::now();
    RawConnection conn(server.port());
    conn.send(request_text("GET", path));
    const HttpReply reply = conn.read_reply(20'000ms);
    const double ms = ms_since(asked);
    EXPECT_EQ(reply.status, 200) << "no answer while 8 downloads were not being read";
    std::printf("[ measured ] %s during 8 unread 16 MB /samples downloads: %.1f ms\n", path, ms);
  }
  int refused = 0;
  int served = 0;
  for (auto& d : downloads) {
    const std::string& got = d->buffer();
    d->read_until([](const std::string& b) { return b.find("\r\n") != std::string::npos; }, 5000ms);
    if (got.rfind("HTTP/1.1 503", 0) == 0) {
      ++refused;
      EXPECT_NE(got.find("Retry-After"), std::string::npos);
    } else if (got.rfind("HTTP/1.1 200", 0) == 0) {
      ++served;
    }
  }
  EXPECT_EQ(served, 2);
  EXPECT_EQ(refused, 6);
  EXPECT_EQ(service.count("samples"), 2U) << "a refused download still copied the session";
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
