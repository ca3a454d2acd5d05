// Commands to the bridge firmware on the simulated ATmega328P: written on the host's side of the
// pty (where magcald writes), forwarded into the AVR's UART, answered by acks in the same
// stream magcald decodes. Every answer is checked against the datasheet chip models, and the
// data stream around each command must stay exactly once, in order, without false gaps.
#include <gtest/gtest.h>

#include <cstdio>
#include <future>
#include <memory>
#include <string>
#include <vector>

#include "hil_bench.hpp"
#include "hmc5883l_model.hpp"
#include "qmc5883l_model.hpp"

namespace magcal::hil {
namespace {

using protocol::AckStatus;
using protocol::Command;

// Firmware with the build's default rates: HMC5883L 75 Hz, QMC5883L 50 Hz.
std::string default_firmware() {
  return firmware(75, 50);
}

// The bench with a chip plugged in and 200 ms of streaming behind it.
struct Streaming {
  explicit Streaming(bool qmc) : bench(default_firmware()) {
    if (qmc) {
      model = std::make_unique<Qmc5883lModel>(bench.rig().avr());
    } else {
      model = std::make_unique<Hmc5883lModel>(bench.rig().avr());
    }
    bench.rig().plug(model.get());
    bench.run_until_us(200'000);
  }
  Hmc5883lModel& hmc() { return static_cast<Hmc5883lModel&>(*model); }
  Qmc5883lModel& qmc() { return static_cast<Qmc5883lModel&>(*model); }

  // The answer to one command; fails the test when none came within 0.5 s simulated.
  protocol::Ack ask(Command command, std::initializer_list<std::uint8_t> args = {}) {
    const std::uint16_t sequence = bench.send_command(command, args);
    const auto ack = bench.await_ack(sequence);
    if (!ack)
      throw std::runtime_error("no ack for " +
                               protocol::command_name(static_cast<std::uint8_t>(command)));
    EXPECT_EQ(ack->command, static_cast<std::uint8_t>(command));
    return *ack;
  }

  // Ends the run and checks the data stream: every measurement for a frame reached magcald
  // once, in order, and nothing was lost (so no gap may be counted). The rate changed or the
  // stream paused, so lost slots are not counted from the timeline here.
  void expect_clean_stream() {
    const Figures f = measure(bench, *model, 1'000'000);
    expect_same_samples(bench.samples(), expected_samples(model->measurements()));
    EXPECT_EQ(f.repeats, 0u);
    EXPECT_EQ(f.gaps, 0u);
    EXPECT_EQ(f.bad_crc, 0u);
    EXPECT_EQ(f.restarts, 0u);
    // Nothing made for a frame went unread but, at most, the last one when the run ended.
    EXPECT_GE(f.read + 1, f.produced);
  }

  Bench bench;
  std::unique_ptr<ChipModel> model;
};

TEST(Commands, IdentifyNamesTheFirmwareTheChipItsIdAndSettings) {
  {
    Streaming hmc(false);
    const auto id = protocol::parse_identity(hmc.ask(Command::identify));
    ASSERT_TRUE(id.has_value());
    EXPECT_EQ(id->firmware_major, 1u);
    EXPECT_EQ(id->firmware_minor, 0u);
    EXPECT_EQ(id->chip, protocol::Chip::hmc5883l);
    EXPECT_EQ(id->chip_id_bytes, (std::array<std::uint8_t, 3>{'H', '4', '3'}));
    EXPECT_EQ(id->rate_hz, 75u);
    EXPECT_EQ(id->gain_code, 1u);
    EXPECT_TRUE(id->streaming);
    std::printf("HIL identify round trip (HMC5883L, simulated): %.1f ms\n",
                static_cast<double>(hmc.bench.round_trip_us()) / 1000);
    hmc.expect_clean_stream();
  }
  {
    Streaming qmc(true);
    const auto id = protocol::parse_identity(qmc.ask(Command::identify));
    ASSERT_TRUE(id.has_value());
    EXPECT_EQ(id->chip, protocol::Chip::qmc5883l);
    EXPECT_EQ(id->chip_id_bytes, (std::array<std::uint8_t, 3>{0xFF, 0, 0}));
    EXPECT_EQ(id->rate_hz, 50u);
    EXPECT_EQ(id->gain_code, 0u);
    std::printf("HIL identify round trip (QMC5883L, simulated): %.1f ms\n",
                static_cast<double>(qmc.bench.round_trip_us()) / 1000);
    qmc.expect_clean_stream();
  }
}

// Over a window of `window_us` from `from_us`, in Hz.
double frame_rate(const Bench& bench, std::uint64_t from_us, std::uint64_t window_us) {
  return static_cast<double>(bench.frames_between(from_us, from_us + window_us)) * 1e6 /
         static_cast<double>(window_us);
}

TEST(Commands, ARateChangeIsSeenInTheFrameRate) {
  struct Case {
    bool qmc;
    unsigned before_hz, after_hz;
  };
  for (const Case& c : {Case{false, 75, 160}, Case{true, 50, 200}}) {
    Streaming s(c.qmc);
    s.bench.run_until_us(600'000);
    const double before = frame_rate(s.bench, 200'000, 400'000);
    const auto ack = s.ask(Command::set_rate, {static_cast<std::uint8_t>(c.after_hz)});
    ASSERT_TRUE(ack.ok()) << protocol::to_string(ack.status);
    ASSERT_EQ(ack.payload_size, 1u);
    EXPECT_EQ(ack.payload[0], c.after_hz);
    const std::uint64_t changed_us = s.bench.rig().now_us();
    s.bench.run_until_us(changed_us + 420'000);
    const double after = frame_rate(s.bench, changed_us + 20'000, 400'000);
    std::printf("HIL %s rate %u -> %u Hz: frames at %.1f Hz before, %.1f Hz after\n",
                c.qmc ? "qmc5883l" : "hmc5883l", c.before_hz, c.after_hz, before, after);
    // Over 0.4 s the count is exact to a frame or two (the window's ends).
    EXPECT_NEAR(before, c.before_hz, 6.0);
    EXPECT_NEAR(after, c.after_hz, 6.0);
    if (c.qmc) {
      EXPECT_EQ(s.qmc().odr_hz(), c.after_hz);
    }
    const auto id = protocol::parse_identity(s.ask(Command::identify));
    ASSERT_TRUE(id.has_value());
    EXPECT_EQ(id->rate_hz, c.after_hz);
    s.expect_clean_stream();
  }
}

TEST(Commands, SelfTestPassesOnAHealthyHmc5883lWithTheDatasheetsReadings) {
  Streaming s(false);
  const auto ack = s.ask(Command::self_test);
  ASSERT_TRUE(ack.ok()) << protocol::to_string(ack.status);
  const auto reading = protocol::parse_self_test(ack);
  ASSERT_TRUE(reading.has_value());
  const auto judgement = protocol::judge_self_test(*reading);
  std::printf(
      "HIL self-test healthy HMC5883L (gain %u): +(%d, %d, %d) -(%d, %d, %d), limits "
      "%d..%d, %s, round trip %.1f ms simulated\n",
      reading->gain_code, reading->positive[0], reading->positive[1], reading->positive[2],
      reading->negative[0], reading->negative[1], reading->negative[2], judgement.low,
      judgement.high, judgement.pass ? "pass" : "fail",
      static_cast<double>(s.bench.round_trip_us()) / 1000);
  EXPECT_EQ(reading->gain_code, 5u);
  EXPECT_TRUE(judgement.pass) << (judgement.reasons.empty() ? "" : judgement.reasons[0]);
  // What the model placed for the kept bias measurements (not the settling ones at gain 1).
  EXPECT_EQ(reading->positive, s.hmc().last_positive_bias());
  EXPECT_EQ(reading->negative, s.hmc().last_negative_bias());
  // 1.16 Ga on X and Y, 1.08 Ga on Z at 390 LSB/Ga.
  EXPECT_EQ(reading->positive, (std::array<std::int16_t, 3>{452, 452, 421}));
  // The stream goes on at the session's gain, with no sample from the self-test in it.
  s.bench.run_until_us(s.bench.rig().now_us() + 200'000);
  s.expect_clean_stream();
}

TEST(Commands, SelfTestFailsOnABrokenAxisAndSaysWhich) {
  Streaming s(false);
  s.hmc().break_axis(1, 3);  // Y stuck at 3 counts
  const auto reading = protocol::parse_self_test(s.ask(Command::self_test));
  ASSERT_TRUE(reading.has_value());
  const auto judgement = protocol::judge_self_test(*reading);
  std::printf("HIL self-test HMC5883L, Y stuck at 3: +(%d, %d, %d) -(%d, %d, %d), %s: %s\n",
              reading->positive[0], reading->positive[1], reading->positive[2],
              reading->negative[0], reading->negative[1], reading->negative[2],
              judgement.pass ? "pass" : "fail",
              judgement.reasons.empty() ? "" : judgement.reasons[0].c_str());
  EXPECT_FALSE(judgement.pass);
  ASSERT_EQ(judgement.reasons.size(), 2u);
  EXPECT_EQ(judgement.reasons[0], "y positive bias 3 counts outside 243..575");
  EXPECT_EQ(judgement.reasons[1], "y negative bias 3 counts outside -575..-243");
}

TEST(Commands, Qmc5883lSelfTestIsNotSupported) {
  Streaming s(true);
  const auto ack = s.ask(Command::self_test);
  EXPECT_EQ(ack.status, AckStatus::not_supported);
  EXPECT_EQ(ack.payload_size, 0u);
  s.bench.run_until_us(s.bench.rig().now_us() + 100'000);
  s.expect_clean_stream();
}

// Nonsense is NAKed with its reason and the stream never stops.
TEST(Commands, NonsenseIsNakedAndTheStreamGoesOn) {
  for (bool qmc : {false, true}) {
    Streaming s(qmc);
    std::uint8_t unknown[MAGCAL_COMMAND_MAX_SIZE];
    const std::size_t unknown_size = magcal_command_encode(unknown, 900, 0x7E, nullptr, 0);
    s.bench.send_raw({unknown, unknown + unknown_size});
    auto nak = s.bench.await_ack(900);
    ASSERT_TRUE(nak.has_value());
    EXPECT_EQ(nak->status, AckStatus::unknown_command);

    // identify with an argument it does not take
    std::uint8_t extra[MAGCAL_COMMAND_MAX_SIZE];
    const std::uint8_t arg = 1;
    const std::size_t extra_size = magcal_command_encode(extra, 901, MAGCAL_CMD_IDENTIFY, &arg, 1);
    s.bench.send_raw({extra, extra + extra_size});
    nak = s.bench.await_ack(901);
    ASSERT_TRUE(nak.has_value());
    EXPECT_EQ(nak->status, AckStatus::malformed);

    // a corrupted CRC
    auto corrupt = protocol::encode_command(902, Command::identify);
    corrupt.back() ^= 0x01;
    s.bench.send_raw(corrupt);
    nak = s.bench.await_ack(902);
    ASSERT_TRUE(nak.has_value());
    EXPECT_EQ(nak->status, AckStatus::bad_crc);

    EXPECT_EQ(s.ask(Command::set_rate, {123}).status, AckStatus::unsupported_value);
    EXPECT_EQ(s.ask(Command::set_range, {9}).status, AckStatus::unsupported_value);
    EXPECT_EQ(s.ask(Command::stream, {7}).status, AckStatus::unsupported_value);
    // Line noise: no ack at all, and the next command is still understood.
    s.bench.send_raw({0x00, 0xA5, 0x13, 0xA5, 0x5C, 0x09, 0xFF, 0x5C, 0xA5});
    s.bench.run_until_us(s.bench.rig().now_us() + 20'000);
    EXPECT_TRUE(s.ask(Command::identify).ok());
    s.bench.run_until_us(s.bench.rig().now_us() + 100'000);
    s.expect_clean_stream();
  }
}

// A false header claiming four argument bytes holds a whole identify before its CRC fails: it is
// NAKed BAD_CRC (with the sequence it claimed, the identify's first bytes), and the identify is
// answered with no byte after it; a second identify whose first byte was held behind the first
// is answered too.
TEST(Commands, CommandsBehindAFalseHeaderAreAnsweredWithoutWaitingForMoreBytes) {
  Streaming s(false);
  const std::vector<std::uint8_t> false_header = {0xA5, 0x5C, 0x01, 0x07};
  auto stream = false_header;
  const auto first = protocol::encode_command(910, Command::identify);
  stream.insert(stream.end(), first.begin(), first.end());
  s.bench.send_raw(stream);
  const auto nak = s.bench.await_ack(0xA55C);
  ASSERT_TRUE(nak.has_value());
  EXPECT_EQ(nak->status, AckStatus::bad_crc);
  const auto alone = s.bench.await_ack(910);
  ASSERT_TRUE(alone.has_value());
  EXPECT_TRUE(alone->ok());

  stream = false_header;
  for (const std::uint16_t sequence : std::initializer_list<std::uint16_t>{911, 912}) {
    const auto identify = protocol::encode_command(sequence, Command::identify);
    stream.insert(stream.end(), identify.begin(), identify.end());
  }
  s.bench.send_raw(stream);
  for (const std::uint16_t sequence : std::initializer_list<std::uint16_t>{911, 912}) {
    const auto ack = s.bench.await_ack(sequence);
    ASSERT_TRUE(ack.has_value()) << sequence;
    EXPECT_TRUE(ack->ok()) << sequence;
  }
  s.expect_clean_stream();
}

// A gain change mid-stream: the frames after it carry the new gain code and counts made at
// it; the HMC5883L's first measurement after the write (still at the old gain) is not sent.
TEST(Commands, ARangeChangeTagsEveryFrameWithTheGainItWasMadeAt) {
  for (bool qmc : {false, true}) {
    Streaming s(qmc);
    const std::uint8_t gain = qmc ? 1 : 5;
    const auto ack = s.ask(Command::set_range, {gain});
    ASSERT_TRUE(ack.ok());
    s.bench.run_until_us(s.bench.rig().now_us() + 200'000);
    // magcald collects in counts here, so the change stops its session rather than mix two
    // gains (daemon/README.md): the session holds the frames before it, each the model's; all
    // frames, both gains, are checked from the bridge's bytes below.
    const Figures f = measure(s.bench, *s.model, 1'000'000);
    EXPECT_EQ(f.bad_crc, 0u);
    EXPECT_EQ(s.bench.status()["session"]["stop_reason"], "gain_changed");
    std::vector<Triple> before_change;
    for (const Measurement& m : s.model->measurements()) {
      if (!m.read || !m.for_frame || m.overflow) continue;
      if (m.gain_code == gain) break;
      before_change.push_back({m.x, m.y, m.z});
    }
    EXPECT_FALSE(before_change.empty());
    expect_same_samples(s.bench.samples(), before_change);
    // Decoded from the bridge's bytes in gauss: each frame converted by its own gain code must
    // be the model's counts over the gain the model made it at.
    protocol::DecoderOptions options;
    options.format = protocol::Format::binary;
    options.units = protocol::Units::gauss;
    options.chip = qmc ? protocol::Chip::qmc5883l : protocol::Chip::hmc5883l;
    auto decoder = protocol::make_decoder(options);
    std::vector<protocol::Sample> samples;
    decoder->feed(s.bench.capture().data(), s.bench.capture().size(), samples);
    std::vector<const Measurement*> sent;
    unsigned at_new_gain = 0;
    for (const Measurement& m : s.model->measurements()) {
      if (!m.read || !m.for_frame || m.overflow) continue;
      sent.push_back(&m);
      at_new_gain += m.gain_code == gain ? 1 : 0;
    }
    ASSERT_EQ(samples.size(), sent.size());
    EXPECT_GE(at_new_gain, 8u);  // 0.2 s at 50 or 75 Hz
    for (std::size_t i = 0; i < sent.size(); ++i) {
      const double lsb = *protocol::lsb_per_gauss(options.chip, sent[i]->gain_code);
      ASSERT_NEAR(samples[i].x, sent[i]->x / lsb, 1e-9) << "frame " << i;
      ASSERT_NEAR(samples[i].y, sent[i]->y / lsb, 1e-9) << "frame " << i;
    }
  }
}

TEST(Commands, StreamingStopsAndStartsWithoutAGap) {
  Streaming s(false);
  ASSERT_TRUE(s.ask(Command::stream, {0}).ok());
  const std::uint64_t stopped_us = s.bench.rig().now_us();
  s.bench.run_until_us(stopped_us + 300'000);
  EXPECT_EQ(s.bench.frames_between(stopped_us + 1000, stopped_us + 300'000), 0u);
  const auto id = protocol::parse_identity(s.ask(Command::identify));
  ASSERT_TRUE(id.has_value());
  EXPECT_FALSE(id->streaming);
  ASSERT_TRUE(s.ask(Command::stream, {1}).ok());
  const std::uint64_t started_us = s.bench.rig().now_us();
  s.bench.run_until_us(started_us + 300'000);
  EXPECT_NEAR(frame_rate(s.bench, started_us + 20'000, 260'000), 75.0, 6.0);
  s.expect_clean_stream();
}

TEST(Commands, SoftResetRestoresTheDefaults) {
  for (bool qmc : {false, true}) {
    Streaming s(qmc);
    ASSERT_TRUE(s.ask(Command::set_rate, {static_cast<std::uint8_t>(qmc ? 200 : 160)}).ok());
    ASSERT_TRUE(s.ask(Command::set_range, {static_cast<std::uint8_t>(qmc ? 1 : 3)}).ok());
    const auto reset = s.ask(Command::reset);
    EXPECT_TRUE(reset.ok());
    s.bench.run_until_us(s.bench.rig().now_us() + 100'000);
    const auto id = protocol::parse_identity(s.ask(Command::identify));
    ASSERT_TRUE(id.has_value());
    EXPECT_EQ(id->rate_hz, qmc ? 50u : 75u);
    EXPECT_EQ(id->gain_code, qmc ? 0u : 1u);
    EXPECT_TRUE(id->streaming);
    if (qmc) {
      EXPECT_EQ(s.qmc().odr_hz(), 50u);
    }
  }
}

// The whole chain: magcald's HTTP API -> its serial write -> the pty -> the firmware in simavr ->
// the chip model -> the ack back through the same stream.
TEST(Commands, SelfTestThroughMagcaldPassesHealthyAndFailsBrokenWithTheReason) {
  for (bool broken : {false, true}) {
    Streaming s(false);
    if (broken) s.hmc().break_axis(1, 3);
    // magcald identified the bridge at connect.
    ASSERT_TRUE(s.bench.while_simulating([&] {
      return wait_until([&] { return s.bench.daemon().status()["device"]["bridge"].is_object(); },
                        20s);
    }));
    EXPECT_EQ(s.bench.daemon().status()["device"]["bridge"]["chip"], "hmc5883l");
    const auto device = s.bench.while_simulating([&] { return s.bench.daemon().get("/device"); });
    ASSERT_EQ(device.status, 200) << device.body;
    EXPECT_EQ(device.json()["firmware"], "1.0");
    EXPECT_EQ(device.json()["rate_hz"], 75);
    const auto reply = s.bench.while_simulating([&] { return s.bench.daemon().post("/selftest"); });
    ASSERT_EQ(reply.status, 200) << reply.body;
    const auto result = reply.json();
    std::printf(
        "HIL via magcald, %s HMC5883L: POST /selftest %s (identify %.2f ms, self-test "
        "%.2f ms wall through the pty and simavr)\n",
        broken ? "broken" : "healthy", result.dump().c_str(),
        device.json()["round_trip_ms"].get<double>(), result["round_trip_ms"].get<double>());
    EXPECT_EQ(result["pass"].get<bool>(), !broken);
    if (broken) {
      ASSERT_FALSE(result["reasons"].empty());
      EXPECT_EQ(result["reasons"][0], "y positive bias 3 counts outside 243..575");
    } else {
      EXPECT_EQ(result["positive_bias"]["x"], 452);
    }
    s.expect_clean_stream();
  }
}

// A dozen clients asking identify while a self-test keeps the sketch from reading: the ones
// beyond what the bridge can hold (and beyond magcald's HTTP workers) wait, and all are answered
// with the data stream intact.
TEST(Commands, ADozenClientsAskingDuringASelfTestAreAllAnswered) {
  constexpr int kClients = 12;
  Streaming s(false);
  ASSERT_TRUE(s.bench.while_simulating([&] {
    return wait_until([&] { return s.bench.daemon().status()["device"]["bridge"].is_object(); },
                      20s);
  }));
  // The self-test reaches the bridge first: only then do the clients ask.
  const std::uint64_t delivered = s.bench.host_bytes_delivered();
  auto self_test =
      std::async(std::launch::async, [&] { return s.bench.daemon().post("/selftest"); });
  const std::uint64_t give_up_us = s.bench.rig().now_us() + 20'000'000;
  while (s.bench.host_bytes_delivered() < delivered + 9 && s.bench.rig().now_us() < give_up_us)
    s.bench.run_until_us(s.bench.rig().now_us() + 100, {}, 100);
  ASSERT_GE(s.bench.host_bytes_delivered(), delivered + 9);
  std::vector<std::future<magcal::testing::HttpResult>> clients;
  for (int i = 0; i < kClients; ++i)
    clients.push_back(
        std::async(std::launch::async, [&] { return s.bench.daemon().get("/device"); }));
  // The bridge is held (not simulated) until magcald wrote all it will before an ack: the six
  // identifies that fit beside the self-test.
  ASSERT_TRUE(wait_until([&] { return s.bench.host_bytes_waiting() >= 6 * 9; }, 20s));
  const auto statuses = s.bench.while_simulating([&] {
    std::vector<int> out;
    for (auto& client : clients) out.push_back(client.get().status);
    out.push_back(self_test.get().status);
    return out;
  });
  int answered = 0;
  for (int status : statuses) answered += status == 200 ? 1 : 0;
  std::printf("HIL %d clients asking identify during a self-test: %d of %d answered 200\n",
              kClients, answered, kClients + 1);
  EXPECT_EQ(answered, kClients + 1);
  s.expect_clean_stream();
}

// The overrun itself, staged so it must happen without flow control: a self-test (written by
// the test, as another host on the line would) and right behind it seven rate changes from
// magcald, 70 bytes, arriving while the sketch reads nothing for ~40 ms. The bridge holds 63;
// magcald must send no more than that before an ack.
TEST(Commands, RateChangesBehindASelfTestAreAllAnswered) {
  constexpr int kClients = 7;  // of magcald's 8 HTTP workers
  Streaming s(false);
  ASSERT_TRUE(s.bench.while_simulating([&] {
    return wait_until([&] { return s.bench.daemon().status()["device"]["bridge"].is_object(); },
                      20s);
  }));
  // The rate can be changed between sessions only.
  ASSERT_EQ(s.bench.while_simulating([&] { return s.bench.daemon().post("/stop").status; }), 200);
  // Each change asks identify first: those are answered, their acks held back from magcald.
  s.bench.hold_output(true);
  const std::size_t acks_before = s.bench.acks().size();
  std::vector<std::future<magcal::testing::HttpResult>> clients;
  for (int i = 0; i < kClients; ++i)
    clients.push_back(std::async(std::launch::async, [&] {
      return s.bench.daemon().post("/device/config", R"({"rate_hz": 75})");
    }));
  const std::uint64_t give_up_us = s.bench.rig().now_us() + 20'000'000;
  while (s.bench.acks().size() < acks_before + kClients && s.bench.rig().now_us() < give_up_us)
    s.bench.run_until_us(s.bench.rig().now_us() + 100, {}, 100);
  ASSERT_EQ(s.bench.acks().size(), acks_before + kClients);
  // The self-test goes in first; then magcald gets the acks and sends the rate changes behind it.
  const std::uint16_t self_test = s.bench.send_command(Command::self_test);
  s.bench.release_output();
  s.bench.hold_output(false);
  // As many as fit (six of 10 bytes); without flow control, all seven.
  ASSERT_TRUE(wait_until([&] { return s.bench.host_bytes_waiting() >= 9 + 6 * 10; }, 20s));
  const auto statuses = s.bench.while_simulating([&] {
    std::vector<int> out;
    for (auto& client : clients) out.push_back(client.get().status);
    return out;
  });
  int answered = 0;
  for (int status : statuses) answered += status == 200 ? 1 : 0;
  std::printf("HIL %d rate changes behind a self-test: %d answered 200\n", kClients, answered);
  EXPECT_EQ(answered, kClients);
  const auto ack = s.bench.await_ack(self_test);
  ASSERT_TRUE(ack.has_value());
  EXPECT_EQ(ack->status, AckStatus::ok);
}

// Commands the bridge never saw time out, and the room they took is given back: the next ones
// are sent and answered.
TEST(Commands, CommandsLostByADeafBridgeTimeOutAndTheNextAreAnswered) {
  constexpr int kClients = 8;  // one more than the bridge can hold unanswered
  Streaming s(false);
  ASSERT_TRUE(s.bench.while_simulating([&] {
    return wait_until([&] { return s.bench.daemon().status()["device"]["bridge"].is_object(); },
                      20s);
  }));
  const auto ask_all = [&] {
    std::vector<std::future<magcal::testing::HttpResult>> clients;
    for (int i = 0; i < kClients; ++i)
      clients.push_back(
          std::async(std::launch::async, [&] { return s.bench.daemon().get("/device"); }));
    std::vector<magcal::testing::HttpResult> out;
    for (auto& client : clients) out.push_back(client.get());
    return out;
  };
  s.bench.set_deaf(true);
  const auto lost = s.bench.while_simulating(ask_all, 600'000'000);
  for (const auto& reply : lost) {
    EXPECT_EQ(reply.status, 504) << reply.body;
    EXPECT_EQ(reply.json()["error"]["code"], "BRIDGE_TIMEOUT");
  }
  s.bench.set_deaf(false);
  const auto answered = s.bench.while_simulating(ask_all, 600'000'000);
  for (const auto& reply : answered) EXPECT_EQ(reply.status, 200) << reply.body;
  s.expect_clean_stream();
}

TEST(Commands, Qmc5883lSelfTestThroughMagcaldIs501) {
  Streaming s(true);
  const auto reply = s.bench.while_simulating([&] {
    wait_until([&] { return s.bench.daemon().status()["device"]["bridge"].is_object(); }, 20s);
    return s.bench.daemon().post("/selftest");
  });
  EXPECT_EQ(reply.status, 501) << reply.body;
  EXPECT_EQ(reply.json()["error"]["code"], "NOT_SUPPORTED");
}

TEST(Commands, NoSensorAnswersIdentifyAndNaksTheRest) {
  Bench bench(default_firmware());
  bench.run_until_us(300'000);
  const std::uint16_t seq = bench.send_command(Command::identify);
  const auto ack = bench.await_ack(seq);
  ASSERT_TRUE(ack.has_value());
  const auto id = protocol::parse_identity(*ack);
  ASSERT_TRUE(id.has_value());
  EXPECT_FALSE(id->chip.has_value());
  const std::uint16_t test = bench.send_command(Command::self_test);
  const auto nak = bench.await_ack(test);
  ASSERT_TRUE(nak.has_value());
  EXPECT_EQ(nak->status, AckStatus::no_sensor);
}

}  // namespace
}  // namespace magcal::hil
