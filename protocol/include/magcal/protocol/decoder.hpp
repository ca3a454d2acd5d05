// Streaming decoders for what a USB-serial bridge sends. Standard C++ only, no I/O: the caller
// reads bytes from wherever and feeds them in chunks of any size. The wire format of `binary` is
// specified in protocol/FORMAT.md and encoded by protocol/include/magcal/protocol/frame.h.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace magcal::protocol {

enum class Format {
  binary,     // our framed format (FORMAT.md)
  ascii,      // "x,y,z", "x y z", "x=.. y=.. z=..", optional labels
  motioncal,  // "Raw:a,b,c,d,e,f,g,h,i", magnetometer = last three fields
  automatic,  // detect which of the above the stream carries
};

enum class Chip { hmc5883l, qmc5883l };

enum class Units {
  counts,      // raw register counts as sent
  microtesla,  // converted with the gain's LSB/gauss from the datasheet (binary frames only)
};

// One magnetometer reading in device axes.
struct Sample {
  double x = 0, y = 0, z = 0;
  std::optional<std::uint32_t> sequence;  // frame sequence number (binary only)
};

// What the decoder has seen and thrown away. Counters only grow.
struct DecoderCounters {
  std::uint64_t bytes_in = 0;         // bytes fed in
  std::uint64_t frames_ok = 0;        // frames/lines that produced a sample
  std::uint64_t bad_crc = 0;          // binary frames whose CRC did not match
  std::uint64_t bad_header = 0;       // binary frames with a bad length or version
  std::uint64_t bytes_discarded = 0;  // bytes dropped while resyncing
  std::uint64_t sequence_gaps = 0;    // frames lost, from jumps in the sequence number
  std::uint64_t overflow = 0;         // readings with an axis in overflow (dropped)
  std::uint64_t bad_lines = 0;        // text lines that did not parse (ascii/motioncal)
};

struct DecoderOptions {
  Format format = Format::automatic;
  Chip chip = Chip::hmc5883l;
  Units units = Units::counts;
};

class Decoder {
 public:
  virtual ~Decoder() = default;
  // Feeds a chunk of bytes; appends every complete sample to `out`. Never throws for bad bytes.
  virtual void feed(const std::uint8_t* data, std::size_t size, std::vector<Sample>& out) = 0;
  virtual const DecoderCounters& counters() const = 0;
  // The format being decoded (for `automatic`, the detected one once known).
  virtual Format format() const = 0;
};

std::unique_ptr<Decoder> make_decoder(const DecoderOptions& options);

const char* to_string(Format format);
const char* to_string(Chip chip);
std::optional<Format> parse_format(const std::string& text);
std::optional<Chip> parse_chip(const std::string& text);

}  // namespace magcal::protocol
