// The bridge firmware on a simulated ATmega328P (simavr) with datasheet models of the
// HMC5883L and QMC5883L on its I2C bus; its UART goes through a pty to the real magcald. Every
// measurement a model produced must reach magcald's samples exactly once, in order; the
// sequence gaps magcald counts must equal the measurements really lost.
//
// Simulated durations are short (the simulator runs the AVR at roughly real speed on one core),
// and every time below is simulated time from the AVR's clock.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "hil_bench.hpp"
#include "hmc5883l_model.hpp"
#include "qmc5883l_model.hpp"

namespace magcal::hil {
namespace {

enum class Chip { hmc5883l, qmc5883l };

struct RateCase {
  Chip chip;
  unsigned rate_hz;
  unsigned hmc_hz, qmc_hz;  // the firmware variant
};

std::string case_name(const ::testing::TestParamInfo<RateCase>& info) {
  return std::string(info.param.chip == Chip::hmc5883l ? "hmc5883l_" : "qmc5883l_") +
         std::to_string(info.param.rate_hz) + "hz";
}

// About 60 measurements at any rate, at least half a second.
std::uint64_t duration_us(unsigned rate_hz) {
  return std::max<std::uint64_t>(500'000, 60'000'000ull / rate_hz);
}

class EveryRate : public ::testing::TestWithParam<RateCase> {};

TEST_P(EveryRate, EveryMeasurementReachesMagcaldOnceInOrder) {
  const RateCase& p = GetParam();
  Bench bench(firmware(p.hmc_hz, p.qmc_hz));
  std::unique_ptr<ChipModel> model;
  if (p.chip == Chip::hmc5883l) {
    model = std::make_unique<Hmc5883lModel>(bench.rig().avr());
  } else {
    model = std::make_unique<Qmc5883lModel>(bench.rig().avr());
  }
  bench.rig().plug(model.get());
  const std::uint64_t end_us = duration_us(p.rate_hz);
  bench.run_until_us(end_us);
  const std::uint64_t period_us = 1'000'000 / p.rate_hz;
  const Figures f = measure(bench, *model, period_us);
  log_figures(case_name({p, 0}), f);

  expect_exactly_once(bench, *model, f);
  EXPECT_EQ(f.gaps, 0u);
  EXPECT_EQ(f.overflow, 0u);
  // Nothing lost but, at most, the last measurement still unread when the run ended.
  EXPECT_GE(f.read + 1, f.produced);
  // The measurements kept the rate: a run of T seconds at R Hz made R*T of them, give or take
  // the start-up (detection, the first measurement).
  const double expected = static_cast<double>(end_us) * 1e-6 * p.rate_hz;
  EXPECT_GE(static_cast<double>(f.produced), expected * 0.9 - 2);
  EXPECT_LE(static_cast<double>(f.produced), expected + 1);
  if (p.chip == Chip::qmc5883l) {
    const auto& qmc = static_cast<const Qmc5883lModel&>(*model);
    EXPECT_TRUE(qmc.set_reset_ok()) << "SET/RESET period register not set to 0x01";
    EXPECT_EQ(qmc.odr_hz(), p.rate_hz);
  } else {
    EXPECT_EQ(static_cast<const Hmc5883lModel&>(*model).unsupported_modes(), 0u);
  }
  EXPECT_EQ(bench.daemon().status()["device"]["sensor"], "present");
}

INSTANTIATE_TEST_SUITE_P(
    Bridge, EveryRate,
    ::testing::Values(RateCase{Chip::hmc5883l, 15, 15, 10}, RateCase{Chip::hmc5883l, 75, 75, 50},
                      RateCase{Chip::hmc5883l, 160, 160, 100}, RateCase{Chip::qmc5883l, 10, 15, 10},
                      RateCase{Chip::qmc5883l, 50, 75, 50}, RateCase{Chip::qmc5883l, 100, 160, 100},
                      RateCase{Chip::qmc5883l, 200, 160, 200}),
    case_name);

// Each fault scenario runs the highest rate of its chip, where timing is tightest.
struct FaultCase {
  Chip chip;
  unsigned rate_hz;
};
const FaultCase kFastHmc{Chip::hmc5883l, 160};
const FaultCase kFastQmc{Chip::qmc5883l, 200};

std::unique_ptr<ChipModel> make_model(Chip chip, AvrRig& rig) {
  if (chip == Chip::hmc5883l) return std::make_unique<Hmc5883lModel>(rig.avr());
  return std::make_unique<Qmc5883lModel>(rig.avr());
}

std::string chip_name(Chip chip) {
  return chip == Chip::hmc5883l ? "hmc5883l" : "qmc5883l";
}

class Faults : public ::testing::TestWithParam<FaultCase> {
 protected:
  std::string elf() const { return firmware(160, GetParam().chip == Chip::qmc5883l ? 200 : 100); }
  std::uint64_t period_us() const { return 1'000'000 / GetParam().rate_hz; }
  std::string name(const char* scenario) const {
    return chip_name(GetParam().chip) + " " + std::to_string(GetParam().rate_hz) + " Hz " +
           scenario;
  }
};

std::string fault_name(const ::testing::TestParamInfo<FaultCase>& info) {
  return chip_name(info.param.chip);
}

TEST_P(Faults, ReadGlitchesAreRetriedWithoutFalseGaps) {
  Bench bench(elf());
  auto model = make_model(GetParam().chip, bench.rig());
  bench.rig().plug(model.get());
  // One NACKed transaction every 7 ms of simulated time: each costs the firmware one retry.
  bench.run_until_us(800'000, [&](std::uint64_t t_us) {
    if (t_us > 100'000 && t_us % 7000 < 1000) model->nack_next(1);
  });
  const Figures f = measure(bench, *model, period_us());
  log_figures(name("read glitches"), f);
  EXPECT_GT(model->nacks_given(), 50u);
  expect_exactly_once(bench, *model, f);
  EXPECT_EQ(f.gaps, 0u);  // every glitch was retried: nothing was lost
}

TEST_P(Faults, AnOutageGivesGapsEqualToTheMeasurementsLost) {
  Bench bench(elf());
  auto model = make_model(GetParam().chip, bench.rig());
  bench.rig().plug(model.get());
  // 60 ms without an ACK: shorter than the firmware's 250 ms "unplugged" limit.
  model->nack_between(300'000, 360'000);
  bench.run_until_us(700'000);
  const Figures f = measure(bench, *model, period_us());
  log_figures(name("60 ms outage"), f);
  expect_exactly_once(bench, *model, f);
  // 60 ms at this rate is about this many slots; the exact figure is the model's timeline.
  const auto slots = 60'000 / period_us();
  EXPECT_GE(f.gaps, slots - 1);
  EXPECT_LE(f.gaps, slots + 2);
}

TEST_P(Faults, OverflowIsCountedAndDropped) {
  Bench bench(elf());
  auto model = make_model(GetParam().chip, bench.rig());
  bench.rig().plug(model.get());
  model->overflow_between(200'000, 300'000);
  bench.run_until_us(500'000);
  const Figures f = measure(bench, *model, period_us());
  log_figures(name("overflow for 100 ms"), f);
  std::uint64_t overflowed = 0;
  for (const Measurement& m : model->measurements()) overflowed += m.read && m.overflow ? 1 : 0;
  EXPECT_GE(overflowed, 100'000 / period_us() - 1);
  EXPECT_EQ(f.overflow, overflowed);
  expect_exactly_once(bench, *model, f);  // the overflowing ones are not among the samples
  EXPECT_EQ(f.gaps, 0u);
}

TEST_P(Faults, ABusHeldLowIsRecovered) {
  Bench bench(elf());
  auto model = make_model(GetParam().chip, bench.rig());
  bench.rig().plug(model.get());
  bench.run_until_us(300'000);
  // A slave stuck mid-byte: it lets SDA go after 5 clocks on SCL.
  bench.rig().hold_sda_low(5);
  bench.run_until_us(700'000);
  const Figures f = measure(bench, *model, period_us());
  log_figures(name("SDA held low"), f);
  EXPECT_FALSE(bench.rig().sda_held());
  EXPECT_EQ(bench.rig().bus_clears(), 1u);
  expect_exactly_once(bench, *model, f);
  // The firmware's 5 ms Wire timeout plus the bus clear cost a few slots at most.
  EXPECT_LE(f.gaps, 4u);
  // Measurements went on after the recovery.
  ASSERT_FALSE(model->measurements().empty());
  EXPECT_GT(model->measurements().back().t_us, 650'000u);
  EXPECT_TRUE(model->measurements().back().read || model->measurements().end()[-2].read);
}

TEST_P(Faults, NoSensorGivesHeartbeatsAndALateSensorIsPickedUp) {
  Bench bench(elf());
  bench.run_until_us(1'100'000);  // no chip on the bus
  bench.drain();
  auto c = bench.counters();
  // One heartbeat per 250 ms detection round, the first at start-up.
  EXPECT_GE(c["heartbeats"].get<std::uint64_t>(), 4u);
  EXPECT_EQ(c["frames_ok"].get<std::uint64_t>(), 0u);
  EXPECT_EQ(c["bad_crc"].get<std::uint64_t>(), 0u);
  auto status = bench.daemon().status();
  EXPECT_TRUE(status["device"]["connected"].get<bool>());
  EXPECT_EQ(status["device"]["sensor"], "none");
  EXPECT_NE(bench.daemon().log_text().find("bridge connected, no sensor"), std::string::npos);
  // `magcal decode` reads the same heartbeats from a capture of the bridge's bytes.
  {
    magcal::testing::TempDir dir("magcal-hil");
    const auto capture = dir.path() / "capture.bin";
    std::FILE* out = std::fopen(capture.c_str(), "wb");
    ASSERT_NE(out, nullptr);
    std::fwrite(bench.capture().data(), 1, bench.capture().size(), out);
    std::fclose(out);
    const std::string command = std::string(MAGCAL_PATH) + " decode --format binary " +
                                capture.string() + " > " + (dir.path() / "out").string() + " 2> " +
                                (dir.path() / "err").string();
    const int exit_status = std::system(command.c_str());
    ASSERT_TRUE(WIFEXITED(exit_status));
    EXPECT_EQ(WEXITSTATUS(exit_status), 1);  // `magcal decode`: 1 = no sample in the input
    std::ifstream err(dir.path() / "err");
    std::string counters, line;
    while (std::getline(err, line)) counters += line;
    EXPECT_NE(counters.find("\"heartbeats\": " + c["heartbeats"].dump()), std::string::npos)
        << counters;
    EXPECT_NE(counters.find("\"frames_ok\": 0"), std::string::npos) << counters;
  }

  auto model = make_model(GetParam().chip, bench.rig());
  bench.rig().plug(model.get());  // the sensor is plugged in
  bench.run_until_us(1'700'000);
  const Figures f = measure(bench, *model, period_us());
  log_figures(name("no sensor, then plugged in"), f);
  EXPECT_GT(f.received, 40u);
  expect_exactly_once(bench, *model, f);
  EXPECT_EQ(bench.daemon().status()["device"]["sensor"], "present");
}

TEST_P(Faults, AnUnpluggedSensorIsDetectedAgain) {
  Bench bench(elf());
  auto model = make_model(GetParam().chip, bench.rig());
  bench.rig().plug(model.get());
  bench.run_until_us(300'000);
  bench.rig().unplug(model.get());
  bench.run_until_us(900'000);
  bench.drain();
  // magcald judges by what each read brings: if the last readings and a heartbeat came in one
  // read (a slow daemon), the next heartbeat, 250 ms on, settles it. Run on until it has.
  while (bench.daemon().status()["device"]["sensor"] != "none" &&
         bench.rig().now_us() < 2'000'000) {
    bench.run_until_us(bench.rig().now_us() + 50'000);
    bench.drain();
  }
  EXPECT_EQ(bench.daemon().status()["device"]["sensor"], "none");
  const std::uint64_t before = bench.counters()["heartbeats"].get<std::uint64_t>();
  EXPECT_GE(before, 1u);
  // The same chip again, power-cycled: a fresh model, configured anew by the firmware.
  auto again = make_model(GetParam().chip, bench.rig());
  bench.rig().plug(again.get());
  bench.run_until_us(bench.rig().now_us() + 500'000);
  finish(bench, *again);
  bench.drain();
  const auto c = bench.counters();
  EXPECT_EQ(bench.daemon().status()["device"]["sensor"], "present");
  EXPECT_EQ(c["bad_crc"].get<std::uint64_t>(), 0u);
  EXPECT_EQ(c["sequence_restarts"].get<std::uint64_t>(), 0u);
  std::vector<Triple> want = expected_samples(model->measurements());
  const std::vector<Triple> second = expected_samples(again->measurements());
  want.insert(want.end(), second.begin(), second.end());
  expect_same_samples(bench.samples(), want);
  std::printf("HIL %s: samples %zu + %zu, heartbeats while unplugged %llu, gaps %llu\n",
              name("unplugged 600 ms").c_str(), expected_samples(model->measurements()).size(),
              second.size(), static_cast<unsigned long long>(before),
              static_cast<unsigned long long>(c["sequence_gaps"].get<std::uint64_t>()));
}

INSTANTIATE_TEST_SUITE_P(Bridge, Faults, ::testing::Values(kFastHmc, kFastQmc), fault_name);

}  // namespace
}  // namespace magcal::hil
