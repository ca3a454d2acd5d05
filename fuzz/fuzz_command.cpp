// Fuzz target for the command parsers: the host's (command.hpp, what the simulator and the
// simulated bridge use) and the bridge firmware's (firmware/hmc5883-bridge/command_parser.cpp,
// built for the host). The invariants, any of which failing aborts:
//  - chunking does not matter: whole input == chunks cut by the input's own bytes == bytewise
//  - the frames are those of the resync policy written out plainly (reference() below): at each
//    position a complete frame with a good header is handed out; a good CRC skips its bytes,
//    anything else skips one byte; a good header cut off by the end stops the scan (held)
//  - the firmware's parser, fed one byte at a time, hands out the same frames
//  - every CRC-valid frame handed out is in the input: re-encoded, its bytes occur there
// Built with libFuzzer when MAGCAL_FUZZ=ON, and always as a plain program that replays the
// files of a corpus directory (fuzz/corpus/command/, replay_main.cpp), registered as a ctest test.
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "command_parser.h"
#include "magcal/protocol/command.hpp"

namespace {

using magcal::protocol::CommandFrame;
using magcal::protocol::CommandParser;

void check(bool ok, const char* what) {
  if (!ok) {
    std::fprintf(stderr, "fuzz invariant violated: %s\n", what);
    std::abort();
  }
}

// chunk: 0 whole, 1 byte by byte, else chunks of 1..16 bytes picked by the input's own bytes.
std::vector<CommandFrame> parse(const std::uint8_t* data, std::size_t size, unsigned chunk) {
  CommandParser parser;
  std::vector<CommandFrame> out;
  std::size_t i = 0, k = 0;
  while (i < size) {
    std::size_t n = size - i;
    if (chunk == 1) n = 1;
    if (chunk > 1) n = std::min<std::size_t>(1u + (data[k++ % size] & 15u), n);
    parser.feed(data + i, n, out);
    i += n;
  }
  return out;
}

CommandFrame frame_at(const std::uint8_t* h, bool crc_ok) {
  CommandFrame frame;
  frame.sequence = static_cast<std::uint16_t>((h[4] << 8) | h[5]);
  frame.command = h[6];
  frame.arg_count = h[3] - 3u;
  std::copy(h + 7, h + 7 + frame.arg_count, frame.args.begin());
  frame.crc_ok = crc_ok;
  return frame;
}

std::vector<CommandFrame> reference(const std::uint8_t* data, std::size_t size) {
  std::vector<CommandFrame> out;
  std::size_t p = 0;
  while (p < size) {
    const std::uint8_t* h = data + p;
    const std::size_t left = size - p;
    const bool header_ok = h[0] == MAGCAL_FRAME_SYNC0 &&
                           (left < 2 || h[1] == MAGCAL_COMMAND_SYNC1) &&
                           (left < 3 || h[2] == MAGCAL_COMMAND_VERSION) &&
                           (left < 4 || (h[3] >= 3 && h[3] <= 3 + MAGCAL_CMD_MAX_ARGS));
    if (!header_ok) {
      ++p;
      continue;
    }
    if (left < 4 || left < 6u + h[3]) break;  // held at the end
    const std::size_t length = h[3];
    const auto sent = static_cast<std::uint16_t>((h[4 + length] << 8) | h[5 + length]);
    const bool crc_ok = magcal_crc16_ccitt_false(h + 2, 2 + length) == sent;
    out.push_back(frame_at(h, crc_ok));
    p += crc_ok ? 6 + length : 1;
  }
  return out;
}

std::vector<CommandFrame> bridge_parse(const std::uint8_t* data, std::size_t size) {
  bridge::CommandParser parser;
  std::vector<CommandFrame> out;
  for (std::size_t i = 0; i < size; ++i) {
    parser.push(data[i]);
    bridge::CommandFrame f{};
    while (parser.next(f)) {
      CommandFrame frame;
      frame.sequence = f.sequence;
      frame.command = f.command;
      frame.arg_count = f.arg_count;
      check(f.arg_count <= MAGCAL_CMD_MAX_ARGS, "bridge: arguments within their maximum");
      std::copy(f.args, f.args + f.arg_count, frame.args.begin());
      frame.crc_ok = f.crc_ok;
      out.push_back(frame);
    }
  }
  return out;
}

bool same(const std::vector<CommandFrame>& a, const std::vector<CommandFrame>& b) {
  return std::equal(
      a.begin(), a.end(), b.begin(), b.end(), [](const CommandFrame& x, const CommandFrame& y) {
        return x.sequence == y.sequence && x.command == y.command && x.crc_ok == y.crc_ok &&
               x.arg_count == y.arg_count &&
               std::equal(x.args.begin(), x.args.begin() + x.arg_count, y.args.begin());
      });
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const std::vector<CommandFrame> whole = parse(data, size, 0);
  check(same(whole, parse(data, size, 1)), "bytewise parse == whole parse");
  check(same(whole, parse(data, size, 2)), "chunked parse == whole parse");
  check(same(whole, reference(data, size)), "frames == the resync policy's frames");
  check(same(whole, bridge_parse(data, size)), "firmware's frames == host's frames");
  for (const CommandFrame& frame : whole) {
    check(frame.arg_count <= MAGCAL_CMD_MAX_ARGS, "arguments within their maximum");
    if (!frame.crc_ok) continue;
    std::uint8_t bytes[MAGCAL_COMMAND_MAX_SIZE];
    const std::size_t n = magcal_command_encode(bytes, frame.sequence, frame.command,
                                                frame.args.data(), frame.arg_count);
    check(std::search(data, data + size, bytes, bytes + n) != data + size,
          "a frame handed out is in the input");
  }
  return 0;
}
