// The simulator's answers to the bridge's commands (protocol/FORMAT.md), read back with the
// host's own AckParser and decoders: the same contract the firmware keeps in the HIL tests.
#include <gtest/gtest.h>

#include <cmath>

#include "magcal/protocol/command.hpp"
#include "magcal/sim/simulator.hpp"

namespace magcal::sim {
namespace {

using protocol::AckStatus;
using protocol::Command;

protocol::Ack ask(BridgeSimulator& sim, Command command,
                  std::initializer_list<std::uint8_t> args = {}, std::uint16_t sequence = 7) {
  const auto bytes = protocol::encode_command(sequence, command, args);
  protocol::CommandParser parser;
  std::vector<protocol::CommandFrame> frames;
  parser.feed(bytes.data(), bytes.size(), frames);
  EXPECT_EQ(frames.size(), 1u);
  std::vector<std::uint8_t> out;
  sim.command(frames.at(0), out);
  protocol::AckParser acks;
  std::vector<protocol::Ack> answers;
  acks.feed(out.data(), out.size(), answers);
  EXPECT_EQ(answers.size(), 1u);
  EXPECT_EQ(answers.at(0).sequence, sequence);
  return answers.at(0);
}

TEST(SimCommands, ATextFormatAnswersNothingAsASketchPrintingLinesDoes) {
  for (protocol::Format format : {protocol::Format::ascii, protocol::Format::motioncal}) {
    SCOPED_TRACE(protocol::to_string(format));
    SimOptions o;
    o.format = format;
    BridgeSimulator sim(o);
    const auto bytes = protocol::encode_command(1, Command::identify, {});
    protocol::CommandParser parser;
    std::vector<protocol::CommandFrame> frames;
    parser.feed(bytes.data(), bytes.size(), frames);
    ASSERT_EQ(frames.size(), 1u);
    std::vector<std::uint8_t> out;
    sim.command(frames[0], out);
    EXPECT_TRUE(out.empty());
  }
}

TEST(SimCommands, AnswerAsTheFirmwareDoes) {
  SimOptions o;
  o.rate_hz = 75;
  BridgeSimulator sim(o);
  const auto id = protocol::parse_identity(ask(sim, Command::identify));
  ASSERT_TRUE(id.has_value());
  EXPECT_EQ(id->chip, protocol::Chip::hmc5883l);
  EXPECT_EQ(id->rate_hz, 75u);
  EXPECT_EQ(id->gain_code, 1u);

  EXPECT_EQ(ask(sim, Command::set_rate, {123}).status, AckStatus::unsupported_value);
  EXPECT_TRUE(ask(sim, Command::set_rate, {160}).ok());
  EXPECT_EQ(sim.options().rate_hz, 160);
  EXPECT_EQ(ask(sim, Command::set_range, {8}).status, AckStatus::unsupported_value);
  EXPECT_TRUE(ask(sim, Command::stream, {0}).ok());
  EXPECT_FALSE(sim.streaming());

  const auto reading = protocol::parse_self_test(ask(sim, Command::self_test));
  ASSERT_TRUE(reading.has_value());
  EXPECT_TRUE(protocol::judge_self_test(*reading).pass);

  EXPECT_TRUE(ask(sim, Command::reset).ok());
  EXPECT_EQ(sim.options().rate_hz, 75);
  EXPECT_TRUE(sim.streaming());

  // Unknown code and a damaged CRC: NAKs, nothing changed.
  std::uint8_t frame[MAGCAL_COMMAND_MAX_SIZE];
  const std::size_t n = magcal_command_encode(frame, 3, 0x42, nullptr, 0);
  protocol::CommandParser parser;
  std::vector<protocol::CommandFrame> frames;
  parser.feed(frame, n, frames);
  frame[n - 1] ^= 0x10;
  parser.feed(frame, n, frames);
  ASSERT_EQ(frames.size(), 2u);
  std::vector<std::uint8_t> out;
  sim.command(frames[0], out);
  sim.command(frames[1], out);
  protocol::AckParser acks;
  std::vector<protocol::Ack> answers;
  acks.feed(out.data(), out.size(), answers);
  ASSERT_EQ(answers.size(), 2u);
  EXPECT_EQ(answers[0].status, AckStatus::unknown_command);
  EXPECT_EQ(answers[1].status, AckStatus::bad_crc);
}

TEST(SimCommands, QmcHasNoSelfTestAndAStuckAxisFailsIt) {
  SimOptions qmc;
  qmc.chip = protocol::Chip::qmc5883l;
  qmc.gain_code = 0;
  BridgeSimulator q(qmc);
  EXPECT_EQ(ask(q, Command::self_test).status, AckStatus::not_supported);

  SimOptions broken;
  broken.stuck_axis = 2;
  BridgeSimulator b(broken);
  const auto reading = protocol::parse_self_test(ask(b, Command::self_test));
  ASSERT_TRUE(reading.has_value());
  const auto judgement = protocol::judge_self_test(*reading);
  EXPECT_FALSE(judgement.pass);
  ASSERT_FALSE(judgement.reasons.empty());
  EXPECT_EQ(judgement.reasons[0], "z positive bias 17 counts outside 243..575");
}

// A range change keeps the field and changes the counts in proportion to the sensitivity, so
// the daemon's per-frame conversion gives the same microtesla on both sides of it.
TEST(SimCommands, ARangeChangeKeepsTheFieldInPhysicalUnits) {
  SimOptions o;
  o.noise_counts = 0;
  o.turn_deg_per_frame = 1e-9;  // the device held still
  BridgeSimulator sim(o);
  std::vector<std::uint8_t> bytes;
  sim.next_frame(bytes);
  EXPECT_TRUE(ask(sim, Command::set_range, {5}).ok());
  sim.next_frame(bytes);
  protocol::DecoderOptions options;
  options.format = protocol::Format::binary;
  options.units = protocol::Units::microtesla;
  auto decoder = protocol::make_decoder(options);
  std::vector<protocol::Sample> samples;
  decoder->feed(bytes.data(), bytes.size(), samples);
  ASSERT_EQ(samples.size(), 2u);
  EXPECT_EQ(samples[0].gain_code, 1);
  EXPECT_EQ(samples[1].gain_code, 5);
  // Rounded to counts at 390 LSB/G: within half a count at each gain, 0.05 + 0.13 uT.
  EXPECT_NEAR(samples[1].x, samples[0].x, 0.2);
  EXPECT_NEAR(samples[1].y, samples[0].y, 0.2);
  EXPECT_NEAR(samples[1].z, samples[0].z, 0.2);
}

}  // namespace
}  // namespace magcal::sim
