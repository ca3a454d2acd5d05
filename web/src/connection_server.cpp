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
  rejected_status_ = http_error(error).status;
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
      if (header_lines_ == 0) {
        reject(HttpError::uri_too_long);
      } else {
        reject(HttpError::headers_too_large, "request headers too large or too many");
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
    const char before = head_.empty() ? '\0' : head_.back();
    header_bytes_ += n;
    head_.append(ptr, n);
    header_lines_ += static_cast<std::size_t>(std::count(ptr, ptr + n, '\n'));
    if (has_bare_lf({ptr, n}, before)) {
      ++counters_.header_bare_lf;
      reject(HttpError::bad_request,
             "a line of the request head ends in LF without CR (CRLF needed)");
      return -1;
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
  if (direct_reply_) direct_reply_(http_error(HttpError::busy).status);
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
  if (buffered.find(kHeaderEnd) != std::string_view::npos) return true;
  peek_buffer_.resize(limits_.max_header_bytes + kHeaderEnd.size());
  const ssize_t n = ::recv(fd, peek_buffer_.data(), peek_buffer_.size(), MSG_PEEK | MSG_DONTWAIT);
  if (n == 0) return true;  // EOF: the worker reads it and closes
  if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) return true;  // error
  const std::size_t kernel_bytes = n > 0 ? static_cast<std::size_t>(n) : 0;
  std::string_view peeked(peek_buffer_.data(), kernel_bytes);
  // The terminator may straddle the user-space buffer and the socket buffer.
  std::string joined;
  if (!buffered.empty()) {
    joined.reserve(buffered.size() + kernel_bytes);
    joined.append(buffered).append(peeked);
    peeked = joined;
  }
  if (peeked.find(kHeaderEnd) != std::string_view::npos) return true;
  if (peeked.size() >= limits_.max_header_bytes) return true;  // the worker answers 414/431
  if (has_bare_lf(peeked, '\0')) return true;                  // the worker answers 400
  // Incomplete: wake again only when more than what is there now has arrived.
  set_receive_low_water(fd, kernel_bytes + 1);
  conn.raised_lowat = true;
  if (!conn.partial) {
    conn.partial = true;
    conn.request_deadline = Clock::now() + limits_.header_timeout;
  }
  return false;
}

void ConnectionServer::hand_to_worker(std::unique_ptr<Connection> conn) {
  if (conn->raised_lowat) set_receive_low_water(conn->stream.fd(), 1);
  conn->raised_lowat = false;
  conn->partial = false;
  dispatch(std::move(conn));
}

void ConnectionServer::accept_ready(std::vector<std::unique_ptr<Connection>>& idle) {
  for (;;) {
    const int fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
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
      fds.push_back({c->stream.fd(), POLLIN, 0});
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
      const bool probe = r > 0 && fds[i + 2].revents != 0;
      if (probe && ready_for_worker(conn)) {
        hand_to_worker(std::move(idle[i]));
      } else if (conn.partial && now >= conn.request_deadline) {
        // A slowloris: answered here, without ever holding a worker.
        ++counters_.header_timeout;
        const std::string reply =
            direct_response(HttpError::request_timeout, "request headers not received in time");
        conn.stream.send_direct(reply, std::chrono::milliseconds(50));
        if (direct_reply_) direct_reply_(http_error(HttpError::request_timeout).status);
        close_connection(std::move(idle[i]), false);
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
  for (;;) {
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
    if (conn->stream.rejected() && direct_reply_) direct_reply_(conn->stream.rejected_status());
    const bool reply_then_close =
        conn->close_after_reply || conn->stream.rejected() || !conn->request_parsed;
    if (!ok || last || client_closes || reply_then_close || stopping_) {
      close_connection(std::move(conn), reply_then_close);
      return;
    }
    if (conn->stream.buffered().find(kHeaderEnd) != std::string_view::npos) {
      continue;  // a pipelined request is already here; a partial one waits parked
    }
    conn->idle_deadline = Clock::now() + limits_.keep_alive_timeout;
    park(std::move(conn));
    return;
  }
}

}  // namespace magcal::web::detail
