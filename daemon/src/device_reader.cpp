#include "device_reader.hpp"

#include <unistd.h>

#include <cstdio>

#include <boost/asio/buffer.hpp>
#include <boost/asio/error.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/write.hpp>

#include "log.hpp"
#include "magcal/enum_names.hpp"
#include "serial_port.hpp"
#include "utc_time.hpp"

namespace magcal::daemon {

namespace asio = boost::asio;

namespace {
// First reopen delay after a disconnect; doubles up to reconnect_max.
constexpr std::chrono::milliseconds kFirstBackoff{100};
// identify at connect: a bridge answers in a few ms (~3 ms on the simulated AVR at 115200
// baud), but an Arduino resets when its port is opened and sits in its bootloader for 1-2 s,
// deaf. So identify is asked again after each silent second, and a bridge that sent frames and
// left kIdentifyAttempts identifies unanswered is taken as one without commands. One that sent
// nothing all that time (its board powered up later than its USB cable) may be still off: it
// is asked again at its first frame.
constexpr std::chrono::milliseconds kIdentifyTimeout{1000};
constexpr int kIdentifyAttempts = 5;
// At most this many commands wait at once; more are refused (a client flooding the API must
// not grow the table without bound).
constexpr std::size_t kMaxPending = 16;
// Bytes of unanswered commands the bridge can hold: its receive ring keeps one byte less than
// its size, and drops what comes beyond while the sketch is busy (a self-test blocks ~40 ms).
// Commands past this wait here, in order, until an ack or a timeout makes room.
constexpr std::size_t kBridgeRxBytes = MAGCAL_BRIDGE_RX_BUFFER - 1;
static_assert(MAGCAL_COMMAND_MAX_SIZE <= kBridgeRxBytes);
// Gain changes listed per connection and sensor, the newest kept: a bridge flapping its range for
// days must not grow /device without bound.
constexpr std::size_t kMaxGainChanges = 16;

// "1 (hmc5883l, ±1.3 Ga)": a gain code with its chip's full scale, when the frame names a chip.
std::string gain_text(const std::optional<protocol::Chip>& chip, std::uint8_t gain_code) {
  std::string text = std::to_string(gain_code);
  if (!chip) return text;
  text += " (" + std::string(protocol::to_string(*chip));
  if (const auto range = protocol::range_gauss(*chip, gain_code)) {
    char scale[32];
    std::snprintf(scale, sizeof scale, ", ±%g Ga", *range);
    text += scale;
  }
  return text + ")";
}

}  // namespace

constexpr EnumName<SensorState> kSensorStateNames[] = {{SensorState::present, "present"},
                                                       {SensorState::none, "none"},
                                                       {SensorState::unknown, "unknown"}};

const char* to_string(SensorState state) {
  return name_of(kSensorStateNames, state, "unknown");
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

std::optional<std::string> DeviceReader::start() {
  try {
    const int fd = open_serial_port(config_.path, config_.baud);
    stream_.assign(fd);
  } catch (const SerialOpenError& error) {
    if (error.kind() == SerialOpenError::Kind::not_a_port) return error.what();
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
    return std::nullopt;
  }
  {
    std::lock_guard lock(status_mutex_);
    connected_ = true;
    ++connection_;
    connected_at_ = Clock::now();
    error_.reset();
    refused_ = {};
    sensor_losses_ = 0;
    last_heard_at_.reset();
    silences_ = 0;
  }
  ever_connected_ = true;
  decoder_ = protocol::make_decoder(decoder_options());
  log::info("device " + config_.display_path + " open at " + std::to_string(config_.baud) +
            " baud");
  read_more();
  ask_identify();
  return std::nullopt;
}

void DeviceReader::close_port() {
  if (!stream_.is_open()) return;
  close_serial_port(stream_.release());  // release() cancels the pending read first
}

void DeviceReader::stop() {
  stopping_ = true;
  reopen_timer_.cancel();
  fail_pending(CommandResult::Outcome::stopping);
  close_port();
  {
    std::lock_guard lock(status_mutex_);
    connected_ = false;
    error_ = "stopping";
  }
  // The commands still on their way to the I/O thread: it may never run them now.
  std::map<std::uint64_t, std::promise<CommandResult>> unstarted;
  {
    std::lock_guard lock(requests_mutex_);
    requests_closed_ = true;
    unstarted.swap(requests_);
  }
  CommandResult stopped;
  stopped.outcome = CommandResult::Outcome::stopping;
  for (auto& [id, promise] : unstarted) promise.set_value(stopped);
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
    ++connection_;
    connected_at_ = Clock::now();
    if (ever_connected_) ++reconnects_;
    error_.reset();
    refused_ = {};
    sensor_losses_ = 0;
    last_heard_at_.reset();
    silences_ = 0;
  }
  log::info("device " + config_.display_path + (ever_connected_ ? " reconnected" : " connected"));
  ever_connected_ = true;
  read_more();
  ask_identify();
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
    acks_.clear();
    samples_.clear();
    const protocol::DecoderCounters before = decoder_->counters();
    if (decoder_->format() == protocol::Format::binary) {
      // The binary framer passes over acks itself (their second sync byte is 5B, not 5A), and
      // the parser's holding back of a byte that may begin one would delay a frame ending in A5.
      ack_parser_.feed(buffer_.data(), bytes, acks_);
      decoder_->feed(buffer_.data(), bytes, samples_);
    } else {
      // Text, or not yet known: acks are taken out first, as a text decoder would count their
      // bytes as bad lines and glue their tail onto the next line, losing that sample.
      sample_bytes_.clear();
      ack_parser_.feed(buffer_.data(), bytes, acks_, sample_bytes_);
      if (!sample_bytes_.empty())
        decoder_->feed(sample_bytes_.data(), sample_bytes_.size(), samples_);
      // An answer is a binary bridge's (auto, undecided: decides binary; a text sample of this
      // read decided first).
      if (!acks_.empty()) decoder_->note_ack();
      // Found binary in this read: what the parser holds may end a frame, and from the next
      // read on the decoder gets every byte.
      const auto held = ack_parser_.held();
      if (decoder_->format() == protocol::Format::binary && !held.empty())
        decoder_->feed(held.data(), held.size(), samples_);
    }
    if (!samples_.empty() && units_refused()) samples_.clear();
    const protocol::DecoderCounters& after = decoder_->counters();
    const auto now = Clock::now();
    // A reading (kept or an overflow) means a sensor; heartbeats alone mean none.
    SensorState sensor = SensorState::unknown;
    if (!samples_.empty() || after.overflow > before.overflow) {
      sensor = SensorState::present;
    } else if (after.heartbeats > before.heartbeats) {
      sensor = SensorState::none;
    }
    // Anything the bridge sent that was more than noise.
    const bool heard = !acks_.empty() || after.frames_ok > before.frames_ok ||
                       after.overflow > before.overflow || after.heartbeats > before.heartbeats ||
                       after.lines_ignored > before.lines_ignored;
    SensorState was = SensorState::unknown;
    bool silent = false;
    bool ask_again = false;
    {
      std::lock_guard lock(status_mutex_);
      if (heard) {
        // Read under the lock, so unit_epoch() never sees a silence this read then undoes.
        const auto heard_at = Clock::now();
        silent = last_heard_at_ && heard_at - *last_heard_at_ > kSilentAfter;
        if (silent) ++silences_;
        last_heard_at_ = heard_at;
      }
      current_counters_ = after;
      // Every byte read, acks too, also while they are taken out of the decoder's stream.
      current_counters_.bytes_in = ack_parser_.counters().bytes_in;
      detected_format_ = decoder_->format();
      if (!samples_.empty()) last_frame_at_ = now;
      // Lines are refused only in text: auto found binary (a bridge sending heartbeats, whose
      // bytes were bad lines to the text decoders until then) ends it as a sample does.
      if (!samples_.empty() || detected_format_ == protocol::Format::binary) {
        refused_ = {};
      } else if (after.bad_lines > before.bad_lines) {
        const protocol::BadLines bad = decoder_->bad_lines();
        // The stream's first bad line is this read's first when none came before it.
        if (refused_.lines == 0) {
          refused_.first = before.bad_lines == 0 ? bad.first : bad.last;
          ++refused_episodes_;
        }
        refused_.last = bad.last;
        refused_.lines += after.bad_lines - before.bad_lines;
      }
      if (!samples_.empty() && samples_.back().chip) frame_chip_ = samples_.back().chip;
      // What the frames say is behind the bridge now: heartbeats none, readings their chip. An
      // answer naming another was given before a sensor swap: not shown, nor patched by gains.
      std::optional<std::optional<protocol::Chip>> frames_say;
      if (sensor == SensorState::none) {
        frames_say.emplace();
      } else if (!samples_.empty() && samples_.back().chip) {
        frames_say = samples_.back().chip;
      }
      if (frames_say && identity_ && identity_->chip != *frames_say) {
        identity_.reset();
        if (!identify_asking_ && identify_asked_for_ != frames_say) {
          identify_asked_for_ = frames_say;
          ask_again = true;
        }
      }
      was = sensor_;
      if (sensor == SensorState::none && sensor_ != SensorState::none) ++sensor_losses_;
      if (sensor != SensorState::unknown) sensor_ = sensor;
    }
    if (sensor == SensorState::none && was != SensorState::none)
      log::warning("device " + config_.display_path + ": bridge connected, no sensor");
    if (sensor == SensorState::present && was == SensorState::none)
      log::info("device " + config_.display_path + ": sensor found");
    if (silent)
      log::warning("device " + config_.display_path + ": the bridge sent nothing for over " +
                   std::to_string(kSilentAfter.count()) + " ms, connected all along");
    if (!samples_.empty()) {
      track_gain(samples_);
      store_.add_samples(samples_, protocol::output_units(decoder_options(), decoder_->format()),
                         now);
    }
    if (!acks_.empty()) on_acks(acks_);
    if (heard && identify_when_heard_) {
      identify_when_heard_ = false;
      ask_again = !identify_asking_;
    }
    if (ask_again) ask_identify();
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
  fail_pending(CommandResult::Outcome::disconnected);
  close_port();
  ack_parser_ = {};
  last_gain_.reset();
  last_chip_.reset();
  identify_asking_ = false;
  identify_when_heard_ = false;
  identify_asked_for_.reset();
  logged_units_refusal_ = false;
  {
    std::lock_guard lock(status_mutex_);
    connected_ = false;
    // What this connection's device said of itself: another one may be plugged in at the path,
    // and its format is detected anew (the next connection's decoder starts from --format).
    identity_.reset();
    frame_chip_.reset();
    gain_changes_.clear();
    detected_format_ = config_.format;
    commands_unanswered_ = false;
    base_counters_ = base_counters_ + current_counters_;
    current_counters_ = {};
    error_ = "disconnected: " + reason;
    refused_ = {};
    sensor_ = SensorState::unknown;
  }
  decoder_.reset();
  log::warning("device " + config_.display_path + " disconnected: " + reason);
  last_logged_error_.reset();
  backoff_ = std::chrono::milliseconds(0);
  schedule_reopen();
}

protocol::DecoderOptions decoder_options(const DeviceConfig& config) {
  protocol::DecoderOptions options;
  options.format = config.format;
  options.chip = config.chip;
  options.units = config.units;
  options.text_units = config.input_units;
  return options;
}

bool DeviceReader::units_refused() {
  const auto refusal = protocol::units_refusal(decoder_options(), decoder_->format());
  if (!refusal) return false;
  const std::string reason = "the device sends " +
                             std::string(protocol::to_string(decoder_->format())) +
                             ", whose samples are refused: " + *refusal;
  {
    std::lock_guard lock(status_mutex_);
    error_ = reason;
  }
  if (!logged_units_refusal_) log::error("device " + config_.display_path + ": " + reason);
  logged_units_refusal_ = true;
  return true;
}

protocol::Units DeviceReader::sample_units() const {
  std::lock_guard lock(status_mutex_);
  return protocol::output_units(decoder_options(), detected_format_);
}

protocol::Format DeviceReader::sample_format() const {
  std::lock_guard lock(status_mutex_);
  return detected_format_;
}

ChipInUse DeviceReader::chip_in_use() const {
  if (frame_chip_) return {*frame_chip_, ChipSource::device};
  if (identity_ && identity_->chip) return {*identity_->chip, ChipSource::device};
  return {config_.chip, config_.chip_source};
}

ChipInUse DeviceReader::sample_chip() const {
  std::lock_guard lock(status_mutex_);
  return chip_in_use();
}

DeviceStatus DeviceReader::status() const {
  const auto now = Clock::now();
  std::lock_guard lock(status_mutex_);
  DeviceStatus status;
  status.path = config_.display_path;
  status.connected = connected_;
  status.format = protocol::to_string(detected_format_);
  status.chip = protocol::to_string(chip_in_use().chip);
  if (last_frame_at_)
    status.last_frame_age_s = std::chrono::duration<double>(now - *last_frame_at_).count();
  if (connected_) {
    auto since =
        last_frame_at_ && *last_frame_at_ > connected_at_ ? *last_frame_at_ : connected_at_;
    // Heartbeats are frames: a bridge sending them is alive without its sensor (`sensor`
    // says so), and stale only once it sends nothing.
    if (sensor_ == SensorState::none && last_heard_at_ && *last_heard_at_ > since)
      since = *last_heard_at_;
    status.stale = now - since > config_.stale_after;
  }
  status.reconnects = reconnects_;
  status.error = error_;
  if (!status.error && status.stale) status.error = refused_text();
  status.sensor = sensor_;
  status.counters = base_counters_ + current_counters_;
  return status;
}

std::optional<std::string> DeviceReader::refused_text() const {
  if (refused_.lines == 0 || !refused_.first || !refused_.last) return std::nullopt;
  std::string text = "every line refused: " + std::to_string(refused_.lines) +
                     " lines and no sample for over " +
                     std::to_string(config_.stale_after.count()) +
                     " ms; the first: " + protocol::describe(*refused_.first);
  if (refused_.last->line != refused_.first->line)
    text += "; the latest: " + protocol::describe(*refused_.last);
  return text;
}

void DeviceReader::check_stale() {
  const DeviceStatus now = status();
  std::optional<std::string> refused;
  std::uint64_t episode = 0;
  {
    std::lock_guard lock(status_mutex_);
    refused = refused_text();
    episode = refused_episodes_;
  }
  // Each once per episode: the next is logged after a sample (or a reconnect) ends this one,
  // also when that came and went between two calls. Lines refused after the device went
  // silent are said too, as their own news.
  const bool all_refused = now.stale && refused;
  if (all_refused && logged_refused_episode_ != episode) {
    log::warning("device " + config_.display_path + ": " + *refused);
    logged_refused_episode_ = episode;
  }
  if (now.stale && !logged_stale_ && !refused)
    log::warning("device " + config_.display_path + " is stale: no frame for " +
                 std::to_string(config_.stale_after.count()) + " ms");
  if (!now.stale && logged_stale_ && now.connected)
    log::info("device " + config_.display_path + " sends again");
  logged_stale_ = now.stale;
}

}  // namespace magcal::daemon

namespace magcal::daemon {

std::future<CommandResult> DeviceReader::send_command(protocol::Command command,
                                                      std::vector<std::uint8_t> args,
                                                      std::chrono::milliseconds timeout) {
  std::promise<CommandResult> promise;
  std::future<CommandResult> future = promise.get_future();
  std::optional<std::uint64_t> connection;
  {
    std::lock_guard lock(status_mutex_);
    if (connected_) connection = connection_;
  }
  // Refused here when it cannot be sent: no handler of the I/O thread has to run for it.
  CommandResult refused;
  std::uint64_t id = 0;
  {
    std::lock_guard lock(requests_mutex_);
    if (requests_closed_) {
      refused.outcome = CommandResult::Outcome::stopping;
    } else if (!connection) {
      refused.outcome = CommandResult::Outcome::disconnected;
    } else {
      id = next_request_++;
      requests_.emplace(id, std::move(promise));
    }
  }
  if (id == 0) {
    promise.set_value(refused);
    return future;
  }
  asio::post(io_, [this, command, args = std::move(args), timeout, connection, id] {
    start_command(command, args, timeout, *connection,
                  [this, id](CommandResult result) { answer(id, std::move(result)); });
  });
  return future;
}

void DeviceReader::answer(std::uint64_t id, CommandResult result) {
  std::promise<CommandResult> promise;
  {
    std::lock_guard lock(requests_mutex_);
    const auto found = requests_.find(id);
    if (found == requests_.end()) return;  // stop() ended it
    promise = std::move(found->second);
    requests_.erase(found);
  }
  promise.set_value(std::move(result));
}

void DeviceReader::start_command(protocol::Command command, const std::vector<std::uint8_t>& args,
                                 std::chrono::milliseconds timeout, std::uint64_t connection,
                                 std::function<void(CommandResult)> done) {
  CommandResult refused;
  refused.outcome = CommandResult::Outcome::disconnected;
  if (stopping_) refused.outcome = CommandResult::Outcome::stopping;
  // connection_ is written only on this thread: read without the lock.
  if (stopping_ || !stream_.is_open() || connection != connection_ ||
      args.size() > MAGCAL_CMD_MAX_ARGS)
    return done(refused);
  if (pending_.size() >= kMaxPending) {
    refused.outcome = CommandResult::Outcome::timeout;  // busy: as good as no answer
    return done(refused);
  }
  const std::uint16_t sequence = next_sequence_++;
  std::vector<std::uint8_t> frame(MAGCAL_COMMAND_MAX_SIZE);
  frame.resize(magcal_command_encode(frame.data(), sequence, static_cast<std::uint8_t>(command),
                                     args.data(), args.size()));
  Pending pending;
  pending.command = static_cast<std::uint8_t>(command);
  pending.frame_bytes = frame.size();
  pending.frame = std::move(frame);
  pending.timer = std::make_unique<asio::steady_timer>(io_);
  pending.done = std::move(done);
  // The timeout counts from the request, queued time included: it is how long the caller waits.
  pending.timer->expires_after(timeout);
  pending.timer->async_wait([this, sequence](const boost::system::error_code& error) {
    if (error) return;  // cancelled: answered or failed already
    const auto found = pending_.find(sequence);
    if (found == pending_.end()) return;
    // Unanswered: its bytes were lost or eaten, so they no longer take room. One still queued is
    // never sent (unsent_ skips sequences gone from pending_).
    if (found->second.sent) bytes_in_flight_ -= found->second.frame_bytes;
    auto finished = std::move(found->second.done);
    pending_.erase(found);
    finished(CommandResult{});  // timeout
    send_unsent();
  });
  pending_.emplace(sequence, std::move(pending));
  unsent_.push_back(sequence);
  send_unsent();
}

void DeviceReader::send_unsent() {
  while (!unsent_.empty()) {
    const auto found = pending_.find(unsent_.front());
    if (found == pending_.end()) {  // timed out while queued
      unsent_.pop_front();
      continue;
    }
    Pending& pending = found->second;
    if (bytes_in_flight_ + pending.frame_bytes > kBridgeRxBytes) break;
    bytes_in_flight_ += pending.frame_bytes;
    pending.sent = true;
    pending.sent_at = Clock::now();
    write_queue_.push_back(std::move(pending.frame));
    unsent_.pop_front();
  }
  if (!writing_) write_next();
}

void DeviceReader::write_next() {
  if (write_queue_.empty() || !stream_.is_open()) {
    writing_ = false;
    return;
  }
  writing_ = true;
  asio::async_write(stream_, asio::buffer(write_queue_.front()),
                    [this](const boost::system::error_code& error, std::size_t) {
                      if (error == asio::error::operation_aborted) {
                        writing_ = false;
                        return;  // the port closed: fail_pending() ended the commands
                      }
                      if (!write_queue_.empty()) write_queue_.pop_front();
                      if (error) {
                        log::warning("device " + config_.display_path +
                                     ": writing a command failed: " + error.message());
                      }
                      write_next();
                    });
}

void DeviceReader::on_acks(const std::vector<protocol::Ack>& acks) {
  const auto now = Clock::now();
  for (const protocol::Ack& ack : acks) {
    const auto found = pending_.find(ack.sequence);
    // An answer to nothing we wait for (late after a timeout, or another host's): dropped.
    if (found == pending_.end() || !found->second.sent) continue;
    // A NAK BAD_CRC echoes a damaged code; anything else must name the command sent.
    if (ack.command != found->second.command && ack.status != protocol::AckStatus::bad_crc)
      continue;
    if (ack.ok() && ack.command == MAGCAL_CMD_IDENTIFY) {  // whoever asked, keep what it says
      std::lock_guard lock(status_mutex_);
      identity_ = protocol::parse_identity(ack);
      commands_unanswered_ = false;
    }
    CommandResult result;
    result.outcome = CommandResult::Outcome::answered;
    result.ack = ack;
    result.round_trip_ms =
        std::chrono::duration<double, std::milli>(now - found->second.sent_at).count();
    found->second.timer->cancel();
    bytes_in_flight_ -= found->second.frame_bytes;
    auto finished = std::move(found->second.done);
    pending_.erase(found);
    finished(std::move(result));
  }
  send_unsent();
}

void DeviceReader::fail_pending(CommandResult::Outcome outcome) {
  auto pending = std::move(pending_);
  pending_.clear();
  unsent_.clear();
  bytes_in_flight_ = 0;
  write_queue_.clear();
  for (auto& [sequence, command] : pending) {
    command.timer->cancel();
    CommandResult result;
    result.outcome = outcome;
    command.done(result);
  }
}

void DeviceReader::ask_identify(int attempt) {
  // Text formats have no commands; `automatic` may still be a binary bridge. The format is the
  // decoder's, so once auto found text no more identify goes into a sketch's input.
  const protocol::Format format = decoder_ ? decoder_->format() : config_.format;
  if (format != protocol::Format::binary && format != protocol::Format::automatic) return;
  bool heard = false;  // whether the bridge had sent anything when this one went out
  {
    std::lock_guard lock(status_mutex_);
    heard = last_heard_at_.has_value();
  }
  identify_asking_ = true;
  start_command(
      protocol::Command::identify, {}, kIdentifyTimeout, connection_,
      [this, attempt, heard](CommandResult result) {
        if (result.outcome == CommandResult::Outcome::timeout && attempt + 1 < kIdentifyAttempts)
          return ask_identify(attempt + 1);
        identify_asking_ = false;
        // Answered (on_acks kept it), or the connection ended.
        if (result.outcome != CommandResult::Outcome::timeout) return;
        if (!heard) {
          identify_when_heard_ = true;
          log::info("device " + config_.display_path + ": identify unanswered " +
                    std::to_string(kIdentifyAttempts) +
                    " times while the bridge sent nothing; asked again when it sends");
          return;
        }
        std::lock_guard lock(status_mutex_);
        commands_unanswered_ = !identity_.has_value();
      });
}

void DeviceReader::track_gain(const std::vector<protocol::Sample>& samples) {
  for (std::size_t i = 0; i < samples.size(); ++i) {
    const protocol::Sample& sample = samples[i];
    if (!sample.gain_code) continue;
    if (!last_gain_) {
      // A replugged bridge may be back at its start-up gain: the log says which it came at.
      log::info("device " + config_.display_path + ": frames at gain code " +
                gain_text(sample.chip, *sample.gain_code));
      last_chip_ = sample.chip;
      last_gain_ = sample.gain_code;
      continue;
    }
    if (sample.chip && last_chip_ && *last_chip_ != *sample.chip) {
      // Another sensor on the bridge: its gain code is its own chip's, no change of the last,
      // and the gain changes seen so far were the other sensor's.
      log::info("device " + config_.display_path + ": the frames' chip changed: " +
                protocol::to_string(*last_chip_) + " -> " + protocol::to_string(*sample.chip) +
                " at gain code " + std::to_string(*sample.gain_code));
      last_chip_ = sample.chip;
      last_gain_ = sample.gain_code;
      std::lock_guard lock(status_mutex_);
      gain_changes_.clear();
      continue;
    }
    if (sample.chip) last_chip_ = sample.chip;
    if (last_gain_ && *last_gain_ != *sample.gain_code) {
      GainChange change;
      change.at_utc = utc_iso8601(std::chrono::system_clock::now());
      // This batch is not in the store yet: the first sample at the new gain is number i of it.
      // Between sessions the change is in none (the latest session's count would say it is).
      const StoreFigures figures = store_.figures();
      if (figures.collecting) change.session_samples = figures.session_samples + i;
      change.from = *last_gain_;
      change.to = *sample.gain_code;
      // Counts are the frames' own: nothing converts them, and SessionStore stops a session.
      const bool counts = config_.units == protocol::Units::counts;
      log::info("device " + config_.display_path + ": gain code " + std::to_string(change.from) +
                " -> " + std::to_string(change.to) +
                (counts ? " (counts are not converted: a session collecting stops, gain_changed)"
                        : " (samples converted by their own gain)"));
      std::lock_guard lock(status_mutex_);
      if (gain_changes_.size() == kMaxGainChanges) gain_changes_.erase(gain_changes_.begin());
      gain_changes_.push_back(change);
      if (identity_ && identity_->chip == sample.chip) identity_->gain_code = change.to;
    }
    last_gain_ = sample.gain_code;
  }
}

std::optional<protocol::BridgeIdentity> DeviceReader::identity() const {
  std::lock_guard lock(status_mutex_);
  return identity_;
}

std::optional<UnitEpoch> DeviceReader::unit_epoch() const {
  std::lock_guard lock(status_mutex_);
  if (!connected_) return std::nullopt;
  // A silence still going on counts now, as it will once the next frame ends it.
  const bool silent_now = last_heard_at_ && Clock::now() - *last_heard_at_ > kSilentAfter;
  return UnitEpoch{connection_, sensor_losses_, silences_ + (silent_now ? 1u : 0u)};
}

bool DeviceReader::commands_unanswered() const {
  std::lock_guard lock(status_mutex_);
  return commands_unanswered_;
}

std::vector<GainChange> DeviceReader::gain_changes() const {
  std::lock_guard lock(status_mutex_);
  return gain_changes_;
}

}  // namespace magcal::daemon
