#include "device_reader.hpp"

#include <unistd.h>

#include <boost/asio/buffer.hpp>
#include <boost/asio/error.hpp>

#include "log.hpp"
#include "serial_port.hpp"

namespace magcal::daemon {

namespace asio = boost::asio;

namespace {
// First reopen delay after a disconnect; doubles up to reconnect_max.
constexpr std::chrono::milliseconds kFirstBackoff{100};
}  // namespace

const char* to_string(SensorState state) {
  switch (state) {
    case SensorState::present:
      return "present";
    case SensorState::none:
      return "none";
    case SensorState::unknown:
      break;
  }
  return "unknown";
}

DeviceReader::DeviceReader(asio::io_context& io, DeviceConfig config, SessionStore& store)
    : io_(io),
      config_(std::move(config)),
      store_(store),
      stream_(io),
      reopen_timer_(io),
      detected_format_(config_.format) {}

DeviceReader::~DeviceReader() {
  close_port();
}

void DeviceReader::start() {
  try {
    const int fd = open_serial_port(config_.path, config_.baud);
    stream_.assign(fd);
  } catch (const SerialOpenError& error) {
    // A busy port is waited for like an absent one: exiting would only make systemd restart us
    // every RestartSec for as long as the other holder keeps it.
    {
      std::lock_guard lock(status_mutex_);
      error_ = error.what();
    }
    log::warning(std::string(error.what()) + (error.kind() == SerialOpenError::Kind::busy
                                                  ? "; waiting until it is free"
                                                  : "; waiting for the device"));
    last_logged_error_ = error.what();
    schedule_reopen();
    return;
  }
  {
    std::lock_guard lock(status_mutex_);
    connected_ = true;
    connected_at_ = Clock::now();
    error_.reset();
  }
  ever_connected_ = true;
  decoder_ = protocol::make_decoder(decoder_options());
  log::info("device " + config_.display_path + " open at " + std::to_string(config_.baud) +
            " baud");
  read_more();
}

void DeviceReader::close_port() {
  if (!stream_.is_open()) return;
  close_serial_port(stream_.release());  // release() cancels the pending read first
}

void DeviceReader::stop() {
  stopping_ = true;
  reopen_timer_.cancel();
  close_port();
  std::lock_guard lock(status_mutex_);
  connected_ = false;
  error_ = "stopping";
}

void DeviceReader::try_open() {
  if (stopping_) return;
  int fd = -1;
  try {
    fd = open_serial_port(config_.path, config_.baud);
  } catch (const SerialOpenError& error) {
    {
      std::lock_guard lock(status_mutex_);
      error_ = error.what();
    }
    if (last_logged_error_ != error.what()) {  // log changes, not every retry
      log::warning(error.what());
      last_logged_error_ = error.what();
    }
    schedule_reopen();
    return;
  }
  stream_.assign(fd);
  decoder_ = protocol::make_decoder(decoder_options());
  backoff_ = std::chrono::milliseconds(0);
  last_logged_error_.reset();
  {
    std::lock_guard lock(status_mutex_);
    connected_ = true;
    connected_at_ = Clock::now();
    if (ever_connected_) ++reconnects_;
    error_.reset();
  }
  log::info("device " + config_.display_path + (ever_connected_ ? " reconnected" : " connected"));
  ever_connected_ = true;
  read_more();
}

void DeviceReader::schedule_reopen() {
  if (stopping_) return;
  backoff_ = backoff_.count() == 0 ? kFirstBackoff : std::min(backoff_ * 2, config_.reconnect_max);
  backoff_ = std::min(backoff_, config_.reconnect_max);
  reopen_timer_.expires_after(backoff_);
  reopen_timer_.async_wait([this](const boost::system::error_code& error) {
    if (!error) try_open();
  });
}

void DeviceReader::read_more() {
  stream_.async_read_some(
      asio::buffer(buffer_),
      [this](const boost::system::error_code& error, std::size_t bytes) { on_read(error, bytes); });
}

void DeviceReader::on_read(const boost::system::error_code& error, std::size_t bytes) {
  if (error == asio::error::operation_aborted || stopping_) return;
  if (bytes > 0 && decoder_) {
    samples_.clear();
    const protocol::DecoderCounters before = decoder_->counters();
    decoder_->feed(buffer_.data(), bytes, samples_);
    const protocol::DecoderCounters& after = decoder_->counters();
    const auto now = Clock::now();
    // A reading (kept or an overflow) means a sensor; heartbeats alone mean none.
    SensorState sensor = SensorState::unknown;
    if (!samples_.empty() || after.overflow > before.overflow) {
      sensor = SensorState::present;
    } else if (after.heartbeats > before.heartbeats) {
      sensor = SensorState::none;
    }
    SensorState was = SensorState::unknown;
    {
      std::lock_guard lock(status_mutex_);
      current_counters_ = after;
      detected_format_ = decoder_->format();
      if (!samples_.empty()) last_frame_at_ = now;
      if (!samples_.empty() && samples_.back().chip) frame_chip_ = samples_.back().chip;
      was = sensor_;
      if (sensor != SensorState::unknown) sensor_ = sensor;
    }
    if (sensor == SensorState::none && was != SensorState::none)
      log::warning("device " + config_.display_path + ": bridge connected, no sensor");
    if (sensor == SensorState::present && was == SensorState::none)
      log::info("device " + config_.display_path + ": sensor found");
    if (!samples_.empty()) store_.add_samples(samples_, now);
  }
  if (error) {
    // EOF (a tty whose other side went away) or EIO (a pulled USB cable, a closed pty master).
    disconnect(error == asio::error::eof ? std::string("end of file (device gone)")
                                         : error.message());
    return;
  }
  read_more();
}

void DeviceReader::disconnect(const std::string& reason) {
  close_port();
  {
    std::lock_guard lock(status_mutex_);
    connected_ = false;
    base_counters_ = base_counters_ + current_counters_;
    current_counters_ = {};
    error_ = "disconnected: " + reason;
    sensor_ = SensorState::unknown;
  }
  decoder_.reset();
  log::warning("device " + config_.display_path + " disconnected: " + reason);
  last_logged_error_.reset();
  backoff_ = std::chrono::milliseconds(0);
  schedule_reopen();
}

protocol::DecoderOptions DeviceReader::decoder_options() const {
  protocol::DecoderOptions options;
  options.format = config_.format;
  options.chip = config_.chip;
  options.units = config_.units;
  options.text_units = config_.input_units;
  return options;
}

protocol::Units DeviceReader::sample_units() const {
  std::lock_guard lock(status_mutex_);
  return protocol::output_units(decoder_options(), detected_format_);
}

protocol::Chip DeviceReader::sample_chip() const {
  std::lock_guard lock(status_mutex_);
  return frame_chip_.value_or(config_.chip);
}

DeviceStatus DeviceReader::status() const {
  const auto now = Clock::now();
  std::lock_guard lock(status_mutex_);
  DeviceStatus status;
  status.path = config_.display_path;
  status.connected = connected_;
  status.format = protocol::to_string(detected_format_);
  status.chip = protocol::to_string(config_.chip);
  if (last_frame_at_)
    status.last_frame_age_s = std::chrono::duration<double>(now - *last_frame_at_).count();
  if (connected_) {
    const auto since =
        last_frame_at_ && *last_frame_at_ > connected_at_ ? *last_frame_at_ : connected_at_;
    status.stale = now - since > config_.stale_after;
  }
  status.reconnects = reconnects_;
  status.error = error_;
  status.sensor = sensor_;
  status.counters = base_counters_ + current_counters_;
  return status;
}

void DeviceReader::check_stale() {
  const DeviceStatus now = status();
  if (now.stale && !logged_stale_)
    log::warning("device " + config_.display_path + " is stale: no frame for " +
                 std::to_string(config_.stale_after.count()) + " ms");
  if (!now.stale && logged_stale_ && now.connected)
    log::info("device " + config_.display_path + " sends again");
  logged_stale_ = now.stale;
}

}  // namespace magcal::daemon
