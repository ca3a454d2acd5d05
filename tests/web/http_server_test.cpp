// The HTTP layer over real sockets: routes, status codes, JSON errors, auth, the page, /events.
#include <filesystem>
#include <fstream>
#include <sstream>

#include "web_test_support.hpp"

namespace magcal::web::test {
namespace {

const std::string kToken = "s3cret-token-0123456789";
const std::string kAuth = "Authorization: Bearer " + kToken;

void expect_json_error(const HttpReply& reply, int status, const std::string& code) {
  EXPECT_EQ(reply.status, status) << reply.head << reply.body;
  EXPECT_EQ(reply.header("Content-Type"), "application/json") << reply.head;
  const auto body = reply.json();
  ASSERT_TRUE(body.is_object()) << reply.body;
  ASSERT_TRUE(body.contains("error")) << reply.body;
  EXPECT_EQ(body["error"]["code"], code) << reply.body;
  EXPECT_TRUE(body["error"]["message"].is_string());
  EXPECT_FALSE(body["error"]["message"].get<std::string>().empty());
}

// The headers of every reply, whoever writes it: the JSON is not to be sniffed into a page,
// stored by a cache or followed by the page's address.
void expect_security_headers(const HttpReply& reply) {
  EXPECT_EQ(reply.header("X-Content-Type-Options"), "nosniff") << reply.head;
  EXPECT_EQ(reply.header("Cache-Control"), "no-store") << reply.head;
  EXPECT_EQ(reply.header("Referrer-Policy"), "no-referrer") << reply.head;
}

class HttpServerTest : public ::testing::Test {
 protected:
  RecordingService service;
};

TEST_F(HttpServerTest, HealthAnswersWithoutTheToken) {
  ServerOptions options;
  options.token = kToken;
  RunningServer server(service, options);
  const auto reply = http(server.port(), "GET", "/health");
  EXPECT_EQ(reply.status, 200);
  EXPECT_EQ(reply.json(), nlohmann::json({{"ok", true}}));
}

TEST_F(HttpServerTest, EveryApiRouteNeedsTheToken) {
  ServerOptions options;
  options.token = kToken;
  RunningServer server(service, options);
  const std::vector<std::pair<std::string, std::string>> routes = {
      {"POST", "/start"},   {"POST", "/stop"},       {"POST", "/fit"},
      {"GET", "/result"},   {"GET", "/status"},      {"GET", "/samples"},
      {"GET", "/sessions"}, {"GET", "/sessions/s1"}, {"GET", "/sessions/s1/result"},
      {"GET", "/metrics"},  {"GET", "/events"},      {"GET", "/no/such/path"}};
  for (const auto& [method, path] : routes) {
    SCOPED_TRACE(method + " " + path);
    const auto missing = http(server.port(), method, path);
    expect_json_error(missing, 401, "UNAUTHORIZED");
    EXPECT_EQ(missing.header("WWW-Authenticate").rfind("Bearer", 0), 0U);
    const auto wrong = http(server.port(), method, path, {}, {"Authorization: Bearer nope"});
    expect_json_error(wrong, 401, "UNAUTHORIZED");
    EXPECT_NE(wrong.header("WWW-Authenticate").find("invalid_token"), std::string::npos);
  }
  EXPECT_TRUE(service.calls().empty()) << "the service was called without a valid token";
  EXPECT_EQ(http(server.port(), "GET", "/status", {}, {kAuth}).status, 200);
  EXPECT_EQ(service.count("status"), 1U);
}

TEST_F(HttpServerTest, TokenVariantsAreRefused) {
  ServerOptions options;
  options.token = kToken;
  RunningServer server(service, options);
  const std::vector<std::string> refused = {
      "Authorization: Bearer " + kToken.substr(0, kToken.size() - 1),  // prefix
      "Authorization: Bearer " + kToken + "x",                         // longer
      "Authorization: Bearer " + std::string(kToken.size(), 'a'),      // same length
      "Authorization: Basic " + kToken,                                // other scheme
      "Authorization: Bearer",                                         // empty
      "Authorization: " + kToken,                                      // no scheme
  };
  for (const auto& header : refused) {
    SCOPED_TRACE(header);
    expect_json_error(http(server.port(), "GET", "/status", {}, {header}), 401, "UNAUTHORIZED");
  }
  EXPECT_EQ(http(server.port(), "GET", "/status", {}, {"Authorization: bearer " + kToken}).status,
            200);
}

// A wrong scheme is not a wrong token: the message names the scheme and the one wanted.
TEST_F(HttpServerTest, AnotherAuthorizationSchemeIsNamedNotCalledAWrongToken) {
  ServerOptions options;
  options.token = kToken;
  RunningServer server(service, options);
  const HttpReply basic =
      http(server.port(), "GET", "/status", {}, {"Authorization: Basic dXNlcjpwYXNz"});
  expect_json_error(basic, 401, "UNAUTHORIZED");
  EXPECT_EQ(basic.json()["error"]["message"],
            "Authorization scheme 'Basic' is not Bearer: this server needs Authorization: Bearer "
            "<token>");
  const HttpReply wrong =
      http(server.port(), "GET", "/status", {}, {"Authorization: Bearer not-the-token"});
  EXPECT_EQ(wrong.json()["error"]["message"], "wrong bearer token");
  EXPECT_EQ(service.count("status"), 0U);
}

TEST(BearerToken, ComparesWholeTokens) {
  EXPECT_TRUE(bearer_token_matches("Bearer abc", "abc"));
  EXPECT_TRUE(bearer_token_matches("BEARER abc", "abc"));
  EXPECT_TRUE(bearer_token_matches("Bearer  abc ", "abc"));
  EXPECT_FALSE(bearer_token_matches("Bearer abd", "abc"));
  EXPECT_FALSE(bearer_token_matches("Bearer ab", "abc"));
  EXPECT_FALSE(bearer_token_matches("Bearer abcd", "abc"));
  EXPECT_FALSE(bearer_token_matches("Bearer ", "abc"));
  EXPECT_FALSE(bearer_token_matches("Token abc", "abc"));
  EXPECT_FALSE(bearer_token_matches("Bearer ", ""));
  const std::string with_nul("Bearer ab\0", 10);
  EXPECT_FALSE(bearer_token_matches(with_nul, "abc"));
}

// The program says how it takes a token; the refusal passes that on word for word.
TEST(ServerConfig, TheRefusalWithoutATokenNamesTheProgramsWaysToGiveOne) {
  RecordingService service;
  ServerOptions options;
  options.host = "0.0.0.0";
  options.token_ways = "--way-one or --way-two (a credential)";
  try {
    HttpServer server(service, options);
    ADD_FAILURE() << "accepted 0.0.0.0 without a token";
  } catch (const std::invalid_argument& e) {
    EXPECT_EQ(std::string(e.what()),
              "refusing to listen on '0.0.0.0' without a token: a listener beyond loopback needs "
              "a bearer token; give one with --way-one or --way-two (a credential)");
  }
  options.token_ways.clear();
  try {
    HttpServer server(service, options);
    ADD_FAILURE() << "accepted 0.0.0.0 without a token";
  } catch (const std::invalid_argument& e) {
    EXPECT_EQ(std::string(e.what()),
              "refusing to listen on '0.0.0.0' without a token: a listener beyond loopback needs "
              "a bearer token");
  }
}

TEST(ServerConfig, RefusesNonLoopbackWithoutToken) {
  RecordingService service;
  for (const std::string host : {"0.0.0.0", "::", "192.168.1.20", "rig.example"}) {
    ServerOptions options;
    options.host = host;
    try {
      HttpServer server(service, options);
      ADD_FAILURE() << "accepted " << host << " without a token";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("token"), std::string::npos) << e.what();
    }
    options.token = "t";
    EXPECT_NO_THROW(HttpServer(service, options)) << host;
  }
  for (const std::string host : {"127.0.0.1", "127.1.2.3", "::1", "localhost"}) {
    ServerOptions options;
    options.host = host;
    EXPECT_NO_THROW(HttpServer(service, options)) << host;
    EXPECT_TRUE(is_loopback_host(host)) << host;
  }
  // Host names are case-insensitive.
  EXPECT_TRUE(is_loopback_host("LOCALHOST"));
  EXPECT_TRUE(is_loopback_host("LocalHost"));
  EXPECT_FALSE(is_loopback_host("128.0.0.1"));
  EXPECT_FALSE(is_loopback_host("::2"));
  ServerOptions empty_token;
  empty_token.token = "";
  EXPECT_THROW(HttpServer(service, empty_token), std::invalid_argument);
}

TEST_F(HttpServerTest, RoutesReachTheServiceWithTheirArguments) {
  RunningServer server(service, {});
  const int port = server.port();

  auto started = http(port, "POST", "/start", R"({"label":"rig 3","max_samples":500})");
  EXPECT_EQ(started.status, 201);
  EXPECT_EQ(started.json()["state"], "collecting");
  expect_json_error(http(port, "POST", "/start"), 409, "COLLECTING");  // pass-through
  EXPECT_EQ(http(port, "POST", "/stop").status, 200);
  expect_json_error(http(port, "POST", "/stop"), 409, "NOT_COLLECTING");
  expect_json_error(http(port, "POST", "/fit", R"({"model":"full"})"), 422, "UNFITTABLE");

  const auto result = http(port, "GET", "/result");
  EXPECT_EQ(result.status, 200);
  EXPECT_EQ(result.json()["verdict"], "good");
  const auto exported = http(port, "GET", "/result?format=c");
  EXPECT_EQ(exported.status, 200);
  EXPECT_EQ(exported.header("Content-Type"), "text/x-c; charset=utf-8");
  EXPECT_EQ(exported.body, "/* C export */\n");

  const auto samples = http(port, "GET", "/samples");
  EXPECT_EQ(samples.header("Content-Type"), "text/csv; charset=utf-8");
  EXPECT_EQ(samples.body, "x,y,z\n1,2,3\n");
  EXPECT_EQ(http(port, "GET", "/sessions").json()["sessions"], nlohmann::json::array());
  EXPECT_EQ(http(port, "GET", "/sessions/s1").json()["id"], "s1");
  expect_json_error(http(port, "GET", "/sessions/s9"), 404, "NO_SESSION");
  expect_json_error(http(port, "GET", "/sessions/s1/result?format=px4"), 404, "NO_RESULT");
  const auto older = http(port, "GET", "/sessions/s1/samples");
  EXPECT_EQ(older.header("Content-Type"), "text/csv; charset=utf-8");
  EXPECT_EQ(older.body, "x,y,z\n4,5,6\n");
  const auto status = http(port, "GET", "/status");
  EXPECT_EQ(status.status, 200);
  EXPECT_EQ(status.json()["state"], "idle");

  const auto calls = service.calls();
  ASSERT_GE(calls.size(), 14U);
  EXPECT_EQ(calls[0].name, "start");
  EXPECT_EQ(calls[0].body, nlohmann::json({{"label", "rig 3"}, {"max_samples", 500}}));
  EXPECT_TRUE(calls[1].body.is_null()) << "an empty body must arrive as null";
  EXPECT_EQ(calls[4].name, "fit");
  EXPECT_EQ(calls[4].body, nlohmann::json({{"model", "full"}}));
  EXPECT_EQ(calls[5].name, "result");
  EXPECT_FALSE(calls[5].format.has_value());
  EXPECT_EQ(calls[6].format, std::optional<std::string>("c"));
  EXPECT_EQ(calls[9].name, "session");
  EXPECT_EQ(calls[9].argument, "s1");
  EXPECT_EQ(calls[11].name, "session_result");
  EXPECT_EQ(calls[11].argument, "s1");
  EXPECT_EQ(calls[11].format, std::optional<std::string>("px4"));
  EXPECT_EQ(calls[12].name, "session_samples");
  EXPECT_EQ(calls[12].argument, "s1");
}

TEST_F(HttpServerTest, BadBodiesAreRefusedBeforeTheService) {
  RunningServer server(service, {});
  const int port = server.port();
  expect_json_error(http(port, "POST", "/start", "{\"label\": "), 400, "BAD_JSON");
  expect_json_error(http(port, "POST", "/fit", "not json"), 400, "BAD_JSON");
  // A key given twice: nlohmann alone would keep the last value without a word.
  const HttpReply twice =
      http(port, "POST", "/fit", R"({"acceptance":{"coverage_min":0.99,"coverage_min":0.1}})");
  expect_json_error(twice, 400, "BAD_JSON");
  EXPECT_NE(twice.body.find("'coverage_min' twice"), std::string::npos) << twice.body;
  expect_json_error(http(port, "POST", "/fit", R"({"model":"full","model":"offset"})"), 400,
                    "BAD_JSON");
  expect_json_error(http(port, "POST", "/start", "[1,2,3]"), 400, "BAD_BODY");
  expect_json_error(http(port, "POST", "/start", "\"label\""), 400, "BAD_BODY");
  expect_json_error(http(port, "POST", "/start", std::string(1000, '[') + std::string(1000, ']')),
                    400, "BAD_JSON");
  expect_json_error(http(port, "POST", "/start", "{}", {"Content-Encoding: gzip"}), 415,
                    "UNSUPPORTED_MEDIA_TYPE");
  expect_json_error(http(port, "GET", "/status", "{}"), 400, "BAD_REQUEST");
  EXPECT_EQ(service.count("start") + service.count("fit") + service.count("status"), 0U);
  // A body in a string that looks nested is fine.
  EXPECT_EQ(
      http(port, "POST", "/start", R"({"label":"[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[["})").status,
      201);
  // The same key in two objects, or a key's name as a value, is not a repeat.
  const std::string nested =
      R"({"acceptance":{"model":"x"},"model":"full","prior":{"acceptance":{}}})";
  EXPECT_NE(http(port, "POST", "/fit", nested).status, 400);
  ASSERT_EQ(service.count("fit"), 1U);
  EXPECT_EQ(service.calls().back().body, nlohmann::json::parse(nested));
}

TEST_F(HttpServerTest, UnknownPathIs404AndWrongMethodIs405WithAllow) {
  RunningServer server(service, {});
  const int port = server.port();
  expect_json_error(http(port, "GET", "/nope"), 404, "NOT_FOUND");
  expect_json_error(http(port, "GET", "/sessions/"), 404, "NOT_FOUND");
  expect_json_error(http(port, "GET", "/sessions/a%2Fb"), 404, "NOT_FOUND");
  expect_json_error(http(port, "GET", "/static/../../etc/passwd"), 404, "NOT_FOUND");
  const std::vector<std::tuple<std::string, std::string, std::string>> wrong = {
      {"GET", "/start", "POST"},  {"PUT", "/stop", "POST"},   {"DELETE", "/fit", "POST"},
      {"POST", "/status", "GET"}, {"POST", "/result", "GET"}, {"PATCH", "/sessions", "GET"},
      {"POST", "/health", "GET"}, {"POST", "/", "GET"},       {"HEAD", "/status", "GET"}};
  for (const auto& [method, path, allow] : wrong) {
    SCOPED_TRACE(method + " " + path);
    RawConnection conn(port);
    conn.send(request_text(method, path));
    const auto reply = conn.read_reply();
    EXPECT_EQ(reply.status, 405);
    EXPECT_EQ(reply.header("Allow"), allow);
    if (method != "HEAD") {
      expect_json_error(reply, 405, "METHOD_NOT_ALLOWED");
    } else {
      EXPECT_EQ(reply.header("Accept-Ranges"), "none") << "Range is never honoured";
    }
  }
  EXPECT_EQ(service.calls().size(), 0U);
}

TEST_F(HttpServerTest, EveryReplyCarriesTheSecurityHeaders) {
  RunningServer server(service, {});
  for (const std::string path : {"/status", "/nope", "/health", "/"}) {
    SCOPED_TRACE(path);
    expect_security_headers(http(server.port(), "GET", path));
  }
  RawConnection too_large(server.port());
  too_large.send("POST /start HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 10000000\r\n\r\n");
  const auto refused = too_large.read_reply();
  EXPECT_EQ(refused.status, 413) << refused.head;
  expect_security_headers(refused);
  // A reply the connection layer writes itself, before httplib has the request.
  RawConnection bare_lf(server.port());
  bare_lf.send("GET /status HTTP/1.1\nHost: 127.0.0.1\n\n");
  const auto direct = bare_lf.read_reply();
  EXPECT_EQ(direct.status, 400) << direct.head;
  expect_security_headers(direct);
}

// Browsers offer "gzip, deflate, br"; httplib 0.11.4 would answer with brotli at quality 11,
// seconds of CPU for one big /samples. Every reply must go out as it is, byte for byte.
TEST_F(HttpServerTest, NothingIsCompressedWhateverTheClientAccepts) {
  RunningServer server(service, {});
  service.set_samples_bytes(256 * 1024);
  const auto plain = http(server.port(), "GET", "/samples");
  ASSERT_EQ(plain.status, 200);
  ASSERT_GE(plain.body.size(), 256U * 1024);
  for (const std::string accepted : {"gzip, deflate, br", "br", "gzip", "*"}) {
    for (const std::string path : {"/samples", "/status", "/", "/metrics", "/nope"}) {
      const auto reply = http(server.port(), "GET", path, {}, {"Accept-Encoding: " + accepted});
      EXPECT_FALSE(reply.has("Content-Encoding")) << path << " with " << accepted << ":\n"
                                                  << reply.head;
      if (path == "/samples") {
        EXPECT_EQ(reply.body, plain.body) << accepted;
      }
    }
  }
}

// httplib 0.11.4 parses Range before any hook of ours runs: it sliced a reply to the range
// asked for and answered a malformed one 416 before the token was checked. Every reply is whole.
TEST_F(HttpServerTest, RangeIsIgnoredOnEveryRouteWhetherValidOrMalformed) {
  RunningServer server(service, {});
  service.set_samples_bytes(64 * 1024);
  const auto health = http(server.port(), "GET", "/health");
  const auto samples = http(server.port(), "GET", "/samples");
  ASSERT_EQ(samples.status, 200);
  for (const std::string range : {"bytes=0-10", "bytes=0-1,5-6", "bytes=-3", "bytes=999999-",
                                  "bytes=abc", "pages=1-2", "bytes=10-2"}) {
    for (const std::string path : {"/health", "/status", "/samples", "/nope"}) {
      SCOPED_TRACE(path + " with Range: " + range);
      const auto reply = http(server.port(), "GET", path, {}, {"Range: " + range});
      EXPECT_EQ(reply.status, path == "/nope" ? 404 : 200) << reply.head;
      EXPECT_FALSE(reply.has("Content-Range")) << reply.head;
      if (path == "/status") {
        const auto status = reply.json();
        EXPECT_TRUE(status.is_object() && status.value("state", "") == "idle") << reply.body;
      } else if (path != "/nope") {
        EXPECT_EQ(reply.body, path == "/health" ? health.body : samples.body);
      }
    }
  }
  // With a token, a malformed Range is answered as any request without one: 401, not 416.
  ServerOptions options;
  options.token = kToken;
  RunningServer guarded(service, options);
  expect_json_error(http(guarded.port(), "GET", "/status", {}, {"Range: bytes=abc"}), 401,
                    "UNAUTHORIZED");
  const auto authorized = http(guarded.port(), "GET", "/status", {}, {kAuth, "Range: bytes=abc"});
  EXPECT_EQ(authorized.status, 200) << authorized.head;
}

TEST_F(HttpServerTest, ForeignOriginAndHostAreRefused) {
  RunningServer server(service, {});
  const int port = server.port();
  const std::string own = "Origin: http://127.0.0.1:" + std::to_string(port);
  RawConnection same(port);
  same.send("POST /start HTTP/1.1\r\nHost: 127.0.0.1:" + std::to_string(port) + "\r\n" + own +
            "\r\nContent-Length: 0\r\nConnection: close\r\n\r\n");
  EXPECT_EQ(same.read_reply().status, 201);
  RawConnection cross(port);
  cross.send("POST /stop HTTP/1.1\r\nHost: 127.0.0.1:" + std::to_string(port) +
             "\r\nOrigin: http://evil.example\r\nContent-Length: 0\r\nConnection: close\r\n\r\n");
  expect_json_error(cross.read_reply(), 403, "FORBIDDEN");
  // DNS rebinding: a foreign name resolving to 127.0.0.1 (only checked without a token).
  RawConnection rebound(port);
  rebound.send("GET /status HTTP/1.1\r\nHost: evil.example:" + std::to_string(port) +
               "\r\nConnection: close\r\n\r\n");
  expect_json_error(rebound.read_reply(), 403, "FORBIDDEN");
  EXPECT_EQ(service.count("stop") + service.count("status"), 0U);
}

TEST_F(HttpServerTest, AHostNameInCapitalsIsStillThisServer) {
  RunningServer server(service, {});
  for (const std::string& host :
       {std::string("LOCALHOST"), "LocalHost:" + std::to_string(server.port())}) {
    SCOPED_TRACE(host);
    RawConnection conn(server.port());
    conn.send("GET /status HTTP/1.1\r\nHost: " + host + "\r\nOrigin: http://" + host +
              "\r\nConnection: close\r\n\r\n");
    const HttpReply reply = conn.read_reply();
    EXPECT_EQ(reply.status, 200) << reply.body;
  }
  EXPECT_EQ(service.count("status"), 2U);
}

std::string read_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream out;
  out << in.rdbuf();
  return out.str();
}

TEST_F(HttpServerTest, PageAndAssetsAreServedFromTheBuildWithPolicy) {
  ServerOptions options;
  options.token = kToken;  // the page loads without it (it holds no data), to ask for it
  RunningServer server(service, options);
  const std::filesystem::path dir = MAGCAL_WEB_STATIC_DIR;
  const std::map<std::string, std::string> types = {{".html", "text/html; charset=utf-8"},
                                                    {".js", "text/javascript; charset=utf-8"},
                                                    {".css", "text/css; charset=utf-8"},
                                                    {".svg", "image/svg+xml"},
                                                    {".png", "image/png"}};
  std::size_t served = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    const std::string name = entry.path().filename().string();
    if (!entry.is_regular_file() || name.front() == '.') continue;
    SCOPED_TRACE(name);
    const auto reply = http(server.port(), "GET", "/static/" + name);
    EXPECT_EQ(reply.status, 200);
    EXPECT_EQ(reply.body, read_file(entry.path())) << "embedded bytes differ from the file";
    const auto type = types.find(entry.path().extension().string());
    if (type != types.end()) {
      EXPECT_EQ(reply.header("Content-Type"), type->second);
    }
    EXPECT_NE(reply.header("Content-Security-Policy").find("default-src 'self'"),
              std::string::npos);
    EXPECT_EQ(reply.header("X-Content-Type-Options"), "nosniff");
    ++served;
  }
  const auto page = http(server.port(), "GET", "/");
  if (std::filesystem::exists(dir / "index.html")) {
    EXPECT_EQ(page.status, 200);
    EXPECT_EQ(page.header("Content-Type"), "text/html; charset=utf-8");
    EXPECT_EQ(page.body, read_file(dir / "index.html"));
    const std::string policy = page.header("Content-Security-Policy");
    EXPECT_NE(policy.find("default-src 'self'"), std::string::npos) << policy;
    EXPECT_EQ(policy.find("http"), std::string::npos) << "no outside origin allowed: " << policy;
    EXPECT_EQ(page.header("X-Frame-Options"), "DENY");
    EXPECT_GE(served, 1U);
  } else {
    expect_json_error(page, 404, "NOT_FOUND");
  }
  expect_json_error(http(server.port(), "GET", "/static/no-such-file.js"), 404, "NOT_FOUND");
  EXPECT_TRUE(service.calls().empty());
}

TEST_F(HttpServerTest, ExceptionBecomesGeneric500WithoutItsText) {
  RunningServer server(service, {});
  const std::string secret = "open /var/lib/magcal/secret-state.json: Permission denied";
  service.throw_from_now(secret);
  for (const auto& [method, path] : std::vector<std::pair<std::string, std::string>>{
           {"GET", "/status"}, {"POST", "/start"}, {"GET", "/result?format=c"}}) {
    SCOPED_TRACE(path);
    RawConnection conn(server.port());
    conn.send(request_text(method, path));
    const auto reply = conn.read_reply();
    expect_json_error(reply, 500, "INTERNAL");
    expect_security_headers(reply);
    EXPECT_EQ(reply.head.find("secret"), std::string::npos) << reply.head;
    EXPECT_EQ(reply.head.find("Permission"), std::string::npos) << reply.head;
    EXPECT_FALSE(reply.has("EXCEPTION_WHAT")) << reply.head;
    EXPECT_EQ(reply.body.find("secret"), std::string::npos) << reply.body;
  }
  // The server keeps serving.
  EXPECT_EQ(http(server.port(), "GET", "/health").status, 200);
}

TEST_F(HttpServerTest, AccessLogIsOneLinePerRequestWhateverThePath) {
  ServerOptions options;
  options.access_log = true;
  RunningServer server(service, options);
  ::testing::internal::CaptureStderr();
  http(server.port(), "GET", "/status");
  http(server.port(), "GET", "/x%0A%3C0%3Eforged%20emergency");
  service.throw_from_now("boom\n<0>forged too");
  http(server.port(), "GET", "/status");
  server.stop();  // a request is logged just after its reply: join the workers first
  const std::string log = ::testing::internal::GetCapturedStderr();
  EXPECT_NE(log.find("<7>magcal-web: 127.0.0.1 GET /status 200\n"), std::string::npos) << log;
  EXPECT_NE(log.find(" 404\n"), std::string::npos) << log;
  EXPECT_NE(log.find("<7>magcal-web: 127.0.0.1 GET /status 500\n"), std::string::npos) << log;
  std::istringstream lines(log);
  std::string line;
  while (std::getline(lines, line)) {
    EXPECT_TRUE(line.rfind("<7>magcal-web: ", 0) == 0 || line.rfind("<3>magcal-web: ", 0) == 0)
        << "forged log line: " << line;
  }
}

TEST_F(HttpServerTest, WithALogSinkEveryLineGoesThereWithItsPriorityAndNoneToStderr) {
  // The daemon passes its logger, so --log-level decides what of these is written.
  std::mutex mutex;
  std::vector<std::pair<int, std::string>> lines;
  ServerOptions options;
  options.access_log = true;
  options.log = [&](int priority, const std::string& line) {
    std::lock_guard lock(mutex);
    lines.emplace_back(priority, line);
  };
  RunningServer server(service, options);
  ::testing::internal::CaptureStderr();
  http(server.port(), "GET", "/status");
  service.throw_from_now("boom");
  http(server.port(), "GET", "/status");
  server.stop();  // a request is logged just after its reply: join the workers first
  EXPECT_EQ(::testing::internal::GetCapturedStderr(), "");
  std::lock_guard lock(mutex);
  const auto has = [&](int priority, const std::string& line) {
    return std::find(lines.begin(), lines.end(), std::make_pair(priority, line)) != lines.end();
  };
  EXPECT_TRUE(has(7, "127.0.0.1 GET /status 200"));
  EXPECT_TRUE(has(3, "GET /status failed: boom"));
  EXPECT_TRUE(has(7, "127.0.0.1 GET /status 500"));
}

TEST_F(HttpServerTest, MetricsAddHttpCountersToTheService) {
  RunningServer server(service, {});
  http(server.port(), "GET", "/nope");
  http(server.port(), "GET", "/status");
  // A reply is counted just after it is written, so the client may be a moment ahead.
  HttpReply reply;
  for (int attempt = 0; attempt < 50; ++attempt) {
    reply = http(server.port(), "GET", "/metrics");
    if (reply.body.find("magcal_http_requests_total{code=\"404\"} 1\n") != std::string::npos &&
        reply.body.find("magcal_http_requests_total{code=\"200\"} ") != std::string::npos) {
      break;
    }
    std::this_thread::sleep_for(20ms);
  }
  EXPECT_EQ(reply.status, 200);
  EXPECT_EQ(reply.header("Content-Type").rfind("text/plain", 0), 0U);
  EXPECT_NE(reply.body.find("magcal_samples_total 42\n"), std::string::npos) << reply.body;
  EXPECT_NE(reply.body.find("magcal_http_requests_total{code=\"404\"} 1\n"), std::string::npos)
      << reply.body;
  // /status, and the /metrics replies before this one.
  EXPECT_NE(reply.body.find("magcal_http_requests_total{code=\"200\"} "), std::string::npos)
      << reply.body;
  EXPECT_NE(reply.body.find("magcal_http_connections_open "), std::string::npos);
}

TEST_F(HttpServerTest, KeepAliveAndPipelinedRequests) {
  RunningServer server(service, {});
  RawConnection conn(server.port());
  conn.send(request_text("GET", "/health", {}, {}, true));
  const auto health = conn.read_reply();
  EXPECT_EQ(health.status, 200);
  EXPECT_EQ(health.header("Keep-Alive"), "timeout=5, max=100");
  conn.send(request_text("GET", "/status", {}, {}, true) +
            request_text("POST", "/start", "{}", {}, true));
  const auto first = conn.read_reply();
  const auto second = conn.read_reply();
  EXPECT_EQ(first.status, 200);
  EXPECT_EQ(second.status, 201);
  EXPECT_EQ(service.count("status"), 1U);
  EXPECT_EQ(service.count("start"), 1U);
}

TEST_F(HttpServerTest, EventsStreamStatusAndEndOnStop) {
  ServerOptions options;
  options.events_interval = 50ms;
  auto server = std::make_unique<RunningServer>(service, options);
  RawConnection conn(server->port());
  conn.send("GET /events HTTP/1.1\r\nHost: 127.0.0.1\r\nAccept-Encoding: gzip\r\n\r\n");
  // Wait for the head and three events.
  const auto count_events = [](const std::string& b) {
    std::size_t n = 0;
    for (auto pos = b.find("event: status\ndata: "); pos != std::string::npos;
         pos = b.find("event: status\ndata: ", pos + 1)) {
      ++n;
    }
    return n;
  };
  ASSERT_TRUE(conn.read_until([&](const std::string& b) { return count_events(b) >= 3; }, 5000ms))
      << conn.buffer();
  const std::string received = conn.buffer();
  EXPECT_EQ(received.rfind("HTTP/1.1 200", 0), 0U) << received;
  EXPECT_NE(lower(received).find("content-type: text/event-stream"), std::string::npos);
  EXPECT_EQ(lower(received).find("content-encoding"), std::string::npos) << "must not be buffered";
  // Each event's data is the status JSON on one line.
  const auto data_at = received.find("data: ");
  const auto line_end = received.find('\n', data_at);
  const auto status = nlohmann::json::parse(received.substr(data_at + 6, line_end - data_at - 6));
  EXPECT_EQ(status["state"], "idle");
  EXPECT_EQ(status["note"], "line1\nline2");
  // stop() ends the open stream and returns.
  const double stop_ms = server->stop();
  EXPECT_TRUE(conn.closed_by_server(2000ms));
  EXPECT_NE(conn.buffer().find("0\r\n\r\n"), std::string::npos) << "stream not ended cleanly";
  std::printf("[ measured ] stop() with an open /events stream took %.1f ms\n", stop_ms);
  EXPECT_LT(stop_ms, 5000.0);
}

TEST_F(HttpServerTest, EventStreamsAreCappedSoStatusStaysAnswerable) {
  ServerOptions options;
  options.worker_threads = 4;  // at most 2 streams
  RunningServer server(service, options);
  std::vector<std::unique_ptr<RawConnection>> streams;
  for (int i = 0; i < 2; ++i) {
    streams.push_back(std::make_unique<RawConnection>(server.port()));
    streams.back()->send("GET /events HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n");
    ASSERT_TRUE(streams.back()->read_until(
        [](const std::string& b) { return b.find("event: status") != std::string::npos; }, 5000ms));
  }
  const auto refused = http(server.port(), "GET", "/events");
  expect_json_error(refused, 503, "TOO_MANY_STREAMS");
  EXPECT_EQ(http(server.port(), "GET", "/status").status, 200);
  // A closed stream frees its place.
  streams.pop_back();
  bool reopened = false;
  for (int attempt = 0; attempt < 50 && !reopened; ++attempt) {
    RawConnection again(server.port());
    again.send("GET /events HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n");
    again.read_until([](const std::string& b) { return b.find("\r\n\r\n") != std::string::npos; },
                     2000ms);
    reopened = again.buffer().rfind("HTTP/1.1 200", 0) == 0;
    if (!reopened) std::this_thread::sleep_for(100ms);
  }
  EXPECT_TRUE(reopened);
}

TEST_F(HttpServerTest, HundredConcurrentCallsKeepTheStateConsistent) {
  ServerOptions options;
  options.worker_threads = 8;
  RunningServer server(service, options);
  std::atomic<int> started{0}, stopped{0}, conflicts{0}, failures{0}, statuses{0};
  std::vector<std::thread> clients;
  for (int i = 0; i < 100; ++i) {
    clients.emplace_back([&, i] {
      const std::string path = i % 3 == 0 ? "/start" : i % 3 == 1 ? "/stop" : "/status";
      const auto reply = http(server.port(), i % 3 == 2 ? "GET" : "POST", path);
      if (reply.status == 201) {
        ++started;
      } else if (reply.status == 200 && path == "/stop") {
        ++stopped;
      } else if (reply.status == 409) {
        ++conflicts;
      } else if (reply.status == 200 && path == "/status") {
        ++statuses;
      } else {
        ++failures;
      }
    });
  }
  for (auto& t : clients) t.join();
  EXPECT_EQ(failures.load(), 0);
  EXPECT_EQ(started + stopped + conflicts + statuses, 100);
  EXPECT_EQ(statuses.load(), 33);
  // Exactly one call reached the service per request, and starts and stops alternate.
  EXPECT_EQ(service.count("start") + service.count("stop") + service.count("status"), 100U);
  EXPECT_EQ(started - stopped, service.collecting() ? 1 : 0);
}

}  // namespace
}  // namespace magcal::web::test
