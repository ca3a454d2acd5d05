// `magcal decode` on a live bridge's tty, as firmware/hmc5883-bridge/README.md has it run after
// flashing: the tty never ends, so Ctrl-C (or SIGTERM) is what makes it print its counters.
// The test plays the bridge on a pseudo-tty.
#include <gtest/gtest.h>

#include <algorithm>
#include <csignal>
#include <filesystem>
#include <string>
#include <vector>

#include "daemon_harness.hpp"
#include "magcal/protocol/frame.h"
#include "process_run.hpp"
#include "temp_dir.hpp"
#include "text_files.hpp"

using namespace std::chrono_literals;
using namespace magcal::testing;

namespace {

std::vector<std::uint8_t> reading(std::uint16_t sequence, std::int16_t x) {
  std::uint8_t registers[6];
  magcal_pack_registers(registers, MAGCAL_CHIP_HMC5883L, x, -100, 200);
  std::vector<std::uint8_t> bytes(MAGCAL_FRAME_SIZE);
  magcal_frame_encode(bytes.data(), sequence, MAGCAL_CHIP_HMC5883L, 1, registers);
  return bytes;
}

// The samples printed so far, lines of stdout.
std::size_t lines_in(const std::filesystem::path& file) {
  const std::string text = read_text(file);
  return static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n'));
}

}  // namespace

TEST(DecodeOnATty, AStopSignalPrintsTheCountersThenEndsItAsTheSignalWould) {
  // As an interactive shell runs it: a test run started in the background (a script's `&`)
  // would hand on an ignored SIGINT, which decode keeps ignoring.
  std::signal(SIGINT, SIG_DFL);
  for (const int signal_number : {SIGINT, SIGTERM}) {
    SCOPED_TRACE(signal_number);
    PtyPair bridge;
    TempDir scratch("decode-tty");
    const pid_t decode =
        spawn({MAGCAL_PATH, "decode", "--format", "binary", bridge.slave_path()}, scratch.path());
    bridge.write(reading(1, 10));
    bridge.write(reading(2, 20));
    std::vector<std::uint8_t> corrupted = reading(3, 30);
    corrupted[8] ^= 0x01;  // a data byte: the CRC no longer matches
    bridge.write(corrupted);
    std::vector<std::uint8_t> heartbeat(MAGCAL_FRAME_SIZE);
    magcal_heartbeat_encode(heartbeat.data(), 4);
    bridge.write(heartbeat);
    bridge.write(reading(4, 40));
    // The last reading printed: everything before it was decoded, and decode waits on the tty.
    ASSERT_TRUE(wait_until([&] { return lines_in(scratch.path() / "stdout") == 3; }, 10s))
        << read_text(scratch.path() / "stdout");
    EXPECT_EQ(read_text(scratch.path() / "stderr"), "") << "counters before the signal";
    ASSERT_EQ(::kill(decode, signal_number), 0);
    const RunResult result = finish(decode, scratch.path(), 20s);
    EXPECT_EQ(result.exit_code, 128 + signal_number) << result.err;
    EXPECT_EQ(result.out, "10 -100 200\n20 -100 200\n40 -100 200\n");
    for (const std::string counter :
         {"\"frames_ok\": 3", "\"bad_crc\": 1", "\"heartbeats\": 1", "\"format\": \"binary\""})
      EXPECT_NE(result.err.find(counter), std::string::npos) << counter << " in " << result.err;
  }
}
