// The bench every HIL test runs on: the bridge firmware in simavr (AvrRig) with its UART
// going both ways through a pty -- bridge output to the real magcald, and what the host side
// writes (magcald, or a test's command) back into the AVR's UART input -- plus the figures and
// checks the scenarios share.
#pragma once

#include <gtest/gtest.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <deque>
#include <functional>
#include <future>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "avr_rig.hpp"
#include "chip_model.hpp"
#include "daemon_harness.hpp"
#include "magcal/protocol/command.hpp"

namespace magcal::hil {

using namespace std::chrono_literals;
using magcal::testing::DaemonConfig;
using magcal::testing::DaemonProcess;
using magcal::testing::PtyPair;
using magcal::testing::wait_until;

// The firmware built for a pair of rates (tests/hil/CMakeLists.txt).
inline std::string firmware(unsigned hmc_hz, unsigned qmc_hz) {
  return std::string(MAGCAL_HIL_FIRMWARE_DIR) + "/" + std::to_string(hmc_hz) + "hz-" +
         std::to_string(qmc_hz) + "hz/hmc5883-bridge.elf";
}

struct Triple {
  long x, y, z;
  bool operator==(const Triple&) const = default;
};

// What a scenario measured, for the assertions and for the log.
struct Figures {
  std::size_t produced = 0;  // measurements for frames the model placed
  std::size_t read = 0;      // of those, read by the firmware
  std::size_t received = 0;  // samples magcald stored
  std::size_t repeats = 0;   // received samples equal to an earlier one
  std::uint64_t gaps = 0, bad_crc = 0, overflow = 0, heartbeats = 0, restarts = 0;
  std::uint64_t expected_gaps = 0;  // measurement slots lost, from the model's timeline
};

// One rig: the firmware in simavr, a pty, magcald reading it with a session collecting.
class Bench {
 public:
  explicit Bench(const std::string& elf) : rig_(elf) {
    DaemonConfig config;
    // Counts: the samples are compared with the registers the models produced, exactly.
    config.args = {"--device", pty_.slave_path(), "--format", "binary", "--units", "counts"};
    daemon_ = std::make_unique<DaemonProcess>(config);
    daemon_->start();
    if (!daemon_->wait_healthy(30s)) throw std::runtime_error("magcald did not come up");
    if (daemon_->post("/start", "{}").status != 201) throw std::runtime_error("no session");
  }

  AvrRig& rig() { return rig_; }
  DaemonProcess& daemon() { return *daemon_; }

  // Runs the AVR until t_us, passing its UART bytes on to magcald every 5 ms of simulated
  // time, and what the host side wrote into the pty on to the AVR's UART every `step_us`;
  // `each_ms` runs once per step (fault injection).
  void run_until_us(std::uint64_t t_us, const std::function<void(std::uint64_t)>& each_ms = {},
                    std::uint64_t step_us = 1000) {
    while (rig_.now_us() < t_us) {
      const std::uint64_t step_end = std::min<std::uint64_t>(t_us, rig_.now_us() + 5000);
      while (rig_.now_us() < step_end) {
        forward_host_bytes();
        rig_.run_until_us(std::min<std::uint64_t>(step_end, rig_.now_us() + step_us));
        collect_uart_bytes();
        if (each_ms) each_ms(rig_.now_us());
      }
      if (!holding_output_) release_output();
    }
  }

  // Holds what the AVR sends back from magcald (its acks reach it later, all at once), or hands
  // it on now.
  void hold_output(bool hold) { holding_output_ = hold; }
  void release_output() {
    if (!outgoing_.empty()) pty_.write(outgoing_);
    written_ += outgoing_.size();
    outgoing_.clear();
  }

  // Writes a command on the host's side of the pty, as magcald would; it reaches the AVR's UART
  // at the next step.
  std::uint16_t send_command(protocol::Command command,
                             std::initializer_list<std::uint8_t> args = {}) {
    const std::uint16_t sequence = next_sequence_++;
    send_raw(protocol::encode_command(sequence, command, args));
    return sequence;
  }
  void send_raw(const std::vector<std::uint8_t>& bytes) {
    std::size_t done = 0;
    while (done < bytes.size()) {
      const ssize_t n = ::write(pty_.slave_fd(), bytes.data() + done, bytes.size() - done);
      if (n < 0 && errno == EINTR) continue;
      if (n < 0) throw std::runtime_error("write to the pty slave failed");
      done += static_cast<std::size_t>(n);
    }
  }

  // Runs on in 100 us steps until the ack of `sequence` has left the AVR, at most `within_us`
  // of simulated time. round_trip_us(): from the command's first byte entering the UART to the
  // ack's last byte leaving it (to the step).
  std::optional<protocol::Ack> await_ack(std::uint16_t sequence,
                                         std::uint64_t within_us = 500'000) {
    const std::uint64_t end = rig_.now_us() + within_us;
    while (rig_.now_us() < end) {
      for (const protocol::Ack& ack : acks_) {
        if (ack.sequence == sequence) {
          round_trip_us_ =
              ack_seen_at_us_[static_cast<std::size_t>(&ack - acks_.data())] - host_bytes_at_us_;
          return ack;
        }
      }
      run_until_us(rig_.now_us() + 100, {}, 100);
    }
    return std::nullopt;
  }
  std::uint64_t round_trip_us() const { return round_trip_us_; }

  // Runs the AVR (in this thread) while `request` runs in another, until it returns: an HTTP
  // call to magcald that waits for the bridge's answer.
  template <typename Request>
  auto while_simulating(Request request, std::uint64_t at_most_us = 20'000'000) {
    auto pending = std::async(std::launch::async, std::move(request));
    const std::uint64_t end = rig_.now_us() + at_most_us;
    while (pending.wait_for(std::chrono::seconds(0)) != std::future_status::ready &&
           rig_.now_us() < end) {
      run_until_us(rig_.now_us() + 1000);
    }
    return pending.get();
  }
  const std::vector<protocol::Ack>& acks() const { return acks_; }

  // Bytes the host side wrote that reached the AVR's UART so far.
  std::uint64_t host_bytes_delivered() const { return host_delivered_; }
  // Bytes the host side wrote that have not reached the AVR's UART yet.
  std::size_t host_bytes_waiting() const {
    int in_pty = 0;
    if (::ioctl(pty_.master_fd(), FIONREAD, &in_pty) != 0) in_pty = 0;
    return host_pending_.size() + static_cast<std::size_t>(in_pty);
  }
  // A deaf bridge (as an Arduino in its bootloader after the port opens): what the host writes
  // is read from the pty and dropped.
  void set_deaf(bool deaf) { deaf_ = deaf; }

  // Data frames (readings) the AVR sent in [from_us, to_us) of simulated time, to the step.
  std::uint64_t frames_between(std::uint64_t from_us, std::uint64_t to_us) const {
    std::uint64_t at_from = 0, at_to = 0;
    for (const auto& [t_us, frames] : frame_timeline_) {
      if (t_us <= from_us) at_from = frames;
      if (t_us <= to_us) at_to = frames;
    }
    return at_to - at_from;
  }

  // Waits until magcald has decoded every byte written so far.
  void drain() {
    const bool all_in = wait_until(
        [&] {
          const auto status = daemon_->status();
          return !status.is_null() &&
                 status["counters"]["bytes_in"].get<std::uint64_t>() == written_;
        },
        60s);
    if (!all_in) throw std::runtime_error("magcald did not read every byte the bridge sent");
  }

  std::vector<Triple> samples() const {
    std::vector<Triple> out;
    const auto reply = daemon_->get("/samples");
    std::istringstream lines(reply.body);
    std::string line;
    std::getline(lines, line);  // header
    while (std::getline(lines, line)) {
      Triple t{};
      if (std::sscanf(line.c_str(), "%ld,%ld,%ld", &t.x, &t.y, &t.z) == 3) out.push_back(t);
    }
    return out;
  }

  nlohmann::json counters() const { return daemon_->status()["counters"]; }
  nlohmann::json status() const { return daemon_->status(); }
  // Every byte the bridge sent so far.
  const std::vector<std::uint8_t>& capture() const { return capture_; }

 private:
  // The pty -> UART direction: what the host side wrote reaches the AVR's receiver at the line
  // rate, as through a USB-serial chip, which buffers and never drops. Faster, simavr's own
  // 64-byte FIFO would overflow: a loss of the rig, not of the firmware.
  void forward_host_bytes() {
    struct pollfd ready {};
    ready.fd = pty_.master_fd();
    ready.events = POLLIN;
    if (::poll(&ready, 1, 0) == 1 && (ready.revents & POLLIN) != 0) {
      std::uint8_t bytes[256];
      const ssize_t n = ::read(pty_.master_fd(), bytes, sizeof bytes);
      if (n > 0 && !deaf_) host_pending_.insert(host_pending_.end(), bytes, bytes + n);
    }
    const std::uint64_t now = rig_.now_us();
    if (host_pending_.empty()) {
      host_line_free_at_us_ = std::max(host_line_free_at_us_, now);
      return;
    }
    std::vector<std::uint8_t> chunk;
    while (!host_pending_.empty() && host_line_free_at_us_ <= now && chunk.size() < 48) {
      chunk.push_back(host_pending_.front());
      host_pending_.pop_front();
      host_line_free_at_us_ += kUartByteUs;
    }
    if (chunk.empty()) return;
    host_bytes_at_us_ = now;
    host_delivered_ += chunk.size();
    rig_.send_uart(chunk);
  }

  void collect_uart_bytes() {
    const auto bytes = rig_.take_uart_bytes();
    if (bytes.empty()) return;
    outgoing_.insert(outgoing_.end(), bytes.begin(), bytes.end());
    capture_.insert(capture_.end(), bytes.begin(), bytes.end());
    ack_parser_.feed(bytes.data(), bytes.size(), acks_);
    ack_seen_at_us_.resize(acks_.size(), rig_.now_us());
    std::vector<protocol::Sample> samples;
    frame_decoder_->feed(bytes.data(), bytes.size(), samples);
    frames_sent_ += samples.size();
    frame_timeline_.emplace_back(rig_.now_us(), frames_sent_);
  }

  static std::unique_ptr<protocol::Decoder> counting_decoder() {
    protocol::DecoderOptions options;
    options.format = protocol::Format::binary;
    return protocol::make_decoder(options);
  }

  // One UART byte at 115200 baud as simavr sends it (11 bit times: 95.5 us), rounded up.
  static constexpr std::uint64_t kUartByteUs = 96;

  PtyPair pty_;
  AvrRig rig_;
  std::unique_ptr<DaemonProcess> daemon_;
  std::uint64_t written_ = 0;
  std::vector<std::uint8_t> outgoing_;  // UART bytes not yet written to magcald
  std::vector<std::uint8_t> capture_;
  protocol::AckParser ack_parser_;
  std::vector<protocol::Ack> acks_;
  std::vector<std::uint64_t> ack_seen_at_us_;  // per ack, when its last byte had left
  std::uint64_t host_bytes_at_us_ = 0;         // when host bytes last entered the UART
  std::deque<std::uint8_t> host_pending_;      // read from the pty, not yet in the UART
  std::uint64_t host_line_free_at_us_ = 0;     // when the next host byte may enter the UART
  std::uint64_t host_delivered_ = 0;
  bool deaf_ = false;
  bool holding_output_ = false;
  std::uint64_t round_trip_us_ = 0;
  // Far from magcald's own (it identifies at every connect, from 1), so acks never mix up.
  std::uint16_t next_sequence_ = 0x4000;
  std::unique_ptr<protocol::Decoder> frame_decoder_ = counting_decoder();
  std::uint64_t frames_sent_ = 0;
  std::vector<std::pair<std::uint64_t, std::uint64_t>> frame_timeline_;  // (t_us, frames so far)
};

// The samples magcald should hold: every measurement the firmware read, overflow dropped.
inline std::vector<Triple> expected_samples(const std::vector<Measurement>& log) {
  std::vector<Triple> out;
  for (const Measurement& m : log)
    if (m.read && !m.overflow && m.for_frame) out.push_back({m.x, m.y, m.z});
  return out;
}

// Measurements lost between the first and the last one read: slots of `period_us` in that
// span that did not deliver one (never made, or made and overwritten/unread).
inline std::uint64_t lost_slots(const std::vector<Measurement>& log, std::uint64_t period_us) {
  const Measurement* first = nullptr;
  const Measurement* last = nullptr;
  std::uint64_t read = 0;
  for (const Measurement& m : log) {
    if (!m.read || !m.for_frame) continue;
    if (first == nullptr) first = &m;
    last = &m;
    ++read;
  }
  if (first == nullptr) return 0;
  const double span = static_cast<double>(last->t_us - first->t_us);
  const auto slots =
      static_cast<std::uint64_t>(std::llround(span / static_cast<double>(period_us))) + 1;
  return slots - read;
}

// Ends a scenario: the chip stops answering and the bridge gets 5 ms (three frame times at
// simavr's 11 bits a byte) to send what it has already read.
inline void finish(Bench& bench, ChipModel& model) {
  model.freeze();
  bench.run_until_us(bench.rig().now_us() + 5000);
}

inline Figures measure(Bench& bench, ChipModel& model, std::uint64_t period_us) {
  finish(bench, model);
  bench.drain();
  Figures f;
  for (const Measurement& m : model.measurements()) {
    if (!m.for_frame) continue;  // settling and self-test measurements: read, never sent
    ++f.produced;
    if (m.read) ++f.read;
  }
  const std::vector<Triple> got = bench.samples();
  f.received = got.size();
  // A re-read result is sent again right after itself (the field turns, so two successive
  // measurements always differ).
  for (std::size_t i = 1; i < got.size(); ++i) {
    if (got[i] == got[i - 1]) ++f.repeats;
  }
  const auto c = bench.counters();
  f.gaps = c["sequence_gaps"].get<std::uint64_t>();
  f.bad_crc = c["bad_crc"].get<std::uint64_t>();
  f.overflow = c["overflow"].get<std::uint64_t>();
  f.heartbeats = c["heartbeats"].get<std::uint64_t>();
  f.restarts = c["sequence_restarts"].get<std::uint64_t>();
  f.expected_gaps = lost_slots(model.measurements(), period_us);
  return f;
}

inline void log_figures(const std::string& scenario, const Figures& f) {
  std::printf(
      "HIL %s: produced %zu, read %zu, received %zu, repeats %zu, gaps %llu (lost slots %llu), "
      "bad_crc %llu, overflow %llu, heartbeats %llu\n",
      scenario.c_str(), f.produced, f.read, f.received, f.repeats,
      static_cast<unsigned long long>(f.gaps), static_cast<unsigned long long>(f.expected_gaps),
      static_cast<unsigned long long>(f.bad_crc), static_cast<unsigned long long>(f.overflow),
      static_cast<unsigned long long>(f.heartbeats));
}

// The samples equal, and if not, where they part (gtest's dump of two long vectors is unreadable).
inline void expect_same_samples(const std::vector<Triple>& got, const std::vector<Triple>& want) {
  std::size_t i = 0;
  while (i < got.size() && i < want.size() && got[i] == want[i]) ++i;
  EXPECT_TRUE(i == got.size() && i == want.size())
      << "received " << got.size() << " samples, expected " << want.size()
      << "; first difference at index " << i
      << (i < got.size() ? " got (" + std::to_string(got[i].x) + "," + std::to_string(got[i].y) +
                               "," + std::to_string(got[i].z) + ")"
                         : std::string(" got nothing"))
      << (i < want.size() ? " want (" + std::to_string(want[i].x) + "," +
                                std::to_string(want[i].y) + "," + std::to_string(want[i].z) + ")"
                          : std::string(" want nothing"));
}

// What every scenario with a sensor must show: the samples are exactly the measurements the
// firmware read, in order, once each; the gaps are the lost slots; nothing corrupt.
inline void expect_exactly_once(Bench& bench, const ChipModel& model, const Figures& f) {
  expect_same_samples(bench.samples(), expected_samples(model.measurements()));
  EXPECT_EQ(f.repeats, 0u);
  EXPECT_EQ(f.gaps, f.expected_gaps);
  EXPECT_EQ(f.bad_crc, 0u);
  EXPECT_EQ(f.restarts, 0u);
}

}  // namespace magcal::hil
