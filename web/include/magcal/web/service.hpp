// The HTTP face of magcal. web/ owns HTTP (cpp-httplib): routing, auth, limits, errors, the
// Server-Sent Events stream and the embedded browser page. It knows nothing of serial ports or
// Asio: the daemon implements `Service` and web/ serves it.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

namespace magcal::web {

// One reply of the service. JSON unless `text` is set.
struct Reply {
  int status = 200;
  nlohmann::json body;              // JSON body (errors: error_body())
  std::optional<std::string> text;  // non-JSON body (CSV, C source, parameter files)
  std::string content_type = "application/json";
  std::map<std::string, std::string> headers{};  // extra reply headers (e.g. X-Magcal-Session)
};

// {"error": {"code": code, "message": message}}
nlohmann::json error_body(const std::string& code, const std::string& message);
Reply error_reply(int status, const std::string& code, const std::string& message);

// What the daemon offers. Called from HTTP worker threads, concurrently: implementations are
// thread-safe and never wait for device I/O (a fit runs on a snapshot in the calling thread).
class Service {
 public:
  virtual ~Service() = default;
  virtual Reply start_session(const nlohmann::json& body) = 0;  // POST /start; body null if empty
  virtual Reply stop_session() = 0;                             // POST /stop
  virtual Reply fit(const nlohmann::json& body) = 0;            // POST /fit; body null if empty
  virtual Reply verify(const nlohmann::json& body) = 0;         // POST /verify; body null if empty
  // GET /result[?format=c|ardupilot|px4]; format nullopt = JSON.
  virtual Reply result(const std::optional<std::string>& format) = 0;
  virtual nlohmann::json status() = 0;  // GET /status, and the payload of /events
  virtual Reply samples() = 0;          // GET /samples: CSV "x,y,z" with a header
  // GET /samples?from=N: the header, then only rows N, N+1, ... (0-based over the session's
  // samples). By default only from=0 can be answered (the whole of samples()).
  virtual Reply samples_from(std::uint64_t from) {
    if (from == 0) return samples();
    return error_reply(400, "BAD_REQUEST", "this service cannot send part of the samples");
  }
  virtual Reply sessions() = 0;                      // GET /sessions
  virtual Reply session(const std::string& id) = 0;  // GET /sessions/{id}
  virtual Reply session_result(const std::string& id, const std::optional<std::string>& format) = 0;
  virtual std::string metrics() = 0;  // Prometheus text exposition, names prefixed magcal_
  // GET /results[?since=SEQ|TIME]: the results stored after result_seq SEQ, or fitted after the
  // UTC time TIME, for a collector that polls. `since` is passed on unchecked.
  virtual Reply results(const std::optional<std::string>& since) {
    (void)since;
    return error_reply(404, "NOT_FOUND", "no such path: /results");
  }
  // The export's other query parameters (driver, external, orient; web/API.md), passed on
  // unchecked with the result routes; id empty for GET /result. By default ignored.
  using ExportParams = std::map<std::string, std::string>;
  virtual Reply result_with(const std::string& id, const std::optional<std::string>& format,
                            const ExportParams& params) {
    (void)params;
    return id.empty() ? result(format) : session_result(id, format);
  }
};

struct ServerOptions {
  std::string host = "127.0.0.1";
  int port = 8750;                   // 0 = any free port (tests)
  std::optional<std::string> token;  // bearer token; required for non-loopback hosts
  std::size_t max_body_bytes = 64 * 1024;
  std::size_t worker_threads = 8;
  std::chrono::milliseconds read_timeout{5000};
  std::chrono::milliseconds write_timeout{5000};
  std::chrono::milliseconds events_interval{250};  // /events status period

  // Added by web/: further limits (defaults suit a bench rig; see web/API.md "Limits").
  std::chrono::milliseconds keep_alive_timeout{5000};  // idle time before a connection is closed
  std::size_t keep_alive_max_requests = 100;           // requests per connection, then close
  std::size_t max_connections = 256;                   // open connections; more are closed at once
  std::size_t max_header_bytes = 16 * 1024;            // request line + headers, all together
  std::size_t max_header_lines = 100;                  // request line + header lines
  std::size_t max_event_streams = 0;                   // concurrent /events; 0 = worker_threads / 2
  bool access_log = false;                             // one debug line per request on stderr
};

// True for "localhost", 127.0.0.0/8 and ::1 (the hosts that may listen without a token).
bool is_loopback_host(const std::string& host);

// Checks an Authorization header value against the token: "Bearer <token>" (scheme
// case-insensitive). The time taken depends only on the lengths, never on where the first
// difference is.
bool bearer_token_matches(std::string_view authorization, std::string_view token);

class HttpServer {
 public:
  // Throws std::invalid_argument for a refused configuration (e.g. non-loopback without token).
  HttpServer(Service& service, ServerOptions options);
  ~HttpServer();
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  // Binds the listening socket; returns the bound port. Throws std::runtime_error on failure.
  int bind();
  int port() const;  // the bound port (after bind()), else -1
  // Replaces the bearer token (a reload), for requests checked from now on. Only for a server
  // made with a token; throws std::invalid_argument for an empty one. Safe from any thread.
  void set_token(std::string token);
  // Serves until stop(); call from a thread of its own after bind().
  void serve();
  // Stops accepting, finishes in-flight requests, ends event streams. Safe from any thread;
  // waits until serve() has returned (unless called from a request handler).
  void stop();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace magcal::web
