// Bulk replies (/samples, exports) against everything else: clients that ask for a large session
// and never read must neither keep /status, /health and /metrics waiting nor hold stop(). Times
// are printed as "[ measured ]" lines, never asserted.
#include <sched.h>
#include <sys/ioctl.h>

#include <algorithm>
#include <condition_variable>
#include <mutex>
#include <optional>

#include "web_test_support.hpp"

namespace magcal::web::test {
namespace {

class HttpBulkTest : public ::testing::Test {
 protected:
  RecordingService service;
};

int bytes_waiting(int fd) {
  int n = 0;
  return ::ioctl(fd, FIONREAD, &n) == 0 ? n : 0;
}

double percentile(std::vector<double> values, double p) {
  std::sort(values.begin(), values.end());
  const auto rank = static_cast<std::size_t>(p * static_cast<double>(values.size() - 1) + 0.5);
  return values[std::min(rank, values.size() - 1)];
}

TEST_F(HttpBulkTest, DownloadsNobodyReadsLeaveStatusHealthAndMetricsAnswering) {
  ServerOptions options;  // 8 workers, 4 of them for /events: 2 downloads at a time
  // Longer than the test: were the downloads holding every worker, /status would wait past its
  // deadline below instead of being freed by the stall bound.
  options.download_stall_timeout = 120'000ms;
  RunningServer server(service, options);
  service.set_samples_bytes(32 * 1024 * 1024);  // far more than 4 KiB windows and socket buffers
  std::vector<std::unique_ptr<RawConnection>> downloads;
  for (int i = 0; i < 8; ++i) {
    downloads.push_back(std::make_unique<RawConnection>(server.port(), 4096));
    downloads.back()->send(request_text("GET", "/samples"));
  }
  // Each download gets its status line: 200 and a stalled body, or a small 503.
  int served = 0;
  int refused = 0;
  for (auto& d : downloads) {
    ASSERT_TRUE(d->read_until(
        [](const std::string& b) { return b.find("\r\n\r\n") != std::string::npos; }, 30'000ms));
    const std::string& got = d->buffer();
    if (got.rfind("HTTP/1.1 503", 0) == 0) {
      ++refused;
      EXPECT_NE(got.find("Retry-After: 2"), std::string::npos) << got;
      d->read_until([](const std::string& b) { return b.find("}}") != std::string::npos; },
                    30'000ms);
      EXPECT_NE(got.find("TOO_MANY_DOWNLOADS"), std::string::npos) << got;
    } else if (got.rfind("HTTP/1.1 200", 0) == 0) {
      ++served;
    }
  }
  EXPECT_EQ(served, 2);
  EXPECT_EQ(refused, 6);
  EXPECT_EQ(service.count("samples"), 2U) << "a refused download still asked the service";

  // Polled while the two admitted downloads stay stalled: every answer comes.
  std::vector<double> status_ms;
  for (int round = 0; round < 40; ++round) {
    for (const std::string path : {"/status", "/health", "/metrics"}) {
      SCOPED_TRACE(path);
      const auto asked = Clock::now();
      RawConnection conn(server.port());
      conn.send(request_text("GET", path));
      const HttpReply reply = conn.read_reply(20'000ms);
      ASSERT_EQ(reply.status, 200) << "no answer while downloads were not being read";
      if (path == "/status") status_ms.push_back(ms_since(asked));
    }
  }
  std::printf(
      "[ measured ] /status during 2 stalled + 6 refused downloads: p50 %.2f ms, "
      "p99 %.2f ms, max %.2f ms (%zu polls)\n",
      percentile(status_ms, 0.5), percentile(status_ms, 0.99), percentile(status_ms, 1.0),
      status_ms.size());
  EXPECT_EQ(metric_line(server.port(), "magcal_http_bulk_replies"), "magcal_http_bulk_replies 2");

  // The slots come back when the clients go: a new download is served.
  downloads.clear();
  EXPECT_TRUE(wait_for(
      [&] {
        return metric_line(server.port(), "magcal_http_bulk_replies") ==
               "magcal_http_bulk_replies 0";
      },
      30'000ms));
  service.set_samples_bytes(0);
  const auto again = http(server.port(), "GET", "/samples");
  EXPECT_EQ(again.status, 200);
  EXPECT_EQ(again.body, "x,y,z\n1,2,3\n");
}

// A client that has read one download whole may ask for the next at once: its slot is free by
// then, not only when the server thread gets round to dropping the finished reply.
TEST_F(HttpBulkTest, ADownloadReadWholeHasGivenItsSlotBackBeforeTheNextOneAsks) {
  // The client and every server thread on one core, as on a loaded machine: the server thread is
  // then often preempted between writing a reply's last byte and dropping the reply, the window
  // this is about (before the fix: 9-28 of 2000 downloads refused on one core, 1 of 2000 on
  // two). Threads inherit the affinity of the one that starts them.
  cpu_set_t before;
  ASSERT_EQ(sched_getaffinity(0, sizeof before, &before), 0);
  cpu_set_t one;
  CPU_ZERO(&one);
  for (std::size_t cpu = 0; cpu < static_cast<std::size_t>(CPU_SETSIZE); ++cpu) {
    if (CPU_ISSET(cpu, &before)) {
      CPU_SET(cpu, &one);
      break;
    }
  }
  ASSERT_EQ(sched_setaffinity(0, sizeof one, &one), 0);
  ServerOptions options;
  options.max_bulk_replies = 1;
  RunningServer server(service, options);
  int refused = 0;
  for (int i = 0; i < 2000; ++i) {
    const auto reply = http(server.port(), "GET", i % 2 == 0 ? "/samples" : "/result?format=c");
    if (reply.status != 200) ++refused;
  }
  EXPECT_EQ(refused, 0) << "of 2000 downloads asked one after another";
  sched_setaffinity(0, sizeof before, &before);
}

TEST_F(HttpBulkTest, ExportsShareTheDownloadLimitAndAreWrittenWhole) {
  ServerOptions options;
  options.max_bulk_replies = 1;
  options.download_stall_timeout = 120'000ms;
  RunningServer server(service, options);
  service.set_samples_bytes(32 * 1024 * 1024);
  auto download = std::make_unique<RawConnection>(server.port(), 4096);
  download->send(request_text("GET", "/samples"));
  ASSERT_TRUE(download->read_until(
      [](const std::string& b) { return b.find("\r\n\r\n") != std::string::npos; }, 30'000ms));
  ASSERT_EQ(download->buffer().rfind("HTTP/1.1 200", 0), 0u);
  const auto refused = http(server.port(), "GET", "/result?format=c");
  EXPECT_EQ(refused.status, 503);
  EXPECT_EQ(refused.json()["error"]["code"], "TOO_MANY_DOWNLOADS");
  EXPECT_EQ(service.count("result"), 0U);
  // The JSON result is no download: it is answered beside the stalled one.
  EXPECT_EQ(http(server.port(), "GET", "/result").status, 200);
  download.reset();
  ASSERT_TRUE(wait_for(
      [&] {
        return metric_line(server.port(), "magcal_http_bulk_replies") ==
               "magcal_http_bulk_replies 0";
      },
      30'000ms));
  const auto exported = http(server.port(), "GET", "/result?format=c");
  EXPECT_EQ(exported.status, 200);
  EXPECT_EQ(exported.body, "/* C export */\n");
  EXPECT_EQ(exported.header("Content-Type"), "text/x-c; charset=utf-8");
}

TEST_F(HttpBulkTest, StopResetsAReplyNobodyReads) {
  ServerOptions options;
  // Without the stop reaching the blocked write, stop() would wait this long for it.
  options.download_stall_timeout = 60'000ms;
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

// /samples as a slow link gets it: 64-byte pieces, each made once the client has the last one,
// until `slow_for` has passed, then a tail far larger than the socket buffers, so the server
// blocks on the client again only after the time a whole reply used to have.
class PacedSamplesService : public RecordingService {
 public:
  explicit PacedSamplesService(std::chrono::milliseconds slow_for) : slow_for_(slow_for) {}
  Reply samples(std::size_t) override {
    Reply reply;
    reply.content_type = "text/csv; charset=utf-8";
    reply.stream = [this, made = std::size_t{0}, tail_sent = false,
                    begun = std::optional<Clock::time_point>()](std::string& piece) mutable {
      piece.clear();
      if (!begun) begun = Clock::now();
      if (tail_sent) return true;  // done
      // Bounded only so that a client gone for good cannot hold the server's stop.
      std::unique_lock lock(mutex_);
      if (!received_.wait_for(lock, 30s, [&] { return client_bytes_ >= made; })) return false;
      lock.unlock();
      tail_sent = Clock::now() - *begun >= slow_for_;
      piece.assign(tail_sent ? kTailBytes : 64, tail_sent ? 'y' : 'x');
      made += piece.size();
      return true;
    };
    return reply;
  }
  // The client has `bytes` of the reply (head and chunk lines included).
  void client_has(std::size_t bytes) {
    {
      std::lock_guard lock(mutex_);
      client_bytes_ = bytes;
    }
    received_.notify_all();
  }
  static constexpr std::size_t kTailBytes = 16 * 1024 * 1024;  // 4 times tcp_wmem's usual max

 private:
  std::chrono::milliseconds slow_for_;
  std::mutex mutex_;
  std::condition_variable received_;
  std::size_t client_bytes_ = 0;
};

// A download is bounded by its stalls, not its total time: one that keeps going for longer than
// 6 x write_timeout (the whole-reply bound that used to reset it) is written whole.
TEST(HttpDownloadTime, AStreamedReplyThatKeepsGoingOutlastsTheWholeReplyBound) {
  ServerOptions options;
  options.write_timeout = 500ms;  // 3 s for a whole reply made at once
  options.download_stall_timeout = 500ms;
  PacedSamplesService service(3500ms);
  std::mutex mutex;
  std::vector<std::string> lines;
  options.log = [&](int, const std::string& line) {
    std::lock_guard lock(mutex);
    lines.push_back(line);
  };
  RunningServer server(service, options);
  RawConnection reader(server.port(), 65536);
  reader.send(request_text("GET", "/samples"));
  const auto begun = Clock::now();
  const bool ended = reader.read_until(
      [&](const std::string& got) {
        service.client_has(got.size());
        return got.ends_with("\r\n0\r\n\r\n");
      },
      60'000ms);
  std::printf("[ measured ] a paced /samples reply of %zu bytes took %.0f ms\n",
              reader.buffer().size(), ms_since(begun));
  EXPECT_TRUE(ended);
  EXPECT_TRUE(reader.buffer().ends_with("\r\n0\r\n\r\n"))
      << "cut after " << reader.buffer().size() << " bytes";
  EXPECT_GT(reader.buffer().size(), PacedSamplesService::kTailBytes);
  std::lock_guard lock(mutex);
  for (const auto& line : lines) EXPECT_EQ(line.find("reset"), std::string::npos) << line;
}

// A client that stops reading still loses its download once it has taken no byte for the stall
// bound, and the log says which reply, after how much and why.
TEST(HttpDownloadTime, AReplyNobodyReadsIsResetAfterTheStallBoundAndLogged) {
  RecordingService service;
  ServerOptions options;
  options.download_stall_timeout = 300ms;
  std::mutex mutex;
  std::vector<std::pair<int, std::string>> lines;
  options.log = [&](int priority, const std::string& line) {
    std::lock_guard lock(mutex);
    lines.emplace_back(priority, line);
  };
  RunningServer server(service, options);
  service.set_samples_bytes(32 * 1024 * 1024);
  RawConnection reader(server.port(), 4096);
  reader.send(request_text("GET", "/samples?from=0"));
  const auto logged = [&] {
    std::lock_guard lock(mutex);
    return std::any_of(lines.begin(), lines.end(), [](const auto& line) {
      return line.first == 4 &&
             line.second.starts_with("reply to GET /samples?from=0 reset after ") &&
             line.second.ends_with(" bytes: the client took none of it for 300 ms");
    });
  };
  EXPECT_TRUE(wait_for(logged, 30'000ms)) << "no reset logged";
  EXPECT_TRUE(reader.closed_by_server(5000ms));
  EXPECT_LT(reader.buffer().size(), std::size_t{32 * 1024 * 1024});
  EXPECT_TRUE(wait_for(
      [&] {
        return metric_line(server.port(), "magcal_http_bulk_replies") ==
               "magcal_http_bulk_replies 0";
      },
      30'000ms));
}

}  // namespace
}  // namespace magcal::web::test
