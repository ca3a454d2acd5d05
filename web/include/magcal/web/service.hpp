// The HTTP face of magcal. web/ owns HTTP (cpp-httplib): routing, auth, limits, errors, the
// Server-Sent Events stream and the embedded browser page. It knows nothing of serial ports or
// Asio: the daemon implements `Service` and web/ serves it.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

namespace magcal::web {

// One reply of the service. JSON unless `text` is set.
struct Reply {
  int status = 200;
  nlohmann::json body;              // JSON body (errors: error_body())
  std::optional<std::string> text;  // non-JSON body (CSV, C source, parameter files)
  std::string content_type = "application/json";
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
  virtual Reply stop_session() = 0;                              // POST /stop
  virtual Reply fit(const nlohmann::json& body) = 0;             // POST /fit; body null if empty
  // GET /result[?format=c|ardupilot|px4]; format nullopt = JSON.
  virtual Reply result(const std::optional<std::string>& format) = 0;
  virtual nlohmann::json status() = 0;  // GET /status, and the payload of /events
  virtual Reply samples() = 0;          // GET /samples: CSV "x,y,z" with a header
  virtual Reply sessions() = 0;         // GET /sessions
  virtual Reply session(const std::string& id) = 0;  // GET /sessions/{id}
  virtual Reply session_result(const std::string& id, const std::optional<std::string>& format) = 0;
  virtual std::string metrics() = 0;  // Prometheus text exposition, names prefixed magcal_
};

struct ServerOptions {
  std::string host = "127.0.0.1";
  int port = 8750;                    // 0 = any free port (tests)
  std::optional<std::string> token;   // bearer token; required for non-loopback hosts
  std::size_t max_body_bytes = 64 * 1024;
  std::size_t worker_threads = 8;
  std::chrono::milliseconds read_timeout{5000};
  std::chrono::milliseconds write_timeout{5000};
  std::chrono::milliseconds events_interval{250};  // /events status period
};

class HttpServer {
 public:
  // Throws std::invalid_argument for a refused configuration (e.g. non-loopback without token).
  HttpServer(Service& service, ServerOptions options);
  ~HttpServer();
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  // Binds the listening socket; returns the bound port. Throws std::runtime_error on failure.
  int bind();
  // Serves until stop(); call from a thread of its own after bind().
  void serve();
  // Stops accepting, finishes in-flight requests, ends event streams. Safe from any thread.
  void stop();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace magcal::web
