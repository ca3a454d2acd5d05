// Helpers for the protocol tests: feed a byte stream to a decoder in different chunkings.
#pragma once

#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "magcal/protocol/decoder.hpp"

namespace magcal::protocol::testing {

using Bytes = std::vector<std::uint8_t>;

inline Bytes bytes_of(const std::string& text) {
  return Bytes(text.begin(), text.end());
}

inline Bytes concat(std::initializer_list<Bytes> parts) {
  Bytes all;
  for (const Bytes& p : parts) all.insert(all.end(), p.begin(), p.end());
  return all;
}

// A decoder's options for `format`, with the decoder's default unit and chip unless given.
inline DecoderOptions options_for(Format format, Units units = Units::counts,
                                  Chip chip = Chip::hmc5883l) {
  DecoderOptions o;
  o.format = format;
  o.units = units;
  o.chip = chip;
  return o;
}

struct Decoded {
  std::vector<Sample> samples;
  DecoderCounters counters;
  Format format = Format::automatic;
};

// chunk == 0: the whole stream in one feed; chunk > 0: fixed-size chunks.
inline Decoded decode(const DecoderOptions& options, const Bytes& stream, std::size_t chunk = 0) {
  auto decoder = make_decoder(options);
  Decoded result;
  if (chunk == 0) chunk = stream.size() == 0 ? 1 : stream.size();
  for (std::size_t i = 0; i < stream.size(); i += chunk) {
    decoder->feed(stream.data() + i, std::min(chunk, stream.size() - i), result.samples);
  }
  result.counters = decoder->counters();
  result.format = decoder->format();
  return result;
}

// Random chunk sizes in [1, max_chunk], including empty feeds now and then.
inline Decoded decode_random_chunks(const DecoderOptions& options, const Bytes& stream,
                                    std::uint64_t seed, std::size_t max_chunk = 100) {
  auto decoder = make_decoder(options);
  std::mt19937_64 rng(seed);
  Decoded result;
  std::size_t i = 0;
  while (i < stream.size()) {
    const std::size_t n = std::min<std::size_t>(rng() % (max_chunk + 1), stream.size() - i);
    decoder->feed(stream.data() + i, n, result.samples);
    i += n;
  }
  result.counters = decoder->counters();
  result.format = decoder->format();
  return result;
}

inline bool same_counters(const DecoderCounters& a, const DecoderCounters& b) {
  return a == b;
}

inline bool same_samples(const std::vector<Sample>& a, const std::vector<Sample>& b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (a[i].x != b[i].x || a[i].y != b[i].y || a[i].z != b[i].z || a[i].sequence != b[i].sequence)
      return false;
  }
  return true;
}

}  // namespace magcal::protocol::testing
