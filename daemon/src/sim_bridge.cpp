#include "sim_bridge.hpp"

#include <fcntl.h>
#include <pty.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include "log.hpp"

namespace magcal::daemon {

namespace {
// With rate 0 ("as fast as possible") the timer tops the pty up this often.
constexpr std::chrono::milliseconds kFloodPeriod{2};
// Bytes generated ahead when flooding (the pty buffer is ~4 KiB).
constexpr std::size_t kFloodChunk = 4096;
// Frames are generated on their own schedule but written at most this often: a USB bridge
// batches too (the FTDI latency timer is 16 ms), and it halves the wake-ups at 160 Hz.
constexpr std::chrono::milliseconds kMinWritePeriod{10};
}  // namespace

SimBridge::SimBridge(boost::asio::io_context& io, const sim::SimOptions& options)
    : timer_(io), simulator_(options), count_(options.count) {
  if (!(options.rate_hz >= 0) || !std::isfinite(options.rate_hz))
    throw std::runtime_error("sim: bad rate");
  set_period();
  if (openpty(&master_fd_, &slave_fd_, nullptr, nullptr, nullptr) != 0)
    throw std::runtime_error(std::string("sim: openpty failed: ") + std::strerror(errno));
  for (int fd : {master_fd_, slave_fd_}) {
    struct termios tio {};
    if (tcgetattr(fd, &tio) == 0) {
      cfmakeraw(&tio);
      tcsetattr(fd, TCSANOW, &tio);
    }
    fcntl(fd, F_SETFD, FD_CLOEXEC);
  }
  fcntl(master_fd_, F_SETFL, fcntl(master_fd_, F_GETFL) | O_NONBLOCK);
  char name[128] = {};
  if (ptsname_r(master_fd_, name, sizeof name) != 0)
    throw std::runtime_error(std::string("sim: ptsname failed: ") + std::strerror(errno));
  slave_path_ = name;
}

SimBridge::~SimBridge() {
  if (slave_fd_ >= 0) ::close(slave_fd_);
  if (master_fd_ >= 0) ::close(master_fd_);
}

void SimBridge::start() {
  next_frame_at_ = std::chrono::steady_clock::now();
  schedule();
}

void SimBridge::stop() {
  stopped_ = true;
  timer_.cancel();
}

void SimBridge::set_period() {
  const double rate_hz = simulator_.options().rate_hz;
  rate_hz_ = rate_hz;
  period_ = rate_hz > 0 ? std::chrono::nanoseconds(std::llround(1e9 / rate_hz))
                        : std::chrono::nanoseconds(0);
}

void SimBridge::read_commands() {
  std::uint8_t buffer[256];
  std::vector<protocol::CommandFrame> frames;
  for (;;) {
    const ssize_t n = ::read(master_fd_, buffer, sizeof buffer);
    if (n <= 0) break;  // EAGAIN: nothing (more) written; EIO: no slave open right now
    commands_.feed(buffer, static_cast<std::size_t>(n), frames);
  }
  for (const protocol::CommandFrame& frame : frames) {
    const double rate_before = simulator_.options().rate_hz;
    simulator_.command(frame, pending_);
    if (simulator_.options().rate_hz != rate_before) set_period();
  }
}

void SimBridge::schedule() {
  if (stopped_) return;
  if (period_.count() > 0)
    timer_.expires_at(std::max(next_frame_at_, last_write_at_ + kMinWritePeriod));
  else
    timer_.expires_after(kFloodPeriod);
  timer_.async_wait([this](const boost::system::error_code& error) {
    if (!error) on_timer();
  });
}

void SimBridge::on_timer() {
  const auto now = std::chrono::steady_clock::now();
  last_write_at_ = now;
  read_commands();
  auto more = [&] { return !count_ || simulator_.frames_emitted() < *count_; };
  if (!simulator_.streaming()) {
    next_frame_at_ = now;  // stopped: no frames, and none owed when it starts again
  } else if (period_.count() > 0) {
    // Behind by more than a second (suspended, debugger): skip ahead instead of bursting.
    if (now - next_frame_at_ > std::chrono::seconds(1)) next_frame_at_ = now;
    while (next_frame_at_ <= now && more()) {
      if (pending_.size() < (1u << 20)) simulator_.next_frame(pending_);
      next_frame_at_ += period_;
    }
  } else {
    while (pending_.size() < kFloodChunk && more()) simulator_.next_frame(pending_);
  }
  write_pending();
  // Kept ticking while stopped too: a start command must be read.
  if (more() || !pending_.empty() || !simulator_.streaming()) schedule();
}

void SimBridge::write_pending() {
  while (!pending_.empty()) {
    const ssize_t n = ::write(master_fd_, pending_.data(), pending_.size());
    if (n < 0) {
      if (errno == EINTR) continue;
      if (errno != EAGAIN)
        log::warning(std::string("sim: write to pty failed: ") + std::strerror(errno));
      return;  // EAGAIN: the reader is behind; the rest waits for the next tick
    }
    pending_.erase(pending_.begin(), pending_.begin() + n);
  }
}

}  // namespace magcal::daemon
