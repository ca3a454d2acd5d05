// The edges of a request head and body: a body sent slowly (held by the poll thread, never by a
// worker), lines over httplib's compiled-in line limits, framing headers with empty values,
// control bytes in the head, and the log lines refused requests leave.
#include <string_view>

#include "web_test_support.hpp"

namespace magcal::web::test {
namespace {

class HttpEdgesTest : public ::testing::Test {
 protected:
  RecordingService service;
};

// A complete POST /start after the request under test: if the server read on, it would start a
// session.
const std::string kSmuggled =
    "POST /start HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 0\r\n\r\n";

// Log lines of a server, kept for the test.
struct LogLines {
  std::mutex mutex;
  std::vector<std::string> lines;
  void add(const std::string& line) {
    std::lock_guard lock(mutex);
    lines.push_back(line);
  }
  std::size_t count(const std::string& part) {
    std::lock_guard lock(mutex);
    return static_cast<std::size_t>(std::count_if(lines.begin(), lines.end(), [&](const auto& l) {
      return l.find(part) != std::string::npos;
    }));
  }
  std::string all() {
    std::lock_guard lock(mutex);
    std::string out;
    for (const auto& l : lines) out += l + "\n";
    return out;
  }
};

TEST_F(HttpEdgesTest, SlowBodiesHoldNoWorkerAndAreAnswered408) {
  ServerOptions options;
  options.worker_threads = 2;  // far fewer than the slow clients
  options.read_timeout = 3000ms;
  RunningServer server(service, options);
  // Each announces 100 bytes and sends one: as a worker read bodies, each held one for 3 s.
  constexpr int kSlow = 8;
  std::vector<std::unique_ptr<RawConnection>> slow;
  for (int i = 0; i < kSlow; ++i) {
    slow.push_back(std::make_unique<RawConnection>(server.port()));
    slow.back()->send("POST /start HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 100\r\n\r\n{");
  }
  ASSERT_TRUE(wait_for(
      [&] { return metric(server.port(), "magcal_http_connections_open") >= kSlow + 1; }, 5000ms));
  const auto start = Clock::now();
  for (int i = 0; i < 5; ++i) EXPECT_EQ(http(server.port(), "GET", "/health").status, 200);
  const double health_ms = ms_since(start);
  // None of the slow ones was answered meanwhile: they were waiting, not being refused.
  for (auto& c : slow) EXPECT_TRUE(c->buffer().empty());
  for (auto& c : slow) {
    const HttpReply reply = c->read_reply(8000ms);
    EXPECT_EQ(reply.status, 408) << reply.head;
    EXPECT_EQ(reply.json()["error"]["message"], "request body not received in time");
    EXPECT_TRUE(c->closed_by_server(5000ms));
  }
  EXPECT_EQ(metric(server.port(), "magcal_http_body_timeouts_total"), kSlow);
  EXPECT_EQ(service.count("start"), 0U);
  std::printf("[ measured ] 5 x GET /health beside %d slow bodies, 2 workers: %.2f ms\n", kSlow,
              health_ms);
}

TEST_F(HttpEdgesTest, ABodyIsHandedOnOnlyWholeEvenAfterAPipelinedRequest) {
  ServerOptions options;
  options.worker_threads = 1;
  options.read_timeout = 60'000ms;  // no 408 in the test's time: the body comes when it comes
  RunningServer server(service, options);
  const std::string body = R"({"label": "slow"})";
  RawConnection conn(server.port());
  // A whole request, then a second one with all but the last byte of its body.
  conn.send(request_text("GET", "/health", {}, {}, true) +
            request_text("POST", "/start", body)
                .substr(0, request_text("POST", "/start", body).size() - 1));
  EXPECT_EQ(conn.read_reply().status, 200);
  // The only worker is free while the second body is incomplete.
  EXPECT_EQ(http(server.port(), "GET", "/status").status, 200);
  EXPECT_EQ(service.count("start"), 0U);
  conn.send("}");
  const HttpReply started = conn.read_reply();
  EXPECT_EQ(started.status, 201) << started.head << started.body;
  ASSERT_EQ(service.count("start"), 1U);
  EXPECT_EQ(service.calls().back().body["label"], "slow");
}

TEST_F(HttpEdgesTest, ABodyOfTheLimitBehindLargeHeadersArrivesWhole) {
  RunningServer server(service, {});
  const ServerOptions defaults;
  // 15 KiB of headers (under 16 KiB, each line under 8 KiB) and a 64 KiB body: both limits.
  std::vector<std::string> headers;
  for (int i = 0; i < 3; ++i)
    headers.push_back("X-Pad-" + std::to_string(i) + ": " + std::string(5000, 'p'));
  const std::string prefix = R"({"label": ")";
  const std::string body =
      prefix + std::string(defaults.max_body_bytes - prefix.size() - 2, 'b') + "\"}";
  ASSERT_EQ(body.size(), defaults.max_body_bytes);
  RawConnection conn(server.port());
  conn.send(request_text("POST", "/start", body, headers), 10'000ms);
  const HttpReply reply = conn.read_reply(10'000ms);
  EXPECT_EQ(reply.status, 201) << reply.head << reply.body;
  ASSERT_EQ(service.count("start"), 1U);
  EXPECT_EQ(service.calls().back().body["label"].get<std::string>().size(), body.size() - 13);
}

TEST_F(HttpEdgesTest, LinesOverHttplibsLineLimitsAre414And431SayingWhichLimit) {
  RunningServer server(service, {});
  // A line counts with its CRLF: 8192 bytes pass, 8193 do not.
  const auto header_line = [](std::size_t bytes) {
    return "X-Cookie: " + std::string(bytes - std::string("X-Cookie: \r\n").size(), 'c');
  };
  EXPECT_EQ(http(server.port(), "GET", "/health", {}, {header_line(8192)}).status, 200);
  struct Case {
    const char* what;
    std::string head;
    int status;
    std::string message;
  };
  const std::string host = "Host: 127.0.0.1\r\n";
  const std::vector<Case> cases = {
      {"a header line of 8193 bytes",
       "GET /health HTTP/1.1\r\n" + host + header_line(8193) + "\r\n\r\n", 431,
       "a header line over 8192 bytes"},
      {"a header line of 16000 bytes",
       "GET /health HTTP/1.1\r\n" + host + header_line(16000) + "\r\n\r\n", 431,
       "a header line over 8192 bytes"},
      {"a request line of 9000 bytes",
       "GET /health?" + std::string(9000, 'q') + " HTTP/1.1\r\n" + host + "\r\n", 414,
       "request line over 8192 bytes"},
      {"three header lines of 6000 bytes",
       "GET /health HTTP/1.1\r\n" + host + header_line(6000) + "\r\n" + header_line(6000) + "\r\n" +
           header_line(6000) + "\r\n\r\n",
       431, "request line and headers over 16384 bytes"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.what);
    RawConnection conn(server.port());
    conn.send(c.head + kSmuggled);
    const HttpReply reply = conn.read_reply();
    EXPECT_EQ(reply.status, c.status) << reply.head;
    EXPECT_EQ(reply.json()["error"]["message"], c.message) << reply.body;
    EXPECT_TRUE(conn.closed_by_server(5000ms));
  }
  EXPECT_EQ(metric(server.port(), "magcal_http_header_rejects_total{reason=\"too_large\"}"),
            static_cast<long>(cases.size()));
  EXPECT_EQ(service.count("start"), 0U);
}

// httplib drops a header line with an empty value; the framing is read from the head as sent.
TEST_F(HttpEdgesTest, AnEmptyContentLengthOrTransferEncodingIsRefusedNotIgnored) {
  RunningServer server(service, {});
  struct Case {
    const char* what;
    std::string headers;
    int status;
  };
  const std::vector<Case> cases = {
      {"an empty Content-Length", "Content-Length:\r\n", 400},
      {"an empty Content-Length of spaces", "Content-Length:  \r\n", 400},
      {"a second, empty Content-Length", "Content-Length: 2\r\nContent-Length:\r\n", 400},
      {"an empty Transfer-Encoding", "Transfer-Encoding:\r\nContent-Length: 2\r\n", 411},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.what);
    RawConnection conn(server.port());
    conn.send("POST /start HTTP/1.1\r\nHost: 127.0.0.1\r\n" + c.headers + "\r\n{}" + kSmuggled);
    const HttpReply reply = conn.read_reply();
    EXPECT_EQ(reply.status, c.status) << reply.head << reply.body;
    EXPECT_EQ(lower(reply.header("Connection")), "close");
    EXPECT_TRUE(conn.closed_by_server(5000ms));
  }
  EXPECT_EQ(service.count("start"), 0U) << "a request with an empty framing header was served";
}

// RFC 9110 §5.5: httplib cut a value at a NUL, so "Content-Length: 2\0 99" was framed as 2.
TEST_F(HttpEdgesTest, AControlByteInTheHeadIsRefused) {
  ServerOptions options;
  options.token = "s3cret-token-0123456789";
  RunningServer server(service, options);
  const std::string auth = "Authorization: Bearer s3cret-token-0123456789";
  int probe = 0;
  for (const std::string& line : {
           std::string("Host: 127.0.0.1\0.evil.com", 25),
           std::string("Content-Length: 2\0"
                       "99",
                       20),
           auth + std::string("\0junk", 5),
           std::string("X-A: a\x01z"),
           std::string("X-A: a\x7fz"),
       }) {
    SCOPED_TRACE("probe " + std::to_string(probe++));
    RawConnection conn(server.port());
    conn.send("POST /start HTTP/1.1\r\nHost: 127.0.0.1\r\n" + auth + "\r\n" + line +
              "\r\nContent-Length: 2\r\n\r\n{}" + kSmuggled);
    const HttpReply reply = conn.read_reply();
    EXPECT_EQ(reply.status, 400) << reply.head << reply.body;
    EXPECT_NE(reply.json()["error"]["message"].get<std::string>().find("a control byte (0x"),
              std::string::npos)
        << reply.body;
    EXPECT_TRUE(conn.closed_by_server(5000ms));
  }
  EXPECT_EQ(service.count("start"), 0U);
  // A tab is the one control byte a value may hold.
  EXPECT_EQ(http(server.port(), "GET", "/status", {}, {auth, "X-A: a\tb"}).status, 200);
}

TEST_F(HttpEdgesTest, RefusedRequestsAreLoggedOncePerKindWithThePeerAndNeverTheToken) {
  LogLines log;
  ServerOptions options;
  options.token = "s3cret-token-0123456789";
  options.read_timeout = 500ms;
  options.log = [&log](int, const std::string& line) { log.add(line); };
  RunningServer server(service, options);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(
        http(server.port(), "GET", "/status", {}, {"Authorization: Bearer s3cret-token-0"}).status,
        401);
  }
  RawConnection chunked(server.port());
  chunked.send("POST /start HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: chunked\r\n\r\n");
  EXPECT_EQ(chunked.read_reply().status, 411);
  RawConnection slow(server.port());
  slow.send("POST /start HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 10\r\n\r\n{");
  EXPECT_EQ(slow.read_reply().status, 408);
  RawConnection nul(server.port());
  const char with_nul[] = "GET /health HTTP/1.1\r\nHost: 127.0.0.1\0x\r\n\r\n";
  nul.send(std::string(with_nul, sizeof with_nul - 1));
  EXPECT_EQ(nul.read_reply().status, 400);
  ASSERT_TRUE(wait_for([&] { return log.count("refused 400 ") == 1; }, 5000ms)) << log.all();
  EXPECT_EQ(log.count("refused 401 UNAUTHORIZED from 127.0.0.1:"), 1U) << log.all();
  EXPECT_EQ(log.count("wrong bearer token"), 1U) << "three refusals, one line: " << log.all();
  EXPECT_EQ(log.count("refused 411 LENGTH_REQUIRED from 127.0.0.1:"), 1U) << log.all();
  EXPECT_EQ(log.count("refused 408 REQUEST_TIMEOUT from 127.0.0.1:"), 1U) << log.all();
  EXPECT_EQ(log.count("request body not received in time"), 1U) << log.all();
  EXPECT_EQ(log.count("a control byte (0x00) in the request head"), 1U) << log.all();
  EXPECT_EQ(log.count("s3cret"), 0U) << "a token reached the log: " << log.all();
}

TEST_F(HttpEdgesTest, AConnectionOverTheLimitIsLogged) {
  LogLines log;
  ServerOptions options;
  options.max_connections = 1;
  options.log = [&log](int, const std::string& line) { log.add(line); };
  RunningServer server(service, options);
  RawConnection held(server.port());
  held.send(request_text("GET", "/health", {}, {}, true));
  ASSERT_EQ(held.read_reply().status, 200);
  RawConnection refused(server.port());
  EXPECT_TRUE(refused.closed_by_server(5000ms));
  ASSERT_TRUE(
      wait_for([&] { return log.count("refused TOO_MANY_CONNECTIONS from 127.0.0.1:"); }, 5000ms))
      << log.all();
  EXPECT_EQ(log.count("closed at once: max_connections (1) are open"), 1U) << log.all();
}

}  // namespace
}  // namespace magcal::web::test
