// The HTTP face of magcal. web/ owns HTTP (cpp-httplib): routing, auth, limits, errors, the
// Server-Sent Events stream and the embedded browser page. It knows nothing of serial ports or
// Asio: the daemon implements `Service` and web/ serves it.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

namespace magcal::web {

// One reply of the service. JSON unless `text` is set.
struct Reply {
  int status = 200;
  nlohmann::json body;              // JSON body (errors: error_body())
  std::optional<std::string> text;  // non-JSON body (CSV, C source, parameter files)
  std::string content_type = "application/json";
  // A body too large to hold at once (a session's samples), sent chunked in bounded memory:
  // called again and again from the worker writing the reply, each call sets `piece` to the next
  // part; an empty piece ends the body. Returning false cuts the reply short (the client sees no
  // final chunk). Takes the place of `text` and `body` when set.
  using BodyStream = std::function<bool(std::string& piece)>;
  BodyStream stream;
  std::vector<std::pair<std::string, std::string>> headers;  // extra reply headers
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
  // GET /samples[?from=N]: CSV "x,y,z" with a header, then the session's samples from index
  // `from` (0-based) on; replies X-Magcal-Session and X-Magcal-Samples-Next (web/API.md).
  virtual Reply samples(std::size_t from) = 0;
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
  // GET /sessions/{id}/samples: session `id`'s samples as GET /samples sends them, whole, from
  // its samples file (web/API.md). By default: 404, a service without stored sessions.
  virtual Reply session_samples(const std::string& id) {
    return error_reply(404, "NO_SUCH_SESSION", "no session '" + id + "'");
  }
  // The export's other query parameters (driver, external, orient; web/API.md), passed on
  // unchecked with the result routes; id empty for GET /result. By default ignored.
  using ExportParams = std::map<std::string, std::string>;
  virtual Reply result_with(const std::string& id, const std::optional<std::string>& format,
                            const ExportParams& params) {
    (void)params;
    return id.empty() ? result(format) : session_result(id, format);
  }
  // The bridge's commands (web/API.md "Device"). These wait for the bridge's answer (bounded by
  // the service's command timeout). By default: 501, a service without a bridge.
  virtual Reply device() { return error_reply(501, "NOT_SUPPORTED", "no bridge commands here"); }
  virtual Reply device_config(const nlohmann::json& body) {
    (void)body;
    return device();
  }
  virtual Reply selftest() { return device(); }
};

struct ServerOptions {
  std::string host = "127.0.0.1";
  int port = 8750;                   // 0 = any free port (tests)
  std::optional<std::string> token;  // bearer token; required for non-loopback hosts
  // How the program is given a token ("--token-file FILE or ..."), which the refusal of a host
  // beyond loopback without one names; "" names no way.
  std::string token_ways;
  std::size_t max_body_bytes = 64 * 1024;
  std::size_t worker_threads = 8;
  std::chrono::milliseconds read_timeout{5000};
  std::chrono::milliseconds write_timeout{5000};  // a reply whose client takes no byte of it: reset
  // The same for a streamed download (/samples, /sessions/{id}/samples). A rate-limited client
  // is silent far longer between bursts: curl 7.88's --limit-rate reads up to 100 buffers of
  // min(rate, 100 KiB) at once, then sleeps until its average is back at the rate, up to 100 s.
  std::chrono::milliseconds download_stall_timeout{120'000};
  std::chrono::milliseconds events_interval{250};  // /events status period

  // Connection and request limits (defaults suit a bench rig; web/API.md "Limits" says what
  // happens beyond each).
  std::chrono::milliseconds keep_alive_timeout{5000};  // idle time before a connection is closed
  std::size_t keep_alive_max_requests = 100;           // requests per connection, then close
  std::size_t max_connections = 256;                   // open connections; more are closed at once
  std::size_t max_header_bytes = 16 * 1024;            // request line + headers, all together
  std::size_t max_header_lines = 100;                  // request line + header lines
  std::size_t max_event_streams = 0;                   // concurrent /events; 0 = worker_threads / 2
  // Concurrent bulk replies (/samples and the ?format= exports; each holds a worker while its
  // client reads it); 0 = what leaves two workers free beside the /events streams, at least 1.
  // More get 503 TOO_MANY_DOWNLOADS, so /status, /health and /metrics always find a worker.
  std::size_t max_bulk_replies = 0;
  bool access_log = false;  // one debug line per request (priority 7)
  // Where the HTTP layer's own lines go, with their syslog priority (3 a request that failed,
  // 7 the access log). The daemon passes its logger so --log-level applies to them too; unset,
  // they are written to stderr with journald's "<N>" prefix. Called from worker threads.
  std::function<void(int priority, const std::string& line)> log;
};

// True for "localhost" (any case), 127.0.0.0/8 and ::1 (the hosts that may listen without a
// token).
bool is_loopback_host(const std::string& host);

// Checks an Authorization header value against the token: "Bearer <token>" (scheme
// case-insensitive). The time taken depends only on the lengths, never on where the first
// difference is.
bool bearer_token_matches(std::string_view authorization, std::string_view token);

// The scheme of an Authorization header value: what comes before the first space ("Basic").
std::string_view authorization_scheme(std::string_view authorization);
// Whether that scheme is Bearer (any case).
bool is_bearer_scheme(std::string_view authorization);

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
  // Accepts paused so far for lack of descriptors (magcal_http_accept_pauses_total), read in
  // the process itself: out of descriptors, nobody can connect to ask /metrics.
  std::uint64_t accept_pauses() const;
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
