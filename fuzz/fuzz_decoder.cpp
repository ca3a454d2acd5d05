// One fuzz target per decoder (MAGCAL_FUZZ_FORMAT picks it). The invariants, any of which
// failing aborts:
//  - chunking does not matter: whole input == chunks cut by the input's own bytes
//  - every sample is finite and within what the format can carry
//  - counters are consistent: bytes_in == size, frames_ok == samples, discarded <= bytes_in;
//    binary: every byte is discarded, in a consumed frame, or among the <16 still held
// Built with libFuzzer when MAGCAL_FUZZ=ON, and always as a plain program that replays the
// files of a corpus directory (fuzz/corpus/<name>/, replay_main.cpp), registered as a ctest test.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "magcal/protocol/decoder.hpp"

namespace {

using magcal::protocol::DecoderCounters;
using magcal::protocol::DecoderOptions;
using magcal::protocol::Format;
using magcal::protocol::Sample;
using magcal::protocol::Units;

constexpr Format kFormat = Format::MAGCAL_FUZZ_FORMAT;

void check(bool ok, const char* what) {
  if (!ok) {
    std::fprintf(stderr, "fuzz invariant violated: %s\n", what);
    std::abort();
  }
}

struct Result {
  std::vector<Sample> samples;
  DecoderCounters counters;
  Format format = Format::automatic;
};

Result decode(const DecoderOptions& options, const std::uint8_t* data, std::size_t size,
              bool chunked) {
  auto decoder = magcal::protocol::make_decoder(options);
  Result r;
  if (!chunked) {
    decoder->feed(data, size, r.samples);
  } else {
    // Chunk sizes 1..32 taken from the input itself, so the fuzzer explores the cuts too, with
    // an empty feed now and then.
    std::size_t i = 0, k = 0;
    while (i < size) {
      const std::uint8_t pick = data[k++ % size];
      if (pick & 32u) decoder->feed(data + i, 0, r.samples);
      const std::size_t n = std::min<std::size_t>(1u + (pick & 31u), size - i);
      decoder->feed(data + i, n, r.samples);
      i += n;
    }
  }
  r.counters = decoder->counters();
  r.format = decoder->format();
  return r;
}

bool same(const Result& a, const Result& b) {
  if (a.samples.size() != b.samples.size() || a.format != b.format) return false;
  for (std::size_t i = 0; i < a.samples.size(); ++i) {
    const Sample &s = a.samples[i], &t = b.samples[i];
    if (s.x != t.x || s.y != t.y || s.z != t.z || s.sequence != t.sequence) return false;
  }
  return a.counters == b.counters;
}

void check_result(const Result& r, std::size_t size, std::uint64_t line_ends, Units units) {
  const DecoderCounters& c = r.counters;
  check(c.bytes_in == size, "bytes_in == input size");
  check(c.bytes_discarded <= c.bytes_in, "bytes_discarded <= bytes_in");
  check(c.frames_ok == r.samples.size(), "frames_ok == samples emitted");
  const Format decoded_as = r.format;
  for (const Sample& s : r.samples) {
    check(std::isfinite(s.x) && std::isfinite(s.y) && std::isfinite(s.z), "finite sample");
    if (decoded_as == Format::binary) {
      // int16 counts; in uT at most 32768 counts / 230 LSB/G * 100 uT/G.
      const double limit = units == Units::counts ? 32768 : 32768 * 100.0 / 230;
      check(std::abs(s.x) <= limit && std::abs(s.y) <= limit && std::abs(s.z) <= limit,
            "binary sample within int16 range");
      check(s.sequence.has_value() && *s.sequence < 65536, "binary sample has a 16-bit sequence");
    } else {
      check(!s.sequence.has_value(), "text samples carry no sequence");
    }
  }
  if (decoded_as == Format::binary) {
    const std::uint64_t in_frames = 16 * (c.frames_ok + c.overflow + c.heartbeats);
    check(in_frames + c.bytes_discarded <= c.bytes_in, "frame bytes + discarded <= bytes_in");
    check(c.bytes_in - in_frames - c.bytes_discarded < 16, "fewer than 16 bytes held");
  } else if (decoded_as == Format::ascii || decoded_as == Format::motioncal) {
    check(c.bad_crc == 0 && c.bad_header == 0 && c.sequence_gaps == 0, "no binary counters");
    // Every counted line ended at a CR/LF, except at most one overlong line still running.
    check(c.frames_ok + c.overflow + c.bad_lines + c.lines_ignored <= line_ends + 1,
          "at most one counted line per line end");
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  std::uint64_t line_ends = 0;
  for (std::size_t i = 0; i < size; ++i) line_ends += (data[i] == '\n' || data[i] == '\r') ? 1 : 0;
  for (Units units : {Units::counts, Units::microtesla}) {
    DecoderOptions options;
    options.format = kFormat;
    options.units = units;
    options.chip =
        (data[0] & 1u) ? magcal::protocol::Chip::qmc5883l : magcal::protocol::Chip::hmc5883l;
    const Result whole = decode(options, data, size, false);
    check_result(whole, size, line_ends, units);
    const Result chunked = decode(options, data, size, true);
    check(same(whole, chunked), "chunked decode == whole decode");
  }
  return 0;
}
