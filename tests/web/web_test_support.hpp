// Test support for the HTTP layer: a raw-socket HTTP client (so tests see exactly what reaches
// the wire), a running HttpServer on a free port that is always stopped and joined, and a small
// Service test double. The double stands in for the daemon only here, where the HTTP layer is the
// thing under test; the real daemon is tested end to end over real HTTP in tests/daemon.
#pragma once

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "magcal/web/service.hpp"

namespace magcal::web::test {

using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

inline double ms_since(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

// Resident memory of this process in KiB (the server runs in it).
inline long vm_rss_kib() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("VmRSS:", 0) == 0) return std::stol(line.substr(6));
  }
  return -1;
}

inline std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

struct HttpReply {
  int status = 0;                                   // 0: no (complete) status line arrived
  std::multimap<std::string, std::string> headers;  // names lower-cased
  std::string head;                                 // status line + headers as sent
  std::string body;                                 // de-chunked
  bool has(const std::string& name) const { return headers.count(lower(name)) != 0; }
  std::string header(const std::string& name) const {
    const auto it = headers.find(lower(name));
    return it == headers.end() ? std::string() : it->second;
  }
  nlohmann::json json() const { return nlohmann::json::parse(body, nullptr, false); }
};

// Connects the TCP socket `fd` to 127.0.0.1:port (a blocking connect; no new descriptor).
inline bool connect_loopback(int fd, int port) {
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<std::uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  return ::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0;
}

// One TCP connection to 127.0.0.1:port, blocking reads with a deadline.
class RawConnection {
 public:
  // receive_buffer > 0 fixes SO_RCVBUF (before connect, so the window stays that small).
  explicit RawConnection(int port, int receive_buffer = 0) {
    fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (fd_ < 0) throw std::runtime_error("socket failed");
    if (receive_buffer > 0) {
      ::setsockopt(fd_, SOL_SOCKET, SO_RCVBUF, &receive_buffer, sizeof receive_buffer);
    }
    if (!connect_loopback(fd_, port)) {
      ::close(fd_);
      throw std::runtime_error("connect failed");
    }
    const int on = 1;
    ::setsockopt(fd_, IPPROTO_TCP, TCP_NODELAY, &on, sizeof on);
  }
  ~RawConnection() {
    if (fd_ >= 0) ::close(fd_);
  }
  RawConnection(const RawConnection&) = delete;
  RawConnection& operator=(const RawConnection&) = delete;

  int fd() const { return fd_; }

  // Sends everything, or as much as the peer takes before `timeout`; returns bytes sent.
  std::size_t send(const std::string& data, std::chrono::milliseconds timeout = 5000ms) {
    const auto until = Clock::now() + timeout;
    std::size_t sent = 0;
    while (sent < data.size() && Clock::now() < until) {
      pollfd p{fd_, POLLOUT, 0};
      if (::poll(&p, 1, 50) <= 0) continue;
      const ssize_t n =
          ::send(fd_, data.data() + sent, data.size() - sent, MSG_NOSIGNAL | MSG_DONTWAIT);
      if (n > 0) {
        sent += static_cast<std::size_t>(n);
      } else if (n < 0 && (errno == EAGAIN || errno == EINTR)) {
        continue;
      } else {
        break;  // reset or closed by the server
      }
    }
    return sent;
  }

  // Reads until `predicate(buffer)` or EOF or the deadline. Returns false on deadline.
  template <typename Done>
  bool read_until(Done done, std::chrono::milliseconds timeout) {
    const auto until = Clock::now() + timeout;
    while (!done(buffer_)) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - Clock::now());
      if (left.count() <= 0) return false;
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, static_cast<int>(left.count())) <= 0) continue;
      char chunk[8192];
      const ssize_t n = ::recv(fd_, chunk, sizeof chunk, 0);
      if (n <= 0) {
        eof_ = true;
        return true;
      }
      buffer_.append(chunk, static_cast<std::size_t>(n));
    }
    return true;
  }

  // True when the server has closed (EOF or reset) within `timeout`.
  bool closed_by_server(std::chrono::milliseconds timeout) {
    read_until([](const std::string&) { return false; }, timeout);
    return eof_;
  }

  // Reads one complete reply (Content-Length, chunked, or to EOF).
  HttpReply read_reply(std::chrono::milliseconds timeout = 5000ms) {
    HttpReply reply;
    read_until([](const std::string& b) { return b.find("\r\n\r\n") != std::string::npos; },
               timeout);
    const auto head_end = buffer_.find("\r\n\r\n");
    if (head_end == std::string::npos) return reply;
    reply.head = buffer_.substr(0, head_end + 2);
    std::string rest = buffer_.substr(head_end + 4);
    buffer_.clear();
    std::size_t line_end = reply.head.find("\r\n");
    const std::string status_line = reply.head.substr(0, line_end);
    if (status_line.rfind("HTTP/1.", 0) == 0 && status_line.size() >= 12) {
      reply.status = std::stoi(status_line.substr(9, 3));
    }
    std::size_t pos = line_end + 2;
    while (pos < reply.head.size()) {
      const auto end = reply.head.find("\r\n", pos);
      const std::string line = reply.head.substr(pos, end - pos);
      const auto colon = line.find(':');
      if (colon != std::string::npos) {
        std::string value = line.substr(colon + 1);
        value.erase(0, value.find_first_not_of(' '));
        reply.headers.emplace(lower(line.substr(0, colon)), value);
      }
      pos = end + 2;
    }
    buffer_ = rest;
    if (lower(reply.header("Transfer-Encoding")) == "chunked") {
      reply.body = read_chunked(timeout);
    } else if (reply.has("Content-Length")) {
      const auto length = std::stoul(reply.header("Content-Length"));
      read_until([length](const std::string& b) { return b.size() >= length; }, timeout);
      reply.body = buffer_.substr(0, std::min<std::size_t>(length, buffer_.size()));
      buffer_.erase(0, reply.body.size());
    } else {
      closed_by_server(timeout);
      reply.body = buffer_;
      buffer_.clear();
    }
    return reply;
  }

  // Reads chunks until the last one; what arrived so far also on timeout.
  std::string read_chunked(std::chrono::milliseconds timeout) {
    std::string body;
    const auto until = Clock::now() + timeout;
    for (;;) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - Clock::now());
      if (left.count() <= 0) return body;
      read_until([](const std::string& b) { return b.find("\r\n") != std::string::npos; }, left);
      const auto line_end = buffer_.find("\r\n");
      if (line_end == std::string::npos) return body;
      const std::size_t size = std::stoul(buffer_.substr(0, line_end), nullptr, 16);
      read_until([&](const std::string& b) { return b.size() >= line_end + 2 + size + 2; }, left);
      if (buffer_.size() < line_end + 2 + size + 2) return body;
      body += buffer_.substr(line_end + 2, size);
      buffer_.erase(0, line_end + 2 + size + 2);
      if (size == 0) return body;
    }
  }

  std::string& buffer() { return buffer_; }
  bool eof() const { return eof_; }

 private:
  int fd_ = -1;
  std::string buffer_;
  bool eof_ = false;
};

// A request as text: method, path, optional body and extra header lines.
inline std::string request_text(const std::string& method, const std::string& path,
                                const std::string& body = {},
                                const std::vector<std::string>& headers = {},
                                bool keep_alive = false) {
  std::string out = method + " " + path + " HTTP/1.1\r\nHost: 127.0.0.1\r\n";
  for (const auto& h : headers) out += h + "\r\n";
  if (!body.empty() || method == "POST")
    out += "Content-Length: " + std::to_string(body.size()) + "\r\n";
  if (!keep_alive) out += "Connection: close\r\n";
  out += "\r\n" + body;
  return out;
}

inline HttpReply http(int port, const std::string& method, const std::string& path,
                      const std::string& body = {}, const std::vector<std::string>& headers = {}) {
  RawConnection conn(port);
  conn.send(request_text(method, path, body, headers));
  return conn.read_reply();
}

// Waits until `done()` or `timeout`, polling every 10 ms; true if done. What is waited for is a
// condition the server shows (a reply, a counter, a closed connection), never a time.
template <typename Done>
bool wait_for(Done done, std::chrono::milliseconds timeout) {
  const auto until = Clock::now() + timeout;
  while (!done()) {
    if (Clock::now() >= until) return false;
    std::this_thread::sleep_for(10ms);
  }
  return true;
}

// The line of GET /metrics for the sample `name` ("magcal_http_bulk_replies 2"), or "<absent>".
inline std::string metric_line(int port, const std::string& name) {
  const std::string body = http(port, "GET", "/metrics").body;
  const auto at = body.find("\n" + name + " ");
  if (at == std::string::npos) return "<absent>";
  return body.substr(at + 1, body.find('\n', at + 1) - at - 1);
}

// The value of that sample, or -1 when it is absent (or /metrics did not answer).
inline long metric(int port, const std::string& name) {
  const std::string line = metric_line(port, name);
  if (line == "<absent>") return -1;
  return std::stol(line.substr(name.size() + 1));
}

inline Reply json_reply(int status, nlohmann::json body) {
  Reply reply;
  reply.status = status;
  reply.body = std::move(body);
  return reply;
}

// The Service test double: answers from a small state machine and records every call.
class RecordingService : public Service {
 public:
  struct Call {
    std::string name;
    nlohmann::json body;                // POST body as received (null if empty)
    std::string argument;               // session id
    std::optional<std::string> format;  // ?format=
  };

  Reply start_session(const nlohmann::json& body) override {
    record({"start", body, {}, {}});
    maybe_throw();
    std::lock_guard lock(mutex_);
    if (collecting_) return error_reply(409, "COLLECTING", "a session is collecting");
    collecting_ = true;
    ++sessions_started_;
    return json_reply(201,
                      {{"id", "s" + std::to_string(sessions_started_)}, {"state", "collecting"}});
  }
  Reply stop_session() override {
    record({"stop", nullptr, {}, {}});
    maybe_throw();
    std::lock_guard lock(mutex_);
    if (!collecting_) return error_reply(409, "NOT_COLLECTING", "no session is collecting");
    collecting_ = false;
    return json_reply(200, {{"id", "s" + std::to_string(sessions_started_)}, {"state", "stopped"}});
  }
  Reply fit(const nlohmann::json& body) override {
    record({"fit", body, {}, {}});
    maybe_throw();
    return error_reply(422, "UNFITTABLE", "too few samples: 3 < 12");
  }
  Reply verify(const nlohmann::json& body) override {
    record({"verify", body, {}, {}});
    maybe_throw();
    return error_reply(404, "NO_RESULT", "no calibration to verify");
  }
  Reply result(const std::optional<std::string>& format) override {
    record({"result", nullptr, {}, format});
    maybe_throw();
    if (format) {
      Reply reply;
      reply.text = "/* C export */\n";
      reply.content_type = "text/x-c; charset=utf-8";
      return reply;
    }
    return json_reply(200, {{"verdict", "good"}});
  }
  nlohmann::json status() override {
    record({"status", nullptr, {}, {}});
    maybe_throw();
    return {{"state", "idle"}, {"seq", ++status_seq_}, {"note", "line1\nline2"}};
  }
  // Streamed like the daemon's: the header, then rows in 64 KiB pieces up to samples_bytes.
  Reply samples(std::size_t from) override {
    record({"samples", nullptr, std::to_string(from), {}});
    std::size_t bytes = 0;
    {
      std::lock_guard lock(mutex_);
      bytes = samples_bytes_;
    }
    Reply reply;
    reply.content_type = "text/csv; charset=utf-8";
    reply.headers = {{"X-Magcal-Session", "s1"}, {"X-Magcal-Samples-Next", "1"}};
    reply.stream = [sent = std::size_t{0}, bytes](std::string& piece) mutable {
      piece.clear();
      if (sent == 0) piece = "x,y,z\n1,2,3\n";
      while (sent + piece.size() < bytes && piece.size() < 64 * 1024) piece += "-63,-209,-38\n";
      sent += piece.size();
      return true;
    };
    return reply;
  }
  Reply sessions() override {
    record({"sessions", nullptr, {}, {}});
    return json_reply(200, {{"sessions", nlohmann::json::array()}});
  }
  Reply session(const std::string& id) override {
    record({"session", nullptr, id, {}});
    if (id != "s1") return error_reply(404, "NO_SESSION", "no session " + id);
    return json_reply(200, {{"id", id}});
  }
  Reply session_result(const std::string& id, const std::optional<std::string>& format) override {
    record({"session_result", nullptr, id, format});
    return error_reply(404, "NO_RESULT", "no result for " + id);
  }
  Reply session_samples(const std::string& id) override {
    record({"session_samples", nullptr, id, {}});
    Reply reply;
    reply.content_type = "text/csv; charset=utf-8";
    reply.text = "x,y,z\n4,5,6\n";
    return reply;
  }
  std::string metrics() override {
    record({"metrics", nullptr, {}, {}});
    return "# TYPE magcal_samples_total counter\nmagcal_samples_total 42\n";
  }

  std::vector<Call> calls() const {
    std::lock_guard lock(mutex_);
    return calls_;
  }
  std::size_t count(const std::string& name) const {
    std::lock_guard lock(mutex_);
    return static_cast<std::size_t>(
        std::count_if(calls_.begin(), calls_.end(), [&](const Call& c) { return c.name == name; }));
  }
  bool collecting() const {
    std::lock_guard lock(mutex_);
    return collecting_;
  }
  // /samples returns at least this many bytes from now on.
  void set_samples_bytes(std::size_t bytes) {
    std::lock_guard lock(mutex_);
    samples_bytes_ = bytes;
  }
  // Every call throws this text from now on (it must never reach the client).
  void throw_from_now(std::string text) {
    std::lock_guard lock(mutex_);
    throw_text_ = std::move(text);
  }

 private:
  void record(Call call) {
    std::lock_guard lock(mutex_);
    calls_.push_back(std::move(call));
  }
  void maybe_throw() {
    std::lock_guard lock(mutex_);
    if (throw_text_) throw std::runtime_error(*throw_text_);
  }

  mutable std::mutex mutex_;
  std::vector<Call> calls_;
  bool collecting_ = false;
  int sessions_started_ = 0;
  std::atomic<int> status_seq_{0};
  std::optional<std::string> throw_text_;
  std::size_t samples_bytes_ = 0;
};

// An HttpServer serving `service` on a free loopback port from its own thread.
class RunningServer {
 public:
  RunningServer(Service& service, ServerOptions options) {
    options.host = "127.0.0.1";
    options.port = 0;
    server_ = std::make_unique<HttpServer>(service, std::move(options));
    port_ = server_->bind();
    thread_ = std::thread([this] { server_->serve(); });
  }
  ~RunningServer() { stop(); }
  RunningServer(const RunningServer&) = delete;
  RunningServer& operator=(const RunningServer&) = delete;

  int port() const { return port_; }
  const HttpServer& server() const { return *server_; }
  // Stops and joins; returns how long stop() took in ms.
  double stop() {
    if (!thread_.joinable()) return 0;
    const auto start = Clock::now();
    server_->stop();
    thread_.join();
    return ms_since(start);
  }

 private:
  std::unique_ptr<HttpServer> server_;
  std::thread thread_;
  int port_ = -1;
};

}  // namespace magcal::web::test
