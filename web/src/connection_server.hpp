// The connection layer under cpp-httplib 0.11.x. httplib parses requests and writes responses
// (through httplib_internals.hpp, the one file that reaches its internals), but its own accept
// loop is not used: in 0.11.4 every connection holds a pool thread from accept to close (an idle
// keep-alive or slowloris client holds one for its whole timeout), the request line and headers
// are read into memory with no size bound and no total deadline, and chunked or length-less
// request bodies bypass the payload limit. So this layer owns the sockets:
//  - one poll() thread accepts and parks connections; a connection goes to a worker only once its
//    request line, headers and body (as its Content-Length frames it, within the body limit) are
//    complete in the socket buffer (peeked with MSG_PEEK, woken by SO_RCVLOWAT as more arrives),
//    so idle, slowloris and slow-body connections cost no worker;
//  - ConnectionStream (the httplib::Stream handed to process_request) caps the request line and
//    headers in bytes and lines (each line, and all together), refuses control bytes in them and
//    gives them one total deadline, answering 400/414/431/408 itself,
//    and keeps Range header lines from httplib, which would act on them before any hook of ours;
//  - request bodies are read by the router through read_body(), never by httplib.
//
// Who owns a Connection. Exactly one std::unique_ptr owns it at any time, and only the thread that
// holds that pointer touches the object:
//  - the poll thread, from accept until it is ready for a worker (its `idle` list) and again
//    from the moment it takes it out of parked_;
//  - the queue work_ and the list parked_, under mutex_, between threads (nobody touches the
//    object while it sits there);
//  - one worker, from popping it off work_ until it parks it or closes it.
// The only raw pointer is the worker's thread-local current_connection(), set around one
// process_request() call of the connection that worker owns, reset before the worker lets go.
// Whoever owns it last destroys it and then closes its socket (close_connection()), so a peer's
// EOF means the object is gone; run() destroys what is left in idle and parked_ only after every
// worker has been joined.
#pragma once

#include <sys/types.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include <httplib.h>

#include "httplib_internals.hpp"
#include "magcal/web/http_errors.hpp"

namespace magcal::web::detail {

using Clock = std::chrono::steady_clock;

// The line limits httplib 0.11.4 was compiled with: it refuses a longer request line with a bare
// 414 and a longer header line as a malformed request (400), before our limits. The stream
// refuses such a line first, saying which limit. A line counts with its CRLF.
constexpr std::size_t kMaxRequestLineBytes = CPPHTTPLIB_REQUEST_URI_MAX_LENGTH;
constexpr std::size_t kMaxHeaderLineBytes = CPPHTTPLIB_HEADER_MAX_LENGTH;

struct ConnectionLimits {
  std::size_t worker_threads = 8;
  std::size_t max_connections = 256;
  std::size_t max_queued = 256;  // connections waiting for a worker; more get 503
  std::size_t max_header_bytes = 16 * 1024;
  std::size_t max_header_lines = 100;
  std::size_t max_body_bytes = 64 * 1024;  // a body up to this is held for before a worker
  std::size_t keep_alive_max_requests = 100;
  std::chrono::milliseconds header_timeout{5000};  // whole request line + headers
  std::chrono::milliseconds read_timeout{5000};    // each read of a body
  std::chrono::milliseconds write_timeout{5000};   // the client takes no byte of a reply for this
  std::chrono::milliseconds reply_timeout{30000};  // a whole reply (not /events) to a slow reader
  std::chrono::milliseconds keep_alive_timeout{5000};
};

// Counters an operator reads first; all monotonic except the gauges marked so.
struct ConnectionCounters {
  std::atomic<std::uint64_t> accepted{0};
  std::atomic<std::uint64_t> refused_too_many{0};  // over max_connections: closed at once
  std::atomic<std::uint64_t> refused_busy{0};      // worker queue full: 503
  std::atomic<std::uint64_t> header_too_large{0};  // 414/431 answered by the stream
  std::atomic<std::uint64_t> header_timeout{0};    // 408 answered by the stream
  std::atomic<std::uint64_t> header_bare_lf{0};    // 400 answered by the stream
  std::atomic<std::uint64_t> header_control{0};    // 400: a control byte in the head
  std::atomic<std::uint64_t> body_timeout{0};      // 408: the body did not arrive in time
  std::atomic<std::uint64_t> idle_closed{0};       // keep-alive timeout
  // accept() failed for lack of descriptors or kernel memory: the listener rests 100 ms
  std::atomic<std::uint64_t> accept_pauses{0};
  std::atomic<bool> accept_paused{false};  // gauge: the last accept() failed so
  std::atomic<std::int64_t> open{0};       // gauge
};

// How a write of a reply ended.
enum class SendEnd {
  sent,           // every byte
  stalled,        // the client took no byte for the reply's stall bound
  past_deadline,  // the reply was not done within reply_timeout
  stopped,        // the server stops and the client was not reading
  peer_gone,      // the client reset or closed the connection
};

// How much of what a connection handed the kernel its peer has taken (acknowledged): what send()
// took minus what the kernel still holds (SIOCOUTQ). A stall bound counts from since().
class PeerProgress {
 public:
  void start(Clock::time_point now) { since_ = now; }
  void handed(std::size_t bytes, Clock::time_point now) {
    handed_ += bytes;
    since_ = now;
  }
  // Reads the kernel's queue of `fd`: if the peer took bytes since the last look, since() = now.
  void look(int fd, Clock::time_point now);
  // The last time the peer took bytes, send() took some, or start().
  Clock::time_point since() const { return since_; }

 private:
  std::size_t handed_ = 0;  // bytes send() took, over the connection's life
  std::size_t taken_ = 0;   // of those, acknowledged by the peer at the last look
  Clock::time_point since_ = Clock::now();
};

// The httplib::Stream of one connection: buffered reads with limits, writes with a timeout.
class ConnectionStream final : public httplib::Stream {
 public:
  ConnectionStream(int fd, const ConnectionLimits& limits, int stop_fd,
                   ConnectionCounters& counters);

  bool is_readable() const override;
  bool is_writable() const override;
  ssize_t read(char* ptr, size_t size) override;
  ssize_t write(const char* ptr, size_t size) override;
  void get_remote_ip_and_port(std::string& ip, int& port) const override;
  void get_local_ip_and_port(std::string& ip, int& port) const override;
  socket_t socket() const override { return fd_; }

  // Starts the header phase of the next request (byte/line budget, deadline from now).
  void begin_request();
  // Reads exactly `length` body bytes (each read waits at most read_timeout). False on
  // timeout, EOF or stop; the connection must then be closed.
  bool read_body(std::size_t length, std::string& out);
  bool has_buffered() const { return read_pos_ < read_len_; }
  std::string_view buffered() const { return {buffer_ + read_pos_, read_len_ - read_pos_}; }
  // The request line and headers of this request as read (httplib drops some header lines).
  std::string_view head() const { return head_; }
  // The reply now being written may take longer than reply_timeout (an event stream, a streamed
  // download); it is still reset once the client takes no byte of it for `stall_timeout`.
  void allow_unbounded_reply(std::chrono::milliseconds stall_timeout) {
    unbounded_reply_ = true;
    stall_timeout_ = stall_timeout;
  }
  // Writes a whole reply the layer makes itself (408/414/431/503), giving up once the client
  // takes no byte of it for `stall`.
  void send_direct(std::string_view reply, std::chrono::milliseconds stall);
  // Timed out or reset: abort the socket.
  bool write_failed() const { return write_end_ != SendEnd::sent; }
  // Why this request's reply was reset, for the log with its syslog priority; nullopt if not.
  struct LogLine {
    int priority;
    std::string text;
  };
  std::optional<LogLine> write_failure() const;
  // True once the stream has answered (400/414/431/408) and the connection is to be closed.
  bool rejected() const { return rejected_status_ != 0; }
  int rejected_status() const { return rejected_status_; }
  std::string_view rejected_code() const { return rejected_code_; }
  const std::string& rejected_reason() const { return rejected_reason_; }
  // "127.0.0.1:41234", for log lines.
  std::string peer() const;
  int fd() const { return fd_; }

 private:
  enum class Phase {
    headers,  // reading the request line and headers for httplib: limits apply
    body,     // read_body() is reading a body of known length
  };
  enum class Wait { ready, timeout, stopped, error };
  // Waits until the socket is readable (or `until`); also wakes on the server's stop.
  Wait wait_readable(Clock::time_point until) const;
  ssize_t fill();  // one recv() into the buffer
  // read() of the header phase without the Range filter, and of a body.
  ssize_t read_raw(char* ptr, size_t size);
  // Takes one byte of the head into released_ (what httplib may read), or holds or drops it.
  void filter_head_byte(char c);
  void reject(HttpError error, std::string_view message = {});  // empty: the row's message

  int fd_;
  int stop_fd_;
  const ConnectionLimits& limits_;
  ConnectionCounters& counters_;
  Phase phase_ = Phase::headers;
  Clock::time_point header_deadline_;
  std::size_t header_bytes_ = 0;  // consumed in this request's header phase
  std::size_t header_lines_ = 0;
  std::size_t line_bytes_ = 0;  // of the line being read, so far
  std::string head_;            // what this request's header phase read (at most max_header_bytes)
  // Range header lines never reach httplib: 0.11.4 parses Range before any hook of ours, then
  // slices the reply or answers a malformed one 416, and we ignore Range. A header line's first
  // bytes are held while they may still spell "Range:"; such a line is dropped whole.
  enum class HeadLine {
    passing,     // the request line, or a header line that is not Range: given as read
    line_start,  // a line has just begun
    holding,     // held_ is a prefix of "range:" (case-insensitive)
    dropping,    // a Range line: skipped up to its LF
  };
  HeadLine head_line_ = HeadLine::passing;
  std::string held_;
  std::string released_;     // bytes of the head httplib has not read yet
  int rejected_status_ = 0;  // the status the stream answered with, 0 = none
  std::string_view rejected_code_;
  std::string rejected_reason_;
  std::optional<Clock::time_point> reply_deadline_;  // from the reply's first write
  bool unbounded_reply_ = false;
  std::chrono::milliseconds stall_timeout_{};  // of this request's reply (write_timeout or longer)
  PeerProgress progress_;
  SendEnd write_end_ = SendEnd::sent;  // of this request's last write
  std::size_t reply_bytes_ = 0;        // of this request's reply written so far
  char buffer_[4096];
  std::size_t read_pos_ = 0;
  std::size_t read_len_ = 0;
};

struct Connection {
  Connection(int fd, const ConnectionLimits& limits, int stop_fd, ConnectionCounters& counters)
      : stream(fd, limits, stop_fd, counters) {}
  ConnectionStream stream;
  std::size_t requests = 0;        // served on this connection
  bool close_after_reply = false;  // set by the router: unread body, refused request
  // httplib parsed this request's line and headers (its setup hook ran). A request it refused as
  // malformed leaves its remaining bytes unparsed; read on, they would run as the next request.
  bool request_parsed = false;
  Clock::time_point idle_deadline;     // while parked with nothing received: close then
  bool partial = false;                // parked with part of a request received
  bool awaiting_body = false;          // partial: the head is in, its body is not yet
  Clock::time_point request_deadline;  // while partial: 408 then
  bool raised_lowat = false;           // SO_RCVLOWAT is above 1
};

// httplib::Server with our own listener, poll loop and worker pool (see the file comment).
class ConnectionServer : public HttplibCore {
 public:
  using SetupRequest = HttplibCore::SetupRequest;
  // A request the layer refused with a reply of its own (400/408/414/431/503), or a connection
  // it closed unanswered (status 0): for the HTTP counters and the log.
  struct Refusal {
    int status;
    std::string_view code;  // the error code of the reply, or what the closed connection was
    std::string peer;
    std::string reason;
  };
  using RefusalObserver = std::function<void(const Refusal&)>;

  explicit ConnectionServer(ConnectionLimits limits);
  ~ConnectionServer() override;
  ConnectionServer(const ConnectionServer&) = delete;
  ConnectionServer& operator=(const ConnectionServer&) = delete;

  // Binds and listens; returns the port. Throws std::runtime_error.
  int bind_listener(const std::string& host, int port);
  // Accepts and serves until request_stop(); then closes idle connections and joins workers.
  void run();
  void request_stop();
  bool stopping() const { return stopping_.load(); }

  void set_setup_request(SetupRequest fn) { setup_request_ = std::move(fn); }
  void set_refusal_observer(RefusalObserver fn) { refused_ = std::move(fn); }
  // Lines about requests that failed outside routing and replies reset (ServerOptions::log),
  // with their syslog priority.
  void set_error_log(std::function<void(int priority, const std::string& line)> fn) {
    error_log_ = std::move(fn);
  }

  ConnectionCounters& counters() { return counters_; }
  const ConnectionLimits& limits() const { return limits_; }

  // The connection whose request the calling worker thread is handling (nullptr elsewhere).
  static Connection* current_connection();
  // True on a worker thread of a server (stop() must not wait there).
  static bool on_worker_thread();

 private:
  void worker_loop();
  void serve_connection(std::unique_ptr<Connection> conn);
  void park(std::unique_ptr<Connection> conn);  // back to the poll thread
  void dispatch(std::unique_ptr<Connection> conn);
  void close_connection(std::unique_ptr<Connection> conn, bool linger);
  void accept_ready(std::vector<std::unique_ptr<Connection>>& idle);
  // Poll thread: true when the connection is ready for a worker (head and body complete, a head
  // the stream refuses, EOF or error); otherwise it stays parked, woken again when more bytes
  // than now (or the rest of the body) have arrived.
  bool ready_for_worker(Connection& conn);
  void hand_to_worker(std::unique_ptr<Connection> conn);  // resets the parking state, dispatches
  void wake();
  // Poll thread: answers a parked request itself (408) and closes its connection.
  void time_out(std::unique_ptr<Connection> conn);

  ConnectionLimits limits_;
  ConnectionCounters counters_;
  int listen_fd_ = -1;
  int wake_fd_ = -1;  // eventfd: new parked connections (drained by the poll thread)
  int stop_fd_ = -1;  // eventfd: written once on stop, never drained, so every poll wakes
  std::atomic<bool> stopping_{false};
  std::string peek_buffer_;                  // poll thread only
  Clock::time_point accept_paused_until_{};  // out of descriptors: accept again after this
  SetupRequest setup_request_;
  RefusalObserver refused_;
  std::function<void(int priority, const std::string& line)> error_log_;

  std::mutex mutex_;
  std::condition_variable work_ready_;
  std::deque<std::unique_ptr<Connection>> work_;     // readable, waiting for a worker
  std::vector<std::unique_ptr<Connection>> parked_;  // from workers, to the poll thread
  bool workers_exit_ = false;
  std::vector<std::thread> workers_;
};

}  // namespace magcal::web::detail
