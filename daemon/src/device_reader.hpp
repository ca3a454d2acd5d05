// DeviceReader: the serial side of magcald, on the I/O thread. Opens the bridge, reads with
// async_read_some into a protocol decoder and hands samples to the SessionStore. A read that ends
// in EOF or an error (a pulled USB cable gives EIO; a closed pty too) closes the port and marks
// the device disconnected at once; reopening is retried with exponential backoff, so an absent
// device costs no CPU. Each connection gets a fresh decoder (it resyncs anyway); counters are
// kept cumulative across connections.
#pragma once

#include <array>
#include <chrono>
#include <cstdint>
#include <deque>
#include <functional>
#include <future>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <boost/asio/io_context.hpp>
#include <boost/asio/posix/stream_descriptor.hpp>
#include <boost/asio/steady_timer.hpp>

#include "magcal/chip_source.hpp"
#include "magcal/protocol/command.hpp"
#include "magcal/protocol/decoder.hpp"
#include "magcal/protocol/frame.h"
#include "session_store.hpp"

namespace magcal::daemon {

struct DeviceConfig {
  std::string path;          // what to open (for `sim`, the pty slave)
  std::string display_path;  // what /status shows ("sim", "/dev/ttyUSB0", ...)
  int baud = 115200;
  protocol::Format format = protocol::Format::automatic;
  protocol::Chip chip = protocol::Chip::hmc5883l;
  ChipSource chip_source = ChipSource::fallback;          // whether the operator named `chip`
  protocol::Units units = protocol::Units::microtesla;    // what samples are handed on in
  protocol::Units input_units = protocol::Units::counts;  // what ascii lines carry
  std::chrono::milliseconds reconnect_max{2000};
  std::chrono::milliseconds stale_after{2000};
};

// The decoder a connection to `config`'s device gets.
protocol::DecoderOptions decoder_options(const DeviceConfig& config);

// The chip the samples are of, and who said so: the device (identify's answer or a binary
// frame's chip id), else --chip or its default (a text device does not name its chip).
struct ChipInUse {
  protocol::Chip chip = protocol::Chip::hmc5883l;
  ChipSource source = ChipSource::fallback;
};

// What the bridge says about its sensor: heartbeat frames mean "bridge alive, no sensor".
enum class SensorState {
  unknown,  // nothing decoded on this connection yet (or a format without heartbeats)
  present,  // the latest frames were readings
  none,     // the latest frames were heartbeats: the bridge runs, no sensor answers it
};
const char* to_string(SensorState state);  // "unknown", "present", "none"

struct DeviceStatus {
  std::string path;
  bool connected = false;
  std::string format;  // detected format once known, else the configured one
  std::string chip;
  std::optional<double> last_frame_age_s;  // seconds since the last decoded sample
  // Connected, but no sample for stale_after (without a sensor: no heartbeat either).
  bool stale = false;
  std::uint64_t reconnects = 0;      // successful opens after the first
  std::optional<std::string> error;  // why it is not connected
  SensorState sensor = SensorState::unknown;
  protocol::DecoderCounters counters;  // cumulative over all connections
};

// Which unit is behind the bridge, as far as magcald can tell: the connection open now, how
// many times its sensor went away on it (heartbeats in place of readings: unplugged from a live
// bridge) and how many times the bridge went silent on it (kSilentAfter without a frame, the one
// going on now included). Another value means another unit may be there, so a self-test is of
// one epoch.
struct UnitEpoch {
  std::uint64_t connection = 0;
  std::uint64_t sensor_losses = 0;
  std::uint64_t silences = 0;
  bool operator==(const UnitEpoch&) const = default;
};

// How a command to the bridge ended.
struct CommandResult {
  enum class Outcome {
    answered,      // an ack or NAK came: `ack`
    timeout,       // no answer within the timeout
    disconnected,  // the device is not open, or went away before the answer
    stopping,      // magcald is stopping: the reader closed the device (or is closing it)
  };
  Outcome outcome = Outcome::timeout;
  std::optional<protocol::Ack> ack;
  double round_trip_ms = 0;  // command written to ack decoded (answered only)
};

// A change of the frames' gain code while connected (a bridge reset, another tool, /device/config):
// samples are converted by each frame's own gain (in counts a collecting session stops
// instead: SessionStore), and the change is recorded.
struct GainChange {
  std::string at_utc;
  // The collecting session's sample count when the first frame at the new gain came; nullopt
  // while no session collects.
  std::optional<std::uint64_t> session_samples;
  unsigned from = 0, to = 0;  // gain codes
};

class DeviceReader {
 public:
  using Clock = std::chrono::steady_clock;

  // A bridge that sent no frame at all for longer than this (no reading, no heartbeat, no
  // answer) was silent: hung, resetting, or stalled while its sensor was swapped, which neither
  // a disconnect nor heartbeats show. The firmware sends a frame at least every heartbeat period
  // (MAGCAL_HEARTBEAT_PERIOD_MS, 250 ms) but once: a chip that stops answering is given 250 ms,
  // and the first heartbeat comes a period after that, ~500 ms without a frame. Twice that.
  static constexpr std::chrono::milliseconds kSilentAfter{4 * MAGCAL_HEARTBEAT_PERIOD_MS};

  DeviceReader(boost::asio::io_context& io, DeviceConfig config, SessionStore& store);
  ~DeviceReader();
  DeviceReader(const DeviceReader&) = delete;
  DeviceReader& operator=(const DeviceReader&) = delete;

  // First open attempt, synchronously. An absent device, and one held by another process, is
  // waited for (the error shows in status()); never throws SerialOpenError. A path that can
  // never be a serial port (SerialOpenError::Kind::not_a_port) is not: its message is returned,
  // nothing is opened or scheduled, and the caller exits. Waiting would wait forever, where a
  // replug later (status() says what the path is then) is waited for like an unplug.
  [[nodiscard]] std::optional<std::string> start();
  // Closes the port and stops reconnecting (I/O thread). Every command asked and not yet answered
  // ends `stopping` at once, also one still on its way to the I/O thread, and so does every
  // command asked after it.
  void stop();
  // Thread-safe snapshot for /status and /metrics.
  DeviceStatus status() const;
  // The unit of the samples handed to the store (protocol::output_units of the format being
  // decoded): the configured unit, except ascii lines kept in their declared one.
  protocol::Units sample_units() const;
  // The format being decoded (the detected one once known, else --format's).
  protocol::Format sample_format() const;
  // The chip /status names and the exports' driver: the chip of the last binary frame (what the
  // samples are converted by), else identify's answer, else the configured one.
  ChipInUse sample_chip() const;
  // Logs stale transitions (called by the housekeeping timer).
  void check_stale();

  // Commands (protocol/FORMAT.md). Any thread may ask; the I/O thread writes the frame without
  // blocking (a queue and async_write) and matches the ack by sequence number in its read
  // handler, so the serial read loop never waits. The future is ready on the answer, the
  // timeout, a disconnect or stop(). A command belongs to the connection open when it is asked:
  // asked while none is, it ends `disconnected` at once, and one whose connection ended before
  // the I/O thread took it is never written to the next.
  std::future<CommandResult> send_command(protocol::Command command, std::vector<std::uint8_t> args,
                                          std::chrono::milliseconds timeout);
  // What identify said on this connection (asked at every connect), nullopt before an answer.
  std::optional<protocol::BridgeIdentity> identity() const;
  // True once identify went unanswered on this connection: a bridge without commands.
  bool commands_unanswered() const;
  // The gain changes of this connection's sensor, oldest first, the newest kept: none while
  // disconnected, and none of a sensor swapped out on the live bridge (the frames' chip changed).
  std::vector<GainChange> gain_changes() const;
  // The unit epoch now; nullopt while no connection is open.
  std::optional<UnitEpoch> unit_epoch() const;

 private:
  void try_open();
  void schedule_reopen();
  void read_more();
  void on_read(const boost::system::error_code& error, std::size_t bytes);
  void disconnect(const std::string& reason);
  protocol::DecoderOptions decoder_options() const { return daemon::decoder_options(config_); }
  // Why the detected format's samples cannot be had in --units (units_refusal), logged once per
  // connection; its samples are then dropped, not stored in a unit they are not in.
  bool units_refused();
  void close_port();  // clears TIOCEXCL, closes (no-op when closed)
  // I/O thread: queue a command frame, with `done` called once (answer, timeout, disconnect).
  // `connection` is the one it was asked on; another one (or none) open now refuses it.
  void start_command(protocol::Command command, const std::vector<std::uint8_t>& args,
                     std::chrono::milliseconds timeout, std::uint64_t connection,
                     std::function<void(CommandResult)> done);
  // Ends request `id` with `result` unless stop() or an earlier result ended it (any thread).
  void answer(std::uint64_t id, CommandResult result);
  void send_unsent();  // hands queued commands to the writer while the bridge can hold them
  void write_next();
  void on_acks(const std::vector<protocol::Ack>& acks);
  // Disconnect or stop: every pending command ends with `outcome`.
  void fail_pending(CommandResult::Outcome outcome);
  // identify, asked again after each unanswered second, kIdentifyAttempts times in all: at
  // connect, at the first frame after a connect series the bridge heard nothing of, and when the
  // frames name another sensor than the answer kept.
  void ask_identify(int attempt = 0);
  void track_gain(const std::vector<protocol::Sample>& samples);
  ChipInUse chip_in_use() const;  // sample_chip(), status_mutex_ held
  // "every line refused ..." while lines came since the last sample and none was one (a CSV of
  // more columns, another sketch's lines), else nullopt; status_mutex_ held.
  std::optional<std::string> refused_text() const;

  // One command waiting for its ack (I/O thread only).
  struct Pending {
    std::uint8_t command = 0;
    std::vector<std::uint8_t> frame;  // until handed to the writer
    std::size_t frame_bytes = 0;
    bool sent = false;  // written (or being written) to the bridge
    Clock::time_point sent_at;
    std::unique_ptr<boost::asio::steady_timer> timer;
    std::function<void(CommandResult)> done;
  };

  boost::asio::io_context& io_;
  const DeviceConfig config_;
  SessionStore& store_;
  boost::asio::posix::stream_descriptor stream_;
  boost::asio::steady_timer reopen_timer_;
  std::array<std::uint8_t, 4096> buffer_{};
  std::unique_ptr<protocol::Decoder> decoder_;
  std::vector<protocol::Sample> samples_;  // reused per read
  std::chrono::milliseconds backoff_{0};
  bool stopping_ = false;
  std::optional<std::string> last_logged_error_;
  bool ever_connected_ = false;
  bool logged_stale_ = false;
  std::uint64_t logged_refused_episode_ = 0;  // the last refused_episodes_ logged
  protocol::AckParser ack_parser_;            // per connection, beside decoder_
  std::vector<protocol::Ack> acks_;           // reused per read
  std::vector<std::uint8_t> sample_bytes_;    // a read without its acks, for decoder_; reused
  std::map<std::uint16_t, Pending> pending_;  // by sequence number
  std::deque<std::uint16_t> unsent_;  // sequences waiting for room in the bridge, oldest first
  std::size_t bytes_in_flight_ = 0;   // of sent commands neither answered nor timed out
  std::deque<std::vector<std::uint8_t>> write_queue_;
  bool writing_ = false;
  std::uint16_t next_sequence_ = 1;
  std::optional<std::uint8_t> last_gain_;  // of this connection's last frame; none before its first
  std::optional<protocol::Chip> last_chip_;  // of the last sample with a chip (gain changes)
  bool identify_asking_ = false;             // an ask_identify series waits for its answer
  bool identify_when_heard_ = false;         // the connect series went out before any frame came
  // What the frames said was behind the bridge (a chip, or none for heartbeats) when identify
  // was last asked again for a mismatch: a bridge whose answer disagrees with its own frames is
  // not asked on every read.
  std::optional<std::optional<protocol::Chip>> identify_asked_for_;
  bool logged_units_refusal_ = false;  // this connection's

  // The commands other threads asked that have no result yet, so stop() can end each at once:
  // one still posted to the I/O thread would else wait out its caller's bound, as the I/O thread
  // that stops waits for the HTTP workers (which wait for these) and runs no more handlers.
  std::mutex requests_mutex_;
  bool requests_closed_ = false;  // stop() ran: every command ends `stopping` when asked
  std::uint64_t next_request_ = 1;
  std::map<std::uint64_t, std::promise<CommandResult>> requests_;

  mutable std::mutex status_mutex_;  // guards the fields below (read by HTTP workers)
  bool connected_ = false;
  std::uint64_t connection_ = 0;  // counts the opens: which connection is (or was last) open
  Clock::time_point connected_at_{};
  std::optional<Clock::time_point> last_frame_at_;
  std::uint64_t reconnects_ = 0;
  std::optional<std::string> error_;
  // The text lines refused since the last sample of this connection (or its start): all of a
  // device whose lines are all refused, which otherwise shows only as stale.
  struct RefusedLines {
    std::uint64_t lines = 0;
    std::optional<protocol::BadLine> first, last;
  };
  RefusedLines refused_;
  std::uint64_t refused_episodes_ = 0;          // how many times refused_ began
  protocol::DecoderCounters base_counters_;     // sum over finished connections
  protocol::DecoderCounters current_counters_;  // this connection's decoder
  protocol::Format detected_format_;            // this connection's (--format's before detection)
  std::optional<protocol::Chip> frame_chip_;    // chip id of this connection's last binary frame
  SensorState sensor_ = SensorState::unknown;
  std::uint64_t sensor_losses_ = 0;  // on this connection: how often sensor_ became none
  // This connection's last read that held a frame of any kind (or a recognised line), and how
  // many gaps between two such reads were longer than kSilentAfter. Before the first frame the
  // bridge may be booting (an open resets many boards); no self-test is made before it.
  std::optional<Clock::time_point> last_heard_at_;
  std::uint64_t silences_ = 0;
  std::optional<protocol::BridgeIdentity> identity_;
  bool commands_unanswered_ = false;
  std::vector<GainChange> gain_changes_;  // this connection's sensor's, at most kMaxGainChanges
};

}  // namespace magcal::daemon
