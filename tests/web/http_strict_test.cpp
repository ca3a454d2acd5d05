// Requests a lenient parser would let through: a malformed request followed by a smuggled one,
// Host headers that name another server, cross-site fetches without an Origin. Each is answered
// and, where the request's framing is in doubt, the connection is closed.
#include "web_test_support.hpp"

namespace magcal::web::test {
namespace {

class HttpStrictTest : public ::testing::Test {
 protected:
  RecordingService service;
};

// A complete POST /start after the malformed line: if the server read on, it would start a session.
const std::string kSmuggled =
    "POST /start HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 0\r\n\r\n";

TEST_F(HttpStrictTest, AMalformedRequestIsAnsweredAndItsConnectionClosed) {
  RunningServer server(service, {});
  for (const std::string probe : {
           "GET /a b HTTP/1.1\r\n",       // a space in the target
           "get /status HTTP/1.1\r\n",    // methods are case-sensitive
           "GET /status HTTP/1.2\r\n",    // no such version
           "GET /status\r\n",             // no version at all
           "GET /status HTTP/1.1 x\r\n",  // trailing garbage
       }) {
    SCOPED_TRACE(probe);
    RawConnection conn(server.port());
    conn.send(probe + kSmuggled);
    const HttpReply reply = conn.read_reply();
    EXPECT_EQ(reply.status, 400) << reply.head;
    EXPECT_EQ(lower(reply.header("Connection")), "close");
    EXPECT_TRUE(conn.closed_by_server(5000ms)) << "the connection stayed open";
    EXPECT_EQ(conn.buffer().find("HTTP/1.1 201"), std::string::npos) << conn.buffer();
  }
  EXPECT_EQ(service.count("start"), 0U) << "a smuggled request started a session";
}

// Header lines httplib 0.11.4 would skip without a word: a proxy that reads them otherwise (an
// unfolded "Transfer-Encoding: chunked") would frame the body differently from us.
TEST_F(HttpStrictTest, AHeaderLineHttplibWouldSkipIsRefused) {
  RunningServer server(service, {});
  for (const std::string lines : {
           "BadLine\r\n",                         // no colon
           "X-A: 1\r\n folded\r\n",               // obs-fold with a space
           "X-A: 1\r\n\tfolded\r\n",              // obs-fold with a tab
           "Transfer-Encoding:\r\n chunked\r\n",  // what a proxy would unfold
       }) {
    SCOPED_TRACE(lines);
    RawConnection conn(server.port());
    conn.send("POST /start HTTP/1.1\r\nHost: 127.0.0.1\r\n" + lines + "Content-Length: 0\r\n\r\n" +
              kSmuggled);
    const HttpReply reply = conn.read_reply();
    EXPECT_EQ(reply.status, 400) << reply.head << reply.body;
    EXPECT_EQ(reply.json()["error"]["code"], "BAD_REQUEST");
    EXPECT_EQ(lower(reply.header("Connection")), "close");
    EXPECT_TRUE(conn.closed_by_server(5000ms));
  }
  EXPECT_EQ(service.count("start"), 0U) << "a request with a skipped line started a session";
}

// A head written with lone LFs is refused at once, not left to wait for a CRLF CRLF until the
// header timeout: httplib would skip every such line.
TEST_F(HttpStrictTest, AHeadWithLoneLineFeedsIsRefusedAtOnce) {
  ServerOptions options;
  options.read_timeout = std::chrono::hours(1);  // a 408 would never come in the test's time
  RunningServer server(service, options);
  for (const std::string head : {
           "GET /status HTTP/1.1\nHost: 127.0.0.1\n\n",
           "GET /status HTTP/1.1\r\nHost: 127.0.0.1\n\r\n",
       }) {
    SCOPED_TRACE(head);
    RawConnection conn(server.port());
    conn.send(head);
    const HttpReply reply = conn.read_reply();
    EXPECT_EQ(reply.status, 400) << reply.head << reply.body;
    EXPECT_EQ(reply.json()["error"]["code"], "BAD_REQUEST");
    EXPECT_TRUE(conn.closed_by_server(5000ms));
  }
  EXPECT_EQ(service.count("status"), 0U);
  RawConnection ok(server.port());
  ok.send("GET /status HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n");
  EXPECT_EQ(ok.read_reply().status, 200);
}

TEST_F(HttpStrictTest, AHostThatIsNotAPlainHostAndPortIsRefused) {
  RunningServer server(service, {});
  for (const std::string host : {
           "Host: 127.0.0.1:1@evil.com",     // userinfo: the name after '@' is the server
           "Host : evil.com",                // space before the colon: another header name
           "Host: 127.0.0.1 evil.com",       // two names
           "Host: 127.0.0.1/evil",           // a path
           "Host: 127.0.0.1:80x",            // not a port
           "Host: 127.0.0.1:",               // empty port
           "Host: 127.0.0.1%40evil.com",     // an escape httplib decodes
           "Host: [::1",                     // unclosed IPv6 literal
           "Host: 127.0.0.1\r\nHost: evil",  // two Host headers
       }) {
    SCOPED_TRACE(host);
    RawConnection conn(server.port());
    conn.send("GET /status HTTP/1.1\r\n" + host + "\r\n\r\n");
    const HttpReply reply = conn.read_reply();
    EXPECT_EQ(reply.status, 400) << reply.head << reply.body;
    EXPECT_EQ(reply.json()["error"]["code"], "BAD_REQUEST");
    EXPECT_TRUE(conn.closed_by_server(5000ms));
  }
  RawConnection none(server.port());
  none.send("GET /status HTTP/1.1\r\nConnection: close\r\n\r\n");
  EXPECT_EQ(none.read_reply().status, 400) << "HTTP/1.1 without Host";
  EXPECT_EQ(service.count("status"), 0U);
  // What a browser or curl sends still works.
  for (const std::string host : {"127.0.0.1", "127.0.0.1:8750", "localhost:8750", "[::1]:8750"}) {
    SCOPED_TRACE(host);
    RawConnection conn(server.port());
    conn.send("GET /status HTTP/1.1\r\nHost: " + host + "\r\nConnection: close\r\n\r\n");
    EXPECT_EQ(conn.read_reply().status, 200);
  }
}

TEST_F(HttpStrictTest, CrossSiteFetchesAndAForeignSchemeAreRefused) {
  RunningServer server(service, {});
  const std::string host = "127.0.0.1:" + std::to_string(server.port());
  // What <img src="http://127.0.0.1:8750/samples"> on another site sends: no Origin at all.
  for (const std::string site : {"cross-site", "same-site"}) {
    SCOPED_TRACE(site);
    RawConnection conn(server.port());
    conn.send("GET /samples HTTP/1.1\r\nHost: " + host + "\r\nSec-Fetch-Site: " + site +
              "\r\nSec-Fetch-Mode: no-cors\r\nConnection: close\r\n\r\n");
    const HttpReply reply = conn.read_reply();
    EXPECT_EQ(reply.status, 403);
    EXPECT_EQ(reply.json()["error"]["code"], "FORBIDDEN");
  }
  // The right host under another scheme is another origin.
  RawConnection https(server.port());
  https.send("POST /start HTTP/1.1\r\nHost: " + host + "\r\nOrigin: https://" + host +
             "\r\nContent-Length: 0\r\nConnection: close\r\n\r\n");
  EXPECT_EQ(https.read_reply().status, 403);
  EXPECT_EQ(service.count("samples") + service.count("start"), 0U);
  // The page itself and a typed URL still get through.
  for (const std::string site : {"same-origin", "none"}) {
    SCOPED_TRACE(site);
    RawConnection conn(server.port());
    conn.send("GET /samples HTTP/1.1\r\nHost: " + host + "\r\nSec-Fetch-Site: " + site +
              "\r\nOrigin: http://" + host + "\r\nConnection: close\r\n\r\n");
    EXPECT_EQ(conn.read_reply().status, 200);
  }
}

// A header sent twice reaches the server as two values; a check of the first alone would let a
// page add its own after a forged one (or a proxy's). Every value must pass.
TEST_F(HttpStrictTest, EveryOriginAndSecFetchSiteValueIsChecked) {
  RunningServer server(service, {});
  const std::string host = "127.0.0.1:" + std::to_string(server.port());
  const std::string own = "http://" + host;
  for (const std::string& headers : std::vector<std::string>{
           "Origin: " + own + "\r\nOrigin: http://evil.example",
           "Origin: http://evil.example\r\nOrigin: " + own,
           "Sec-Fetch-Site: none\r\nSec-Fetch-Site: cross-site",
           "Sec-Fetch-Site: same-origin\r\nSec-Fetch-Site: same-site",
           "Sec-Fetch-Site: cross-site\r\nSec-Fetch-Site: none",
       }) {
    SCOPED_TRACE(headers);
    RawConnection conn(server.port());
    conn.send("POST /start HTTP/1.1\r\nHost: " + host + "\r\n" + headers +
              "\r\nContent-Length: 0\r\nConnection: close\r\n\r\n");
    const HttpReply reply = conn.read_reply();
    EXPECT_EQ(reply.status, 403) << reply.head << reply.body;
    EXPECT_EQ(reply.json()["error"]["code"], "FORBIDDEN");
  }
  EXPECT_EQ(service.count("start"), 0U);
  // Repeats that all say the page's own origin (in any case) still get through.
  RawConnection twice(server.port());
  twice.send("POST /start HTTP/1.1\r\nHost: " + host + "\r\nOrigin: " + own +
             "\r\nOrigin: HTTP://" + host +
             "\r\nSec-Fetch-Site: same-origin\r\nSec-Fetch-Site: none" +
             "\r\nContent-Length: 0\r\nConnection: close\r\n\r\n");
  EXPECT_EQ(twice.read_reply().status, 201);
}

// A query parameter given twice has no one meaning: a 400 before any route sees it, whichever
// the route; each given once is served.
TEST_F(HttpStrictTest, AQueryParameterGivenTwiceIsRefused) {
  RunningServer server(service, {});
  const std::string host = "127.0.0.1:" + std::to_string(server.port());
  for (const std::string target : {"/results?since=1&since=2", "/result?format=c&format=px4",
                                   "/samples?from=0&from=5", "/status?a=1&b=2&a=3"}) {
    SCOPED_TRACE(target);
    RawConnection conn(server.port());
    conn.send("GET " + target + " HTTP/1.1\r\nHost: " + host + "\r\nConnection: close\r\n\r\n");
    const HttpReply reply = conn.read_reply();
    EXPECT_EQ(reply.status, 400) << reply.head << reply.body;
    EXPECT_NE(reply.body.find("given more than once"), std::string::npos) << reply.body;
  }
  RawConnection once(server.port());
  once.send("GET /result?format=px4&driver=qmc5883l HTTP/1.1\r\nHost: " + host +
            "\r\nConnection: close\r\n\r\n");
  EXPECT_EQ(once.read_reply().status, 200);
}

// An Origin header with no value names no origin, so it is not this server's; an empty
// Sec-Fetch-Site is neither "same-origin" nor "none".
TEST_F(HttpStrictTest, AnEmptyOriginOrSecFetchSiteIsRefused) {
  RunningServer server(service, {});
  const std::string host = "127.0.0.1:" + std::to_string(server.port());
  for (const std::string origin :
       {"Origin:", "Origin: ", "Origin:\t", "origin:", "Sec-Fetch-Site:"}) {
    SCOPED_TRACE(origin);
    RawConnection conn(server.port());
    conn.send("POST /start HTTP/1.1\r\nHost: " + host + "\r\n" + origin +
              "\r\nContent-Length: 0\r\nConnection: close\r\n\r\n");
    const HttpReply reply = conn.read_reply();
    EXPECT_EQ(reply.status, 403) << reply.head << reply.body;
    EXPECT_EQ(reply.json()["error"]["code"], "FORBIDDEN");
  }
  EXPECT_EQ(service.count("start"), 0U);
}

// A reply after which the server closes says "Connection: close" and offers no Keep-Alive; one
// after which it keeps the connection says Keep-Alive. Each case is checked against what the
// server then does.
TEST_F(HttpStrictTest, TheConnectionHeadersSayWhetherTheServerCloses) {
  ServerOptions options;
  options.read_timeout = 300ms;  // the body that never comes is answered 408 after this
  RunningServer server(service, options);
  struct Case {
    const char* what;
    std::string request;
    int status;
  };
  const std::vector<Case> closing = {
      {"a body that never arrives",
       "POST /start HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 10\r\n\r\nab", 408},
      {"no Host", "GET /status HTTP/1.1\r\n\r\n", 400},
      {"a malformed Host", "GET /status HTTP/1.1\r\nHost: 127.0.0.1/x\r\n\r\n", 400},
      {"a malformed request line", "GET /a b HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n", 400},
      {"a refused request whose body is left unread",
       "POST /nope HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 2\r\n\r\n{}", 404},
      {"HTTP/1.0 without Keep-Alive", "GET /health HTTP/1.0\r\n\r\n", 200},
      {"close in capitals", "GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: Close\r\n\r\n",
       200},
      {"close among other options",
       "GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: TE, close\r\n\r\n", 200},
  };
  for (const Case& c : closing) {
    SCOPED_TRACE(c.what);
    RawConnection conn(server.port());
    conn.send(c.request);
    const HttpReply reply = conn.read_reply();
    EXPECT_EQ(reply.status, c.status) << reply.head;
    EXPECT_EQ(lower(reply.header("Connection")), "close") << reply.head;
    EXPECT_EQ(reply.headers.count("connection"), 1U) << reply.head;
    EXPECT_FALSE(reply.has("Keep-Alive")) << reply.head;
    EXPECT_TRUE(conn.closed_by_server(5000ms));
  }
  EXPECT_EQ(service.calls().size(), 0U);
  const std::vector<Case> keeping = {
      {"HTTP/1.1", "GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n", 200},
      {"HTTP/1.0 with Keep-Alive", "GET /health HTTP/1.0\r\nConnection: Keep-Alive\r\n\r\n", 200},
      {"HTTP/1.0 with keep-alive in lower case",
       "GET /health HTTP/1.0\r\nConnection: keep-alive\r\n\r\n", 200},
      {"a refused request without a body", "GET /nope HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n", 404},
  };
  for (const Case& c : keeping) {
    SCOPED_TRACE(c.what);
    RawConnection conn(server.port());
    conn.send(c.request);
    const HttpReply reply = conn.read_reply();
    EXPECT_EQ(reply.status, c.status) << reply.head;
    EXPECT_FALSE(reply.has("Connection")) << reply.head;
    EXPECT_EQ(reply.header("Keep-Alive"), "timeout=5, max=100") << reply.head;
    conn.send(c.request);
    EXPECT_EQ(conn.read_reply().status, c.status) << "a second request on the same connection";
  }
}

}  // namespace
}  // namespace magcal::web::test
