// HTTP abuse over raw sockets: what reaches the wire, and that the server stays
// answerable and its memory bounded. Figures are printed as "[ measured ]" lines, never asserted
// beyond generous functional timeouts.
#include <sys/resource.h>

#include <condition_variable>
#include <filesystem>
#include <mutex>

#include "web_test_support.hpp"

namespace magcal::web::test {
namespace {

class HttpAbuseTest : public ::testing::Test {
 protected:
  RecordingService service;
};

TEST_F(HttpAbuseTest, HugeBodyIs413FromTheContentLengthAlone) {
  ServerOptions options;  // 64 KiB body cap
  options.read_timeout = 5000ms;
  RunningServer server(service, options);
  const std::size_t five_mb = 5 * 1024 * 1024;
  RawConnection conn(server.port());
  const auto start = Clock::now();
  // Only the headers: had the server tried to read the body, no reply would come.
  conn.send(
      "POST /start HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
      "Content-Length: " +
      std::to_string(five_mb) + "\r\n\r\n");
  const auto reply = conn.read_reply(5000ms);
  const double reply_ms = ms_since(start);
  EXPECT_EQ(reply.status, 413) << reply.head;
  EXPECT_EQ(reply.json()["error"]["code"], "PAYLOAD_TOO_LARGE");
  EXPECT_EQ(lower(reply.header("Connection")), "close");
  // The body is not waited for: the server closes at once, long before its 5 s read timeout.
  const auto close_start = Clock::now();
  EXPECT_TRUE(conn.closed_by_server(2000ms)) << "the server waited for the body";
  const double close_ms = ms_since(close_start);
  EXPECT_EQ(service.count("start"), 0U);
  std::printf(
      "[ measured ] 5 MB body announced: 413 after %.2f ms, connection closed %.2f ms later\n",
      reply_ms, close_ms);
  EXPECT_LT(reply_ms, 5000.0);
}

TEST_F(HttpAbuseTest, HugeBodyWithBodySentAlsoGets413) {
  RunningServer server(service, {});
  RawConnection conn(server.port());
  const std::string body(5 * 1024 * 1024, 'x');
  const auto start = Clock::now();
  std::thread sender([&] {
    // In 64 KiB pieces, as a real client writes (one 5 MB send() would hold the socket lock and
    // delay this test's own reading).
    conn.send("POST /fit HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: " +
              std::to_string(body.size()) + "\r\n\r\n");
    for (std::size_t sent = 0; sent < body.size(); sent += 64 * 1024) {
      if (conn.send(body.substr(sent, 64 * 1024), 500ms) == 0) break;
    }
  });
  const auto reply = conn.read_reply(5000ms);
  const double reply_ms = ms_since(start);
  sender.join();
  EXPECT_EQ(reply.status, 413) << reply.head;
  std::printf("[ measured ] 5 MB body sent at once: 413 after %.2f ms\n", reply_ms);
}

TEST_F(HttpAbuseTest, ExpectContinueWithHugeBodyIsRefusedBeforeTheBody) {
  RunningServer server(service, {});
  RawConnection conn(server.port());
  conn.send(
      "POST /start HTTP/1.1\r\nHost: 127.0.0.1\r\nExpect: 100-continue\r\n"
      "Content-Length: 5242880\r\n\r\n");
  const auto reply = conn.read_reply(5000ms);
  EXPECT_EQ(reply.status, 413) << reply.head;
  EXPECT_EQ(reply.json()["error"]["code"], "PAYLOAD_TOO_LARGE");
  // A small body is invited with 100 Continue and then read.
  RawConnection small(server.port());
  small.send(
      "POST /start HTTP/1.1\r\nHost: 127.0.0.1\r\nExpect: 100-continue\r\n"
      "Content-Length: 2\r\n\r\n");
  ASSERT_TRUE(small.read_until(
      [](const std::string& b) { return b.find("\r\n\r\n") != std::string::npos; }, 3000ms));
  EXPECT_EQ(small.buffer().rfind("HTTP/1.1 100 Continue\r\n", 0), 0U) << small.buffer();
  small.buffer().clear();
  small.send("{}");
  EXPECT_EQ(small.read_reply().status, 201);
  EXPECT_EQ(service.count("start"), 1U);
}

TEST_F(HttpAbuseTest, ChunkedUploadIsRefusedWithoutReadingIt) {
  ServerOptions options;
  options.read_timeout = 4000ms;
  RunningServer server(service, options);
  RawConnection conn(server.port());
  const auto start = Clock::now();
  // Headers only, no chunk: a server that read the body would wait for the read timeout.
  conn.send("POST /start HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: chunked\r\n\r\n");
  const auto reply = conn.read_reply(3000ms);
  const double reply_ms = ms_since(start);
  EXPECT_EQ(reply.status, 411) << reply.head;
  EXPECT_EQ(reply.json()["error"]["code"], "LENGTH_REQUIRED");
  EXPECT_LT(reply_ms, 3000.0) << "the reply waited for a body";
  // Chunks sent afterwards are not taken as requests: the connection is closed.
  conn.send("10\r\n{\"label\":\"aaaa\"}\r\n0\r\n\r\nGET /status HTTP/1.1\r\nHost: x\r\n\r\n");
  EXPECT_TRUE(conn.closed_by_server(3000ms));
  EXPECT_EQ(conn.buffer().find("HTTP/1.1"), std::string::npos) << conn.buffer();
  EXPECT_EQ(service.calls().size(), 0U);
  std::printf("[ measured ] chunked upload: 411 after %.2f ms\n", reply_ms);

  EXPECT_EQ(reply.json()["error"]["message"],
            "a request body with Transfer-Encoding (chunked or any other) is not accepted; send "
            "Content-Length alone");

  // A big chunked upload streamed at once gets the same answer.
  RawConnection streaming(server.port());
  std::string chunks;
  for (int i = 0; i < 256; ++i) chunks += "4000\r\n" + std::string(0x4000, 'y') + "\r\n";
  std::thread sender([&] {
    streaming.send("POST /fit HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: chunked\r\n\r\n" +
                       chunks + "0\r\n\r\n",
                   3000ms);
  });
  const auto refused = streaming.read_reply(5000ms);
  sender.join();
  EXPECT_EQ(refused.status, 411);
  EXPECT_EQ(service.calls().size(), 0U);
}

// Transfer-Encoding: identity beside a Content-Length is refused too, and the answer says so
// rather than calling the body chunked.
TEST_F(HttpAbuseTest, AnyTransferEncodingIsRefusedByNameNotAsChunked) {
  RunningServer server(service, {});
  RawConnection conn(server.port());
  conn.send(
      "POST /start HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: identity\r\n"
      "Content-Length: 2\r\n\r\n{}");
  const auto reply = conn.read_reply(3000ms);
  EXPECT_EQ(reply.status, 411) << reply.head;
  EXPECT_EQ(reply.json()["error"]["code"], "LENGTH_REQUIRED");
  const std::string message = reply.json()["error"]["message"];
  EXPECT_EQ(message.find("chunked request bodies"), std::string::npos) << message;
  EXPECT_NE(message.find("Transfer-Encoding"), std::string::npos) << message;
  EXPECT_EQ(service.calls().size(), 0U);
}

// Sends `request` from a thread (the server stops reading it) and reads the answer.
HttpReply send_oversized(int port, const std::string& request) {
  RawConnection conn(port);
  std::thread sender([&] { conn.send(request, 3000ms); });
  auto reply = conn.read_reply(5000ms);
  sender.join();
  return reply;
}

TEST_F(HttpAbuseTest, TenThousandHeadersAreRefusedWithMemoryBounded) {
  RunningServer server(service, {});
  http(server.port(), "GET", "/health");  // warm up: threads and buffers exist
  std::string request = "GET /status HTTP/1.1\r\nHost: 127.0.0.1\r\n";
  for (int i = 0; i < 10000; ++i) request += "X-Header-" + std::to_string(i) + ": value\r\n";
  request += "\r\n";
  const long rss_before = vm_rss_kib();
  for (int round = 0; round < 5; ++round) {
    const auto reply = send_oversized(server.port(), request);
    EXPECT_EQ(reply.status, 431) << reply.head;
    EXPECT_EQ(reply.json()["error"]["code"], "HEADERS_TOO_LARGE");
  }
  const long rss_after = vm_rss_kib();
  std::printf("[ measured ] 5 x 10,000 headers (%zu bytes each): VmRSS %ld -> %ld KiB (%+ld)\n",
              request.size(), rss_before, rss_after, rss_after - rss_before);
  EXPECT_LT(rss_after - rss_before, 16 * 1024) << "memory grew with the headers";
  EXPECT_EQ(service.count("status"), 0U);
  EXPECT_EQ(http(server.port(), "GET", "/status").status, 200);
}

TEST_F(HttpAbuseTest, MegabyteRequestLineIsRefusedWithMemoryBounded) {
  RunningServer server(service, {});
  http(server.port(), "GET", "/health");
  const std::string request =
      "GET /status?" + std::string(1024 * 1024, 'a') + " HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n";
  const long rss_before = vm_rss_kib();
  for (int round = 0; round < 5; ++round) {
    const auto reply = send_oversized(server.port(), request);
    EXPECT_EQ(reply.status, 414) << reply.head;
    EXPECT_EQ(reply.json()["error"]["code"], "URI_TOO_LONG");
  }
  const long rss_after = vm_rss_kib();
  std::printf("[ measured ] 5 x 1 MB request line: VmRSS %ld -> %ld KiB (%+ld)\n", rss_before,
              rss_after, rss_after - rss_before);
  EXPECT_LT(rss_after - rss_before, 16 * 1024) << "memory grew with the request line";
  EXPECT_EQ(service.count("status"), 0U);
}

TEST_F(HttpAbuseTest, IdleKeepAliveAndSlowlorisDoNotBlockStatus) {
  ServerOptions options;
  options.worker_threads = 4;  // far fewer workers than idle connections
  options.read_timeout = 3000ms;
  options.keep_alive_timeout = 10000ms;
  RunningServer server(service, options);
  // 50 idle keep-alive connections: each made a request and stays open.
  std::vector<std::unique_ptr<RawConnection>> idle;
  for (int i = 0; i < 50; ++i) {
    idle.push_back(std::make_unique<RawConnection>(server.port()));
    idle.back()->send(request_text("GET", "/health", {}, {}, true));
    ASSERT_EQ(idle.back()->read_reply().status, 200);
  }
  // 20 more that connect and say nothing.
  std::vector<std::unique_ptr<RawConnection>> silent;
  for (int i = 0; i < 20; ++i) silent.push_back(std::make_unique<RawConnection>(server.port()));
  // Slowloris clients, twice as many as workers: one header byte every 500 ms each, for longer
  // than the header deadline.
  constexpr int kSlowClients = 8;
  std::atomic<bool> done{false};
  std::atomic<int> bytes_each{0};  // sent by every slowloris client so far
  std::mutex pace_mutex;
  std::condition_variable pace;
  std::vector<std::unique_ptr<RawConnection>> slow;
  for (int i = 0; i < kSlowClients; ++i) {
    slow.push_back(std::make_unique<RawConnection>(server.port()));
  }
  std::thread slowloris([&] {
    const std::string request = "GET /status HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ";
    for (std::size_t i = 0; !done && i < 40; ++i) {
      for (auto& c : slow) c->send(std::string(1, i < request.size() ? request[i] : 'z'), 100ms);
      ++bytes_each;
      // The slowloris' own pace, which is the abuse: no wait for the server. Ended by `done`.
      std::unique_lock lock(pace_mutex);
      pace.wait_for(lock, 500ms, [&] { return done.load(); });
    }
  });
  // Every connection open at the server (the 78 and the one asking) and the slowloris clients
  // mid-request.
  constexpr long kOpen = 50 + 20 + kSlowClients + 1;
  ASSERT_TRUE(wait_for(
      [&] {
        return bytes_each >= 2 && metric(server.port(), "magcal_http_connections_open") >= kOpen;
      },
      10'000ms));
  std::vector<double> latencies;
  for (int i = 0; i < 10; ++i) {
    const auto start = Clock::now();
    RawConnection conn(server.port());
    conn.send(request_text("GET", "/status"));
    const auto reply = conn.read_reply(5000ms);
    latencies.push_back(ms_since(start));
    EXPECT_EQ(reply.status, 200) << "GET /status #" << i << " not answered";
  }
  const long cut_off_before =
      metric(server.port(), "magcal_http_header_rejects_total{reason=\"timeout\"}");
  // Each slowloris is cut off at the header deadline with 408.
  std::vector<int> slow_status;
  for (auto& c : slow) slow_status.push_back(c->read_reply(8000ms).status);
  {
    std::lock_guard lock(pace_mutex);
    done = true;
  }
  pace.notify_all();
  slowloris.join();
  EXPECT_EQ(slow_status, std::vector<int>(kSlowClients, 408));
  std::sort(latencies.begin(), latencies.end());
  std::printf(
      "[ measured ] GET /status with 50 idle keep-alive + 20 silent + 8 slowloris, 4 workers: "
      "median %.2f ms, max %.2f ms (10 requests, %ld slowloris cut off by then)\n",
      latencies[latencies.size() / 2], latencies.back(), cut_off_before);
  // The idle ones are still usable (they were parked, not dropped).
  idle.front()->send(request_text("GET", "/health", {}, {}, true));
  EXPECT_EQ(idle.front()->read_reply().status, 200);
}

TEST_F(HttpAbuseTest, PartialPipelinedRequestTimesOutWithoutAWorker) {
  ServerOptions options;
  options.worker_threads = 1;
  options.read_timeout = 1000ms;
  RunningServer server(service, options);
  RawConnection conn(server.port());
  // A whole request, then the start of a second one that never ends.
  conn.send(request_text("GET", "/health", {}, {}, true) + "GET /status HTTP/1.1\r\nHost: x");
  EXPECT_EQ(conn.read_reply().status, 200);
  // The only worker is free meanwhile.
  EXPECT_EQ(http(server.port(), "GET", "/status").status, 200);
  const auto start = Clock::now();
  const auto timed_out = conn.read_reply(5000ms);
  EXPECT_EQ(timed_out.status, 408) << timed_out.head;
  std::printf("[ measured ] partial pipelined request answered 408 after %.0f ms (deadline 1 s)\n",
              ms_since(start));
}

// A client taking ~10 kB/s keeps its download: the stall bound counts from the last byte it took,
// not from the last POLLOUT (Linux raises that only once a third of the send buffer is free).
// Its download slot leaves /status a worker meanwhile, and it gets the reply whole.
TEST_F(HttpAbuseTest, SlowReaderKeepsItsDownloadAndStatusStillFindsAWorker) {
  ServerOptions options;
  options.worker_threads = 3;  // one download, one /events stream, one left for /status
  // Well above the time the reader takes to free a TCP window's step (~4 KiB of its 4 KiB buffer).
  options.download_stall_timeout = 2000ms;
  std::mutex mutex;
  std::vector<std::string> lines;
  options.log = [&](int, const std::string& line) {
    std::lock_guard lock(mutex);
    lines.push_back(line);
  };
  RunningServer server(service, options);
  const std::size_t size = 4 * 1024 * 1024;
  service.set_samples_bytes(size);
  RawConnection slow(server.port(), 4096);
  slow.send(request_text("GET", "/samples"));
  const auto start = Clock::now();
  // Reads 1 KiB every 100 ms for 3 stall bounds. The pause is the slow reader's pace, which is
  // what is tested, not a wait for the server.
  std::string got;
  bool closed = false;
  while (!closed && ms_since(start) < 6000) {
    char chunk[1024];
    pollfd p{slow.fd(), POLLIN, 0};
    if (::poll(&p, 1, 100) > 0) {
      const ssize_t n = ::recv(slow.fd(), chunk, sizeof chunk, 0);
      if (n <= 0) {
        closed = true;
      } else {
        got.append(chunk, static_cast<std::size_t>(n));
      }
    }
    std::this_thread::sleep_for(100ms);  // the slow reader's pace (above), not a wait
  }
  const double kept_ms = ms_since(start);
  EXPECT_FALSE(closed) << "reset after " << got.size() << " bytes although it kept reading";
  const auto asked = Clock::now();
  EXPECT_EQ(http(server.port(), "GET", "/status").status, 200);
  const double status_ms = ms_since(asked);
  // The rest at full speed: the reply is whole, its final chunk included.
  const bool ended = slow.read_until(
      [](const std::string& rest) { return rest.ends_with("\r\n0\r\n\r\n"); }, 30'000ms);
  got += slow.buffer();
  EXPECT_TRUE(ended);
  EXPECT_TRUE(got.ends_with("\r\n0\r\n\r\n")) << "cut after " << got.size() << " bytes";
  EXPECT_GT(got.size(), size);
  std::printf(
      "[ measured ] a 10 kB/s reader kept its download for %.0f ms (stall bound 2000 ms); "
      "/status beside it answered in %.0f ms\n",
      kept_ms, status_ms);
  std::lock_guard lock(mutex);
  for (const auto& line : lines) EXPECT_EQ(line.find("reset"), std::string::npos) << line;
}

TEST_F(HttpAbuseTest, ConnectionsBeyondTheLimitAreClosedAndServiceRecovers) {
  ServerOptions options;
  options.max_connections = 10;
  RunningServer server(service, options);
  std::vector<std::unique_ptr<RawConnection>> held;
  for (int i = 0; i < 10; ++i) {
    held.push_back(std::make_unique<RawConnection>(server.port()));
    // Its reply shows it accepted; keep-alive, it stays open, parked.
    held.back()->send(request_text("GET", "/health", {}, {}, true));
    ASSERT_EQ(held.back()->read_reply().status, 200);
  }
  RawConnection extra(server.port());
  EXPECT_TRUE(extra.closed_by_server(2000ms)) << "the 11th connection was kept";
  held.clear();
  // Once the server has seen the closes, it serves again.
  EXPECT_TRUE(
      wait_for([&] { return http(server.port(), "GET", "/status").status == 200; }, 10'000ms));
}

double cpu_seconds() {
  rusage usage{};
  ::getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_utime.tv_sec + usage.ru_stime.tv_sec) +
         static_cast<double>(usage.ru_utime.tv_usec + usage.ru_stime.tv_usec) / 1e6;
}

// UBSan's vptr check, the first time it meets an object's (vtable, type) pair, tests that the
// vtable is readable by writing it into a pipe(): with no two descriptors free it reports a valid
// object as "object has invalid vptr" (reproduced with a 20-line program under a tight ulimit -n).
// So while this test holds the process out of descriptors, no connection may end: the first one
// (the /health below) is waited for until the server has destroyed it, and the clients are
// closed only once descriptors are back.
TEST_F(HttpAbuseTest, OutOfDescriptorsDoesNotSpinAndRecovers) {
  RunningServer server(service, {});
  {
    RawConnection first(server.port());
    first.send(request_text("GET", "/health"));
    ASSERT_EQ(first.read_reply().status, 200);
    // EOF comes only after the server has destroyed its side of the connection.
    ASSERT_TRUE(first.closed_by_server(10'000ms));
  }
  rlimit original{};
  ASSERT_EQ(::getrlimit(RLIMIT_NOFILE, &original), 0);
  // Client sockets made while descriptors are plentiful and connected once none is left, so the
  // server can accept none of them (its accept() fails with EMFILE) whatever the threads' order.
  std::vector<int> clients;
  for (int i = 0; i < 2; ++i) clients.push_back(::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0));
  ASSERT_GE(*std::min_element(clients.begin(), clients.end()), 0);
  int highest_fd = 0;
  for (const auto& entry : std::filesystem::directory_iterator("/proc/self/fd")) {
    highest_fd = std::max(highest_fd, std::stoi(entry.path().filename().string()));
  }
  const std::uint64_t pauses_before = server.server().accept_pauses();
  rlimit tight = original;
  tight.rlim_cur = static_cast<rlim_t>(highest_fd) + 1;
  ASSERT_EQ(::setrlimit(RLIMIT_NOFILE, &tight), 0);
  // Below the limit, the free numbers (the directory's own, any gap) are taken too.
  std::vector<int> fillers;
  for (int fd = ::dup(clients[0]); fd >= 0; fd = ::dup(clients[0])) fillers.push_back(fd);
  const auto out_since = std::chrono::steady_clock::now();  // no accept is tried before this
  bool connected = true;
  for (const int fd : clients) connected = connect_loopback(fd, server.port()) && connected;
  // The server shows the shortage by counting a paused accept; two more mean it rested 100 ms,
  // tried again and paused again, twice, and the CPU spent over those rests says it idled.
  // No ASSERT before the limit is back: returning now would close the clients out of descriptors.
  const auto& http_server = server.server();
  const bool paused =
      wait_for([&] { return http_server.accept_pauses() > pauses_before; }, 10'000ms);
  const std::uint64_t pauses_first = http_server.accept_pauses();
  const double cpu_before = cpu_seconds();
  const bool paused_again =
      paused && wait_for([&] { return http_server.accept_pauses() >= pauses_first + 2; }, 10'000ms);
  const double cpu_used = cpu_seconds() - cpu_before;
  const std::uint64_t pauses_seen = http_server.accept_pauses() - pauses_before;
  const auto out_for = std::chrono::steady_clock::now() - out_since;  // read after the count
  // Descriptors back before the clients go: a client's close lets the server close its end,
  // and that destructor must not run (sanitized) while the process is still out of descriptors.
  ASSERT_EQ(::setrlimit(RLIMIT_NOFILE, &original), 0);
  for (const int fd : fillers) ::close(fd);
  for (const int fd : clients) ::close(fd);
  ASSERT_TRUE(connected);
  ASSERT_TRUE(paused) << "accept never paused: were descriptors short at the server?";
  EXPECT_TRUE(paused_again) << "accepting stayed paused: the server never tried again";
  std::printf(
      "[ measured ] out of descriptors with connections pending: %llu accepts paused, "
      "%.3f s CPU over two of the server's rests\n",
      static_cast<unsigned long long>(pauses_seen), cpu_used);
  EXPECT_LT(cpu_used, 0.1) << "the accept loop spins when out of descriptors";
  // A server that rests 100 ms pauses at most once per rest over the time the test was out of
  // descriptors, however slowly the test ran; one that spins counts thousands.
  const auto rests = static_cast<std::uint64_t>(out_for / 100ms);
  EXPECT_LE(pauses_seen, rests + 2) << "the accept loop retries without resting: " << pauses_seen
                                    << " pauses in " << rests << " rests' time";
  EXPECT_TRUE(
      wait_for([&] { return http(server.port(), "GET", "/status").status == 200; }, 10'000ms));
  // Having accepted again, the server says it is no longer paused.
  EXPECT_EQ(metric(server.port(), "magcal_http_accept_paused"), 0);
  EXPECT_GE(metric(server.port(), "magcal_http_accept_pauses_total"),
            static_cast<long>(pauses_seen));
}

TEST_F(HttpAbuseTest, StopDoesNotWaitForSlowClients) {
  ServerOptions options;
  options.read_timeout = 5000ms;
  auto server = std::make_unique<RunningServer>(service, options);
  RawConnection half(server->port());
  half.send("GET /status HTTP/1.1\r\nHost: 127.0.0.1\r\n");  // headers never finished
  RawConnection body(server->port());
  body.send("POST /start HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 100\r\n\r\n{");
  RawConnection idle(server->port());
  // All three accepted (and the one asking): a half-sent request, a body being read, an idle one.
  ASSERT_TRUE(wait_for([&] { return metric(server->port(), "magcal_http_connections_open") >= 4; },
                       10'000ms));
  const double stop_ms = server->stop();
  std::printf(
      "[ measured ] stop() with a half-sent request, a half-sent body and an idle "
      "connection: %.1f ms\n",
      stop_ms);
  EXPECT_LT(stop_ms, 3000.0);
  EXPECT_TRUE(half.closed_by_server(1000ms));
  EXPECT_TRUE(idle.closed_by_server(1000ms));
}

}  // namespace
}  // namespace magcal::web::test
