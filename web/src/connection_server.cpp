#include "connection_server.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <linux/sockios.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <stdexcept>

#include <nlohmann/json.hpp>

#include "magcal/web/http_errors.hpp"
#include "magcal/web/service.hpp"
#include "request_head.hpp"
#include "security_headers.hpp"

namespace magcal::web::detail {
namespace {

thread_local Connection* tls_connection = nullptr;
thread_local bool tls_worker = false;

int poll_timeout_ms(Clock::time_point until) {
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - Clock::now());
  if (left.count() <= 0) return 0;
  return static_cast<int>(std::min<long long>(left.count(), 60'000));
}

// Waits until `fd` takes more bytes, at most `timeout`; `stopped` when the server's stop_fd fires
// first (a client that does not read must not hold stop() for a stall bound).
enum class Writable { ready, timeout, stopped, error };
Writable wait_writable(int fd, std::chrono::milliseconds timeout, int stop_fd = -1) {
  pollfd p[2] = {{fd, POLLOUT, 0}, {stop_fd, POLLIN, 0}};  // poll() skips a negative fd
  for (;;) {
    const int r = ::poll(p, 2, static_cast<int>(timeout.count()));
    if (r < 0 && errno == EINTR) continue;
    if (r < 0 || (p[0].revents & (POLLERR | POLLHUP | POLLNVAL)) != 0) return Writable::error;
    if ((p[0].revents & POLLOUT) != 0) return Writable::ready;
    return r > 0 ? Writable::stopped : Writable::timeout;
  }
}

// How often a wait for room looks whether the peer took bytes: a stall is seen at most this late.
constexpr std::chrono::milliseconds kProgressCheck{100};

// Writes all of `data`, or gives up when the peer takes no byte for `stall` (progress.since
// onwards), `deadline` passes or (with a stop_fd) the server stops while the peer is not reading.
// The wait is not for POLLOUT alone: Linux raises it only once the free send space is half of
// what is queued, so with a full 4 MB autotuned send buffer the peer must take ~1.3 MB first,
// and a client steadily taking 200 kB/s would look stalled for 6 s.
SendEnd send_all(int fd, const char* data, std::size_t size, PeerProgress& progress,
                 std::chrono::milliseconds stall,
                 Clock::time_point deadline = Clock::time_point::max(), int stop_fd = -1,
                 std::size_t* sent_bytes = nullptr) {
  std::size_t sent = 0;
  struct Count {
    std::size_t& sent;
    std::size_t* total;
    ~Count() {
      if (total != nullptr) *total += sent;
    }
  } count{sent, sent_bytes};
  while (sent < size) {
    const ssize_t n = ::send(fd, data + sent, size - sent, MSG_NOSIGNAL);
    if (n > 0) {
      sent += static_cast<std::size_t>(n);
      progress.handed(static_cast<std::size_t>(n), Clock::now());
    } else if (n < 0 && errno == EINTR) {
      continue;
    } else if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
      const auto now = Clock::now();
      progress.look(fd, now);
      if (now >= deadline) return SendEnd::past_deadline;
      if (now - progress.since() >= stall) return SendEnd::stalled;
      const auto until = std::min(deadline, progress.since() + stall);
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - now);
      const auto wait = std::clamp(left + std::chrono::milliseconds(1),
                                   std::chrono::milliseconds(1), kProgressCheck);
      switch (wait_writable(fd, wait, stop_fd)) {
        case Writable::ready:
        case Writable::timeout:  // looked at again above
          break;
        case Writable::stopped:
          return SendEnd::stopped;
        case Writable::error:
          return SendEnd::peer_gone;
      }
    } else {
      return SendEnd::peer_gone;
    }
  }
  return SendEnd::sent;
}

const char* reason_phrase(int status) {
  switch (status) {
    case 400:
      return "Bad Request";
    case 408:
      return "Request Timeout";
    case 414:
      return "URI Too Long";
    case 431:
      return "Request Header Fields Too Large";
    case 503:
      return "Service Unavailable";
    default:
      return "Error";
  }
}

// A complete error response written straight to the socket (no httplib Response exists yet).
// An empty message says the row's.
std::string direct_response(HttpError error, std::string_view message = {}) {
  const HttpErrorRow& row = http_error(error);
  const int status = row.status;
  const nlohmann::json body =
      error_body(std::string(row.code), std::string(message.empty() ? row.message : message));
  const std::string text = body.dump();
  std::string out = "HTTP/1.1 " + std::to_string(status) + " " + reason_phrase(status) + "\r\n";
  out += "Content-Type: application/json\r\n";
  out += "Content-Length: " + std::to_string(text.size()) + "\r\n";
  for (const auto& [name, value] : kSecurityHeaders) {
    out.append(name).append(": ").append(value).append("\r\n");
  }
  if (status == 503) out += "Retry-After: 1\r\n";
  out += "Connection: close\r\n\r\n";
  out += text;
  return out;
}

void set_nonblocking(int fd) {
  const int flags = ::fcntl(fd, F_GETFL, 0);
  if (flags >= 0) ::fcntl(fd, F_SETFL, flags | O_NONBLOCK);
}

std::string address_text(const sockaddr_storage& addr, int& port) {
  char text[INET6_ADDRSTRLEN] = {};
  if (addr.ss_family == AF_INET) {
    sockaddr_in in{};
    std::memcpy(&in, &addr, sizeof in);
    ::inet_ntop(AF_INET, &in.sin_addr, text, sizeof text);
    port = ntohs(in.sin_port);
  } else if (addr.ss_family == AF_INET6) {
    sockaddr_in6 in6{};
    std::memcpy(&in6, &addr, sizeof in6);
    ::inet_ntop(AF_INET6, &in6.sin6_addr, text, sizeof text);
    port = ntohs(in6.sin6_port);
  }
  return text;
}

// Whether `text` has an LF not preceded by CR (`before` is the byte before text). RFC 9112 §2.2
// lets a recipient take a lone LF for a line end; httplib 0.11.4 instead skips such a line, so a
// request written with lone LFs would wait for a CRLF CRLF that never comes (a 408 after the
// timeout) and a header another parser reads would be dropped here. Both are refused at once.
bool has_bare_lf(std::string_view text, char before) {
  for (const char c : text) {
    if (c == '\n' && before != '\r') return true;
    before = c;
  }
  return false;
}

// RFC 9110 §5.5: a field value holds no NUL or other control byte but HTAB (CR and LF end
// lines). httplib 0.11.4 would cut a value at a NUL ("Content-Length: 2\x0099" framed as 2).
bool is_forbidden_control(char c) {
  const auto u = static_cast<unsigned char>(c);
  return (u < 0x20 && c != '\t' && c != '\r' && c != '\n') || u == 0x7f;
}

// Whether the stream will refuse this (partial) head whatever follows: a lone LF, a control
// byte, or a line over httplib's line limit. The poll thread hands such a head over at once.
bool head_refused_at_once(std::string_view text) {
  if (has_bare_lf(text, '\0')) return true;
  std::size_t line = 0;
  bool first = true;
  for (const char c : text) {
    if (is_forbidden_control(c)) return true;
    if (++line > (first ? kMaxRequestLineBytes : kMaxHeaderLineBytes)) return true;
    if (c == '\n') {
      line = 0;
      first = false;
    }
  }
  return false;
}

}  // namespace

// ---------------------------------------------------------------- PeerProgress

void PeerProgress::look(int fd, Clock::time_point now) {
  int queued = 0;  // handed to the kernel, not yet acknowledged by the peer (sent or not)
  if (::ioctl(fd, SIOCOUTQ, &queued) != 0 || queued < 0) return;
  const std::size_t taken = handed_ - std::min(static_cast<std::size_t>(queued), handed_);
  if (taken > taken_) {
    taken_ = taken;
    since_ = now;
  }
}

// ---------------------------------------------------------------- ConnectionStream

ConnectionStream::ConnectionStream(int fd, const ConnectionLimits& limits, int stop_fd,
                                   ConnectionCounters& counters)
    : fd_(fd), stop_fd_(stop_fd), limits_(limits), counters_(counters) {
  begin_request();
}

void ConnectionStream::begin_request() {
  phase_ = Phase::headers;
  header_bytes_ = 0;
  header_lines_ = 0;
  line_bytes_ = 0;
  head_.clear();
  head_line_ = HeadLine::passing;
  held_.clear();
  released_.clear();
  header_deadline_ = Clock::now() + limits_.header_timeout;
  reply_deadline_.reset();
  unbounded_reply_ = false;
  stall_timeout_ = limits_.write_timeout;
  reply_bytes_ = 0;
}

ConnectionStream::Wait ConnectionStream::wait_readable(Clock::time_point until) const {
  pollfd p[2] = {{fd_, POLLIN, 0}, {stop_fd_, POLLIN, 0}};
  for (;;) {
    const int r = ::poll(p, 2, poll_timeout_ms(until));
    if (r < 0 && errno == EINTR) continue;
    if (r < 0) return Wait::error;
    if (p[0].revents != 0) return Wait::ready;  // data, EOF or error: recv() tells which
    if (p[1].revents != 0) return Wait::stopped;
    if (Clock::now() >= until) return Wait::timeout;
  }
}

ssize_t ConnectionStream::fill() {
  for (;;) {
    const ssize_t n = ::recv(fd_, buffer_, sizeof buffer_, 0);
    if (n < 0 && errno == EINTR) continue;
    if (n > 0) {
      read_pos_ = 0;
      read_len_ = static_cast<std::size_t>(n);
    }
    return n;
  }
}

bool ConnectionStream::is_readable() const {
  if (has_buffered()) return true;
  return wait_readable(Clock::now() + limits_.read_timeout) == Wait::ready;
}

// httplib asks before each piece of a streamed reply; write() waits for room itself, bounded by
// the peer's progress, so a wait here (for POLLOUT alone) would bound the wrong thing.
bool ConnectionStream::is_writable() const {
  return !rejected() && !write_failed();
}

void ConnectionStream::send_direct(std::string_view reply, std::chrono::milliseconds stall) {
  progress_.start(Clock::now());
  send_all(fd_, reply.data(), reply.size(), progress_, stall);
}

void ConnectionStream::reject(HttpError error, std::string_view message) {
  if (rejected()) return;
  const HttpErrorRow& row = http_error(error);
  rejected_status_ = row.status;
  rejected_code_ = row.code;
  rejected_reason_ = message.empty() ? std::string(row.message) : std::string(message);
  send_direct(direct_response(error, message), limits_.write_timeout);
}

ssize_t ConnectionStream::read(char* ptr, size_t size) {
  if (rejected() || size == 0) return -1;
  if (phase_ != Phase::headers) return read_raw(ptr, size);
  // httplib reads the head a byte at a time, so one byte read is one byte filtered.
  while (released_.empty()) {
    char c = 0;
    const ssize_t n = read_raw(&c, 1);
    if (n <= 0) return n;
    filter_head_byte(c);
  }
  const std::size_t n = std::min(size, released_.size());
  std::memcpy(ptr, released_.data(), n);
  released_.erase(0, n);
  return static_cast<ssize_t>(n);
}

void ConnectionStream::filter_head_byte(char c) {
  constexpr std::string_view range = "range:";
  const auto lower = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  switch (head_line_) {
    case HeadLine::dropping:
      if (c == '\n') head_line_ = HeadLine::line_start;
      return;
    case HeadLine::line_start:
    case HeadLine::holding:
      if (lower == range[held_.size()]) {
        held_ += c;
        head_line_ = held_.size() == range.size() ? HeadLine::dropping : HeadLine::holding;
        if (head_line_ == HeadLine::dropping) held_.clear();
        return;
      }
      released_ += held_;
      held_.clear();
      break;
    case HeadLine::passing:
      break;
  }
  released_ += c;
  head_line_ = c == '\n' ? HeadLine::line_start : HeadLine::passing;
}

ssize_t ConnectionStream::read_raw(char* ptr, size_t size) {
  if (phase_ == Phase::headers) {
    // httplib reads the request line and headers one byte at a time; count them here.
    if (header_bytes_ >= limits_.max_header_bytes || header_lines_ >= limits_.max_header_lines) {
      ++counters_.header_too_large;
      const std::string bytes = std::to_string(limits_.max_header_bytes);
      if (header_lines_ == 0) {
        reject(HttpError::uri_too_long, "request line over " + bytes + " bytes");
      } else if (header_lines_ >= limits_.max_header_lines) {
        reject(
            HttpError::headers_too_large,
            "request line and headers over " + std::to_string(limits_.max_header_lines) + " lines");
      } else {
        reject(HttpError::headers_too_large, "request line and headers over " + bytes + " bytes");
      }
      return -1;
    }
    size = std::min(size, limits_.max_header_bytes - header_bytes_);
  }
  if (!has_buffered()) {
    const auto until = phase_ == Phase::headers
                           ? header_deadline_
                           : std::min(header_deadline_, Clock::now() + limits_.read_timeout);
    switch (wait_readable(phase_ == Phase::headers ? header_deadline_ : until)) {
      case Wait::ready:
        break;
      case Wait::timeout:
        // Only a request that has begun gets an answer; a silent connection is just closed.
        if (phase_ == Phase::headers && header_bytes_ > 0) {
          ++counters_.header_timeout;
          reject(HttpError::request_timeout, "request headers not received in time");
        }
        return -1;
      case Wait::stopped:
        return -1;
      case Wait::error:
        return -1;
    }
    const ssize_t n = fill();
    if (n <= 0) return n;
  }
  const std::size_t n = std::min(size, read_len_ - read_pos_);
  std::memcpy(ptr, buffer_ + read_pos_, n);
  read_pos_ += n;
  if (phase_ == Phase::headers) {
    for (std::size_t i = 0; i < n; ++i) {
      const char c = ptr[i];
      const char before = head_.empty() ? '\0' : head_.back();
      ++header_bytes_;
      head_ += c;
      const std::size_t line_limit =
          header_lines_ == 0 ? kMaxRequestLineBytes : kMaxHeaderLineBytes;
      if (++line_bytes_ > line_limit) {
        ++counters_.header_too_large;
        const std::string over = " over " + std::to_string(line_limit) + " bytes";
        if (header_lines_ == 0) {
          reject(HttpError::uri_too_long, "request line" + over);
        } else {
          reject(HttpError::headers_too_large, "a header line" + over);
        }
        return -1;
      }
      if (c == '\n') {
        if (before != '\r') {
          ++counters_.header_bare_lf;
          reject(HttpError::bad_request,
                 "a line of the request head ends in LF without CR (CRLF needed)");
          return -1;
        }
        ++header_lines_;
        line_bytes_ = 0;
      } else if (is_forbidden_control(c)) {
        ++counters_.header_control;
        char hex[8];
        std::snprintf(hex, sizeof hex, "0x%02x", static_cast<unsigned char>(c));
        reject(HttpError::bad_request,
               std::string("a control byte (") + hex + ") in the request head");
        return -1;
      }
    }
  }
  return static_cast<ssize_t>(n);
}

bool ConnectionStream::read_body(std::size_t length, std::string& out) {
  phase_ = Phase::body;
  out.clear();
  out.reserve(length);
  // One deadline for the whole body, so a trickle cannot hold the worker read after read.
  const auto deadline = Clock::now() + limits_.read_timeout;
  while (out.size() < length) {
    if (!has_buffered()) {
      if (wait_readable(deadline) != Wait::ready) return false;
      if (fill() <= 0) return false;
    }
    const std::size_t n = std::min(length - out.size(), read_len_ - read_pos_);
    out.append(buffer_ + read_pos_, n);
    read_pos_ += n;
  }
  return true;
}

ssize_t ConnectionStream::write(const char* ptr, size_t size) {
  if (rejected()) return -1;
  if (!reply_deadline_ && !unbounded_reply_) {
    reply_deadline_ = Clock::now() + limits_.reply_timeout;
  }
  const auto deadline = unbounded_reply_ ? Clock::time_point::max() : *reply_deadline_;
  if (reply_bytes_ == 0) progress_.start(Clock::now());  // the reply's stall clock starts here
  write_end_ =
      send_all(fd_, ptr, size, progress_, stall_timeout_, deadline, stop_fd_, &reply_bytes_);
  return write_failed() ? -1 : static_cast<ssize_t>(size);
}

std::optional<ConnectionStream::LogLine> ConnectionStream::write_failure() const {
  if (!write_failed()) return std::nullopt;
  const std::string_view line = std::string_view(head_).substr(0, head_.find_first_of("\r\n"));
  // "GET /samples" of "GET /samples HTTP/1.1"; bounded, as a request line may be 8 KiB.
  const std::string request(line.substr(0, std::min<std::size_t>(line.rfind(' '), 200)));
  const std::string reset =
      "reply to " + request + " reset after " + std::to_string(reply_bytes_) + " bytes: ";
  const auto ms = [](std::chrono::milliseconds t) { return std::to_string(t.count()) + " ms"; };
  switch (write_end_) {
    case SendEnd::stalled:
      return LogLine{4, reset + "the client took none of it for " + ms(stall_timeout_)};
    case SendEnd::past_deadline:
      return LogLine{4, reset + "not read whole within " + ms(limits_.reply_timeout)};
    case SendEnd::stopped:
      return LogLine{6, reset + "the server is stopping"};
    case SendEnd::peer_gone:  // the client's choice (a page closed, a download cancelled)
      return LogLine{7, reset + "the client closed the connection"};
    case SendEnd::sent:
      break;
  }
  return std::nullopt;
}

void ConnectionStream::get_remote_ip_and_port(std::string& ip, int& port) const {
  sockaddr_storage addr{};
  socklen_t len = sizeof addr;
  port = 0;
  if (::getpeername(fd_, reinterpret_cast<sockaddr*>(&addr), &len) == 0) {
    ip = address_text(addr, port);
  }
}

std::string ConnectionStream::peer() const {
  std::string ip;
  int port = 0;
  get_remote_ip_and_port(ip, port);
  if (ip.find(':') != std::string::npos) ip = "[" + ip + "]";
  return ip + ":" + std::to_string(port);
}

void ConnectionStream::get_local_ip_and_port(std::string& ip, int& port) const {
  sockaddr_storage addr{};
  socklen_t len = sizeof addr;
  port = 0;
  if (::getsockname(fd_, reinterpret_cast<sockaddr*>(&addr), &len) == 0) {
    ip = address_text(addr, port);
  }
}

// ---------------------------------------------------------------- ConnectionServer

ConnectionServer::ConnectionServer(ConnectionLimits limits) : limits_(limits) {
  wake_fd_ = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
  stop_fd_ = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
  if (wake_fd_ < 0 || stop_fd_ < 0) throw std::runtime_error("eventfd failed");
  limits_.worker_threads = std::max<std::size_t>(limits_.worker_threads, 1);
}

ConnectionServer::~ConnectionServer() {
  request_stop();
  {
    std::lock_guard lock(mutex_);
    workers_exit_ = true;
  }
  work_ready_.notify_all();
  for (auto& t : workers_) {
    if (t.joinable()) t.join();
  }
  if (listen_fd_ >= 0) ::close(listen_fd_);
  ::close(wake_fd_);
  ::close(stop_fd_);
}

Connection* ConnectionServer::current_connection() {
  return tls_connection;
}
bool ConnectionServer::on_worker_thread() {
  return tls_worker;
}

int ConnectionServer::bind_listener(const std::string& host, int port) {
  if (listen_fd_ >= 0) throw std::runtime_error("already bound");
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
  addrinfo* found = nullptr;
  const std::string service = std::to_string(port);
  const int gai =
      ::getaddrinfo(host.empty() ? nullptr : host.c_str(), service.c_str(), &hints, &found);
  if (gai != 0) {
    throw std::runtime_error("cannot resolve listen host '" + host + "': " + ::gai_strerror(gai));
  }
  std::string last_error = "no address";
  for (addrinfo* ai = found; ai != nullptr; ai = ai->ai_next) {
    const int fd = ::socket(ai->ai_family, ai->ai_socktype | SOCK_CLOEXEC, ai->ai_protocol);
    if (fd < 0) {
      last_error = std::strerror(errno);
      continue;
    }
    const int on = 1;
    ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &on, sizeof on);
    if (::bind(fd, ai->ai_addr, ai->ai_addrlen) == 0 && ::listen(fd, 128) == 0) {
      listen_fd_ = fd;
      break;
    }
    last_error = std::strerror(errno);
    ::close(fd);
  }
  ::freeaddrinfo(found);
  if (listen_fd_ < 0) {
    throw std::runtime_error("cannot listen on " + host + ":" + service + ": " + last_error);
  }
  set_nonblocking(listen_fd_);
  chunked_replies_may_run(listen_fd_);  // /events
  sockaddr_storage addr{};
  socklen_t len = sizeof addr;
  ::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&addr), &len);
  int bound_port = 0;
  address_text(addr, bound_port);
  return bound_port;
}

void ConnectionServer::wake() {
  const std::uint64_t one = 1;
  [[maybe_unused]] const ssize_t n = ::write(wake_fd_, &one, sizeof one);
}

void ConnectionServer::request_stop() {
  if (stopping_.exchange(true)) return;
  end_chunked_replies();
  const std::uint64_t one = 1;
  [[maybe_unused]] const ssize_t n = ::write(stop_fd_, &one, sizeof one);
  wake();
}

void ConnectionServer::close_connection(std::unique_ptr<Connection> conn, bool linger) {
  const int fd = conn->stream.fd();
  if (const auto failure = conn->stream.write_failure(); failure && error_log_)
    error_log_(failure->priority, failure->text);
  if (conn->stream.write_failed()) {
    // Reset instead of a graceful close: otherwise the kernel keeps the unsent rest of the reply
    // (megabytes of send buffer) for the slow reader.
    const ::linger abort{1, 0};
    ::setsockopt(fd, SOL_SOCKET, SO_LINGER, &abort, sizeof abort);
    linger = false;
  }
  if (linger && !stopping_) {
    // Let the reply reach the client before the close: closing with unread input sends an RST,
    // which can destroy the reply in the client's buffer. Drain briefly, bounded in time and bytes.
    ::shutdown(fd, SHUT_WR);
    const auto until = Clock::now() + std::chrono::milliseconds(300);
    std::size_t drained = 0;
    char sink[4096];
    while (drained < 1024 * 1024) {
      pollfd p{fd, POLLIN, 0};
      if (::poll(&p, 1, poll_timeout_ms(until)) <= 0) break;
      const ssize_t n = ::recv(fd, sink, sizeof sink, 0);
      if (n <= 0) break;
      drained += static_cast<std::size_t>(n);
    }
  }
  // The object goes before its socket: a peer that sees EOF knows the server holds nothing more
  // of the connection (and the open gauge already says so).
  conn.reset();
  --counters_.open;
  ::close(fd);
}

void ConnectionServer::dispatch(std::unique_ptr<Connection> conn) {
  {
    std::lock_guard lock(mutex_);
    if (work_.size() < limits_.max_queued) {
      work_.push_back(std::move(conn));
      conn = nullptr;
    }
  }
  if (conn == nullptr) {
    work_ready_.notify_one();
    return;
  }
  ++counters_.refused_busy;
  const std::string reply = direct_response(HttpError::busy);
  conn->stream.send_direct(reply, std::chrono::milliseconds(100));
  if (refused_) {
    const HttpErrorRow& row = http_error(HttpError::busy);
    refused_({row.status, row.code, conn->stream.peer(), std::string(row.message)});
  }
  close_connection(std::move(conn), false);
}

void ConnectionServer::park(std::unique_ptr<Connection> conn) {
  {
    std::lock_guard lock(mutex_);
    parked_.push_back(std::move(conn));
  }
  wake();
}

namespace {
constexpr std::string_view kHeaderEnd = "\r\n\r\n";

void set_receive_low_water(int fd, std::size_t bytes) {
  const int value = static_cast<int>(std::min<std::size_t>(bytes, 1 << 20));
  ::setsockopt(fd, SOL_SOCKET, SO_RCVLOWAT, &value, sizeof value);
}
}  // namespace

bool ConnectionServer::ready_for_worker(Connection& conn) {
  const int fd = conn.stream.fd();
  const std::string_view buffered = conn.stream.buffered();
  // At most a whole head and the largest body we take: more is never waited for.
  peek_buffer_.resize(limits_.max_header_bytes + kHeaderEnd.size() + limits_.max_body_bytes);
  const ssize_t n = ::recv(fd, peek_buffer_.data(), peek_buffer_.size(), MSG_PEEK | MSG_DONTWAIT);
  if (n == 0) return true;  // EOF: the worker reads it and closes
  if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) return true;  // error
  const std::size_t kernel_bytes = n > 0 ? static_cast<std::size_t>(n) : 0;
  std::string_view peeked(peek_buffer_.data(), kernel_bytes);
  // The head (and its body) may straddle the user-space buffer and the socket buffer.
  std::string joined;
  if (!buffered.empty()) {
    joined.reserve(buffered.size() + kernel_bytes);
    joined.append(buffered).append(peeked);
    peeked = joined;
  }
  const std::size_t head_end =
      peeked.substr(0, limits_.max_header_bytes + kHeaderEnd.size()).find(kHeaderEnd);
  std::size_t wanted = 0;  // bytes of socket buffer that would make the request whole
  if (head_end == std::string_view::npos) {
    if (peeked.size() >= limits_.max_header_bytes) return true;  // the worker answers 414/431
    if (head_refused_at_once(peeked)) return true;               // the worker answers 400/414/431
    wanted = kernel_bytes + 1;                                   // anything more
  } else {
    const std::string_view head = peeked.substr(0, head_end + kHeaderEnd.size());
    if (head_refused_at_once(head)) return true;
    const BodyFraming framing = body_framing(head, limits_.max_body_bytes);
    // A refused framing is answered without reading the body: nothing to wait for.
    if (framing.error || head.size() + framing.length <= peeked.size()) return true;
    if (!conn.awaiting_body) {
      // The body's own bound, from the end of the head (as the worker's read of it had).
      conn.awaiting_body = true;
      conn.request_deadline = Clock::now() + limits_.read_timeout;
      // The client waits for this before it sends the body; the router never sends it again
      // (the Expect header is taken from httplib's request).
      if (expects_continue(head)) {
        constexpr std::string_view go_on = "HTTP/1.1 100 Continue\r\n\r\n";
        conn.stream.send_direct(go_on, std::chrono::milliseconds(50));
      }
    }
    wanted = head.size() + framing.length - buffered.size();
  }
  // Incomplete: wake again only once `wanted` bytes are there. A low-water mark of the whole
  // body also lets the kernel grow the receive buffer (and window) to hold it.
  set_receive_low_water(fd, wanted);
  conn.raised_lowat = true;
  if (!conn.partial) {
    conn.partial = true;
    if (!conn.awaiting_body) conn.request_deadline = Clock::now() + limits_.header_timeout;
  }
  return false;
}

void ConnectionServer::hand_to_worker(std::unique_ptr<Connection> conn) {
  if (conn->raised_lowat) set_receive_low_water(conn->stream.fd(), 1);
  conn->raised_lowat = false;
  conn->partial = false;
  conn->awaiting_body = false;
  dispatch(std::move(conn));
}

void ConnectionServer::time_out(std::unique_ptr<Connection> conn) {
  const std::string reason = conn->awaiting_body ? "request body not received in time"
                                                 : "request headers not received in time";
  ++(conn->awaiting_body ? counters_.body_timeout : counters_.header_timeout);
  const std::string reply = direct_response(HttpError::request_timeout, reason);
  conn->stream.send_direct(reply, std::chrono::milliseconds(50));
  if (refused_) {
    const HttpErrorRow& row = http_error(HttpError::request_timeout);
    refused_({row.status, row.code, conn->stream.peer(), reason});
  }
  close_connection(std::move(conn), false);
}

void ConnectionServer::accept_ready(std::vector<std::unique_ptr<Connection>>& idle) {
  for (;;) {
    sockaddr_storage peer{};
    socklen_t peer_len = sizeof peer;
    const int fd = ::accept4(listen_fd_, reinterpret_cast<sockaddr*>(&peer), &peer_len,
                             SOCK_NONBLOCK | SOCK_CLOEXEC);
    if (fd < 0) {
      const bool starved =
          errno == EMFILE || errno == ENFILE || errno == ENOBUFS || errno == ENOMEM;
      if (starved) {
        // The pending connection stays readable: stop polling the listener for a moment
        // rather than spin on it.
        accept_paused_until_ = Clock::now() + std::chrono::milliseconds(100);
        ++counters_.accept_pauses;
      }
      counters_.accept_paused = starved;
      return;  // EAGAIN: nothing more to accept
    }
    counters_.accept_paused = false;
    ++counters_.accepted;
    if (static_cast<std::size_t>(std::max<std::int64_t>(counters_.open, 0)) >=
        limits_.max_connections) {
      ++counters_.refused_too_many;
      ::close(fd);
      if (refused_) {
        int port = 0;
        std::string ip = address_text(peer, port);
        if (ip.find(':') != std::string::npos) ip = "[" + ip + "]";
        refused_({0, "TOO_MANY_CONNECTIONS", ip + ":" + std::to_string(port),
                  "closed at once: max_connections (" + std::to_string(limits_.max_connections) +
                      ") are open"});
      }
      continue;
    }
    const int on = 1;
    ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &on, sizeof on);
    ++counters_.open;
    auto conn = std::make_unique<Connection>(fd, limits_, stop_fd_, counters_);
    // A new connection waits like an idle one: it gets a worker once it sends something.
    conn->idle_deadline = Clock::now() + limits_.header_timeout;
    idle.push_back(std::move(conn));
  }
}

void ConnectionServer::run() {
  if (listen_fd_ < 0) throw std::logic_error("run() before bind_listener()");
  for (std::size_t i = 0; i < limits_.worker_threads; ++i) {
    workers_.emplace_back([this] { worker_loop(); });
  }
  std::vector<std::unique_ptr<Connection>> idle;
  std::vector<pollfd> fds;
  std::vector<std::unique_ptr<Connection>> returned;
  while (!stopping_) {
    {
      std::lock_guard lock(mutex_);
      returned.swap(parked_);
    }
    for (auto& c : returned) {
      // Bytes of the next request already read into user space raise no POLLIN: look now, so a
      // partial one gets its deadline (and a complete one goes straight back to a worker).
      if (c->stream.has_buffered() && ready_for_worker(*c)) {
        hand_to_worker(std::move(c));
      } else {
        idle.push_back(std::move(c));
      }
    }
    returned.clear();
    fds.clear();
    const bool accepting = Clock::now() >= accept_paused_until_;
    fds.push_back({accepting ? listen_fd_ : -1, POLLIN, 0});  // poll() skips a negative fd
    fds.push_back({wake_fd_, POLLIN, 0});
    auto next_deadline = accepting ? Clock::now() + std::chrono::seconds(60) : accept_paused_until_;
    for (const auto& c : idle) {
      // POLLRDHUP: a peer's EOF raises POLLIN whatever the low-water mark, and the peek still
      // finds the bytes before it, so a request cut short must be told from one still coming.
      fds.push_back({c->stream.fd(), POLLIN | POLLRDHUP, 0});
      next_deadline = std::min(next_deadline, c->partial ? c->request_deadline : c->idle_deadline);
    }
    const int r = ::poll(fds.data(), fds.size(), poll_timeout_ms(next_deadline));
    if (r < 0 && errno != EINTR) break;
    if (fds[1].revents != 0) {
      std::uint64_t value = 0;
      [[maybe_unused]] const ssize_t n = ::read(wake_fd_, &value, sizeof value);
    }
    const auto now = Clock::now();
    std::vector<std::unique_ptr<Connection>> still_idle;
    still_idle.reserve(idle.size());
    for (std::size_t i = 0; i < idle.size(); ++i) {
      Connection& conn = *idle[i];
      const short revents = r > 0 ? fds[i + 2].revents : short{0};
      const bool probe = revents != 0;
      if (probe && ready_for_worker(conn)) {
        hand_to_worker(std::move(idle[i]));
      } else if ((revents & (POLLRDHUP | POLLHUP | POLLERR)) != 0) {
        // The client closed (or reset) mid-request: the rest can never come, and nobody reads
        // an answer.
        close_connection(std::move(idle[i]), false);
      } else if (conn.partial && now >= conn.request_deadline) {
        // A slowloris or a slow body: answered here, without ever holding a worker.
        time_out(std::move(idle[i]));
      } else if (!conn.partial && now >= conn.idle_deadline) {
        ++counters_.idle_closed;
        close_connection(std::move(idle[i]), false);
      } else {
        still_idle.push_back(std::move(idle[i]));
      }
    }
    idle.swap(still_idle);
    if (r > 0 && fds[0].revents != 0) accept_ready(idle);
  }
  // Stop: no more accepts; idle connections are closed; workers finish what they hold. (Also
  // after a failed poll(): event streams must see the stop, or the join below would wait.)
  request_stop();
  ::close(listen_fd_);
  listen_fd_ = -1;
  for (auto& c : idle) close_connection(std::move(c), false);
  idle.clear();
  {
    std::lock_guard lock(mutex_);
    workers_exit_ = true;
  }
  work_ready_.notify_all();
  for (auto& t : workers_) t.join();
  workers_.clear();
  std::lock_guard lock(mutex_);
  for (auto& c : parked_) close_connection(std::move(c), false);
  parked_.clear();
}

void ConnectionServer::worker_loop() {
  tls_worker = true;
  for (;;) {
    std::unique_ptr<Connection> conn;
    {
      std::unique_lock lock(mutex_);
      work_ready_.wait(lock, [&] { return workers_exit_ || !work_.empty(); });
      if (work_.empty()) return;  // exit only once the queue is drained
      conn = std::move(work_.front());
      work_.pop_front();
    }
    serve_connection(std::move(conn));
  }
}

void ConnectionServer::serve_connection(std::unique_ptr<Connection> conn) {
  conn->stream.begin_request();
  const bool last = stopping_ || conn->requests + 1 >= limits_.keep_alive_max_requests;
  bool client_closes = false;
  bool ok = false;
  conn->request_parsed = false;
  const SetupRequest setup = [this, &conn](httplib::Request& req) {
    conn->request_parsed = true;
    if (setup_request_) setup_request_(req);
  };
  tls_connection = conn.get();
  try {
    ok = serve_one_request(conn->stream, last, client_closes, setup);
  } catch (const std::exception& e) {
    // Outside routing (e.g. in a content provider): httplib does not catch these.
    if (error_log_) error_log_(3, std::string("request failed: ") + e.what());
  } catch (...) {
    if (error_log_) error_log_(3, "request failed");
  }
  tls_connection = nullptr;
  ++conn->requests;
  if (conn->stream.rejected() && refused_) {
    refused_({conn->stream.rejected_status(), conn->stream.rejected_code(), conn->stream.peer(),
              conn->stream.rejected_reason()});
  }
  // httplib's own judgement compares "close" and "Keep-Alive" exactly; connection options
  // are case-insensitive.
  if (conn->request_parsed) client_closes = asks_to_close(conn->stream.head());
  const bool reply_then_close =
      conn->close_after_reply || conn->stream.rejected() || !conn->request_parsed;
  if (!ok || last || client_closes || reply_then_close || stopping_) {
    close_connection(std::move(conn), reply_then_close);
    return;
  }
  // Back to the poll thread even with the next request buffered: it is handed on only once
  // whole, body included, as any other.
  conn->idle_deadline = Clock::now() + limits_.keep_alive_timeout;
  park(std::move(conn));
}

}  // namespace magcal::web::detail
