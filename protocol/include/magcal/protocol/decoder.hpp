// Streaming decoders for what a USB-serial bridge sends. Standard C++ only, no I/O: the caller
// reads bytes from wherever and feeds them in chunks of any size. The wire format of `binary` is
// specified in protocol/FORMAT.md and encoded by protocol/include/magcal/protocol/frame.h.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <iterator>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "magcal/protocol/frame.h"
#include "magcal/units.hpp"

namespace magcal::protocol {

enum class Format {
  binary,     // our framed format (FORMAT.md)
  ascii,      // "x,y,z", "x y z", "x=.. y=.. z=..", optional labels
  motioncal,  // "Raw:a,b,c,d,e,f,g,h,i", magnetometer = last three fields
  automatic,  // detect which of the above the stream carries
};

enum class Chip { hmc5883l, qmc5883l };

// What the decoders hand on (the one vocabulary, magcal/units.hpp):
// - counts: raw register counts as sent (motioncal: its integers, 0.1 uT each);
// - uT, gauss, mG: binary frames converted by their own chip and gain code (LSB/gauss from
//   the datasheet, below), so a gain change mid-stream stays correct; motioncal converted from
//   its 0.1 uT; ascii converted from DecoderOptions::text_units when that is physical, else
//   passed through unchanged (a text line carries no gain) -- output_units() says which.
using Units = magcal::Unit;
using magcal::parse_unit;
using magcal::to_string;

// One magnetometer reading in device axes.
struct Sample {
  double x = 0, y = 0, z = 0;
  std::optional<std::uint32_t> sequence;  // frame sequence number (binary only)
  std::optional<Chip> chip;               // the frame's chip id (binary only)
  std::optional<std::uint8_t> gain_code;  // the frame's gain code (binary only)
};

// What the decoder has seen and thrown away; what each counts is in kCounterFields below.
// Counters only grow.
struct DecoderCounters {
  std::uint64_t bytes_in = 0;
  std::uint64_t frames_ok = 0;
  std::uint64_t bad_crc = 0;
  std::uint64_t bad_header = 0;
  std::uint64_t bytes_discarded = 0;
  std::uint64_t sequence_gaps = 0;
  std::uint64_t sequence_restarts = 0;
  std::uint64_t overflow = 0;
  std::uint64_t bad_lines = 0;
  std::uint64_t lines_ignored = 0;
  std::uint64_t heartbeats = 0;

  DecoderCounters& operator+=(const DecoderCounters& other);
};

// Every counter once: its name (in /status "counters", `magcal decode`'s summary and, with
// "_total", /metrics), its member and what it counts (the /metrics HELP text). Whatever lists
// the counters walks this table, so none can be left out of one of them.
struct CounterField {
  const char* name;
  std::uint64_t DecoderCounters::*member;
  const char* help;
};
inline constexpr CounterField kCounterFields[] = {
    {"bytes_in", &DecoderCounters::bytes_in, "Bytes read from the device."},
    {"frames_ok", &DecoderCounters::frames_ok, "Frames or lines that produced a sample."},
    {"bad_crc", &DecoderCounters::bad_crc, "Binary frames whose CRC did not match."},
    {"bad_header", &DecoderCounters::bad_header, "Binary frames with a bad length or version."},
    {"bytes_discarded", &DecoderCounters::bytes_discarded, "Bytes dropped while resynchronising."},
    {"sequence_gaps", &DecoderCounters::sequence_gaps,
     "Frames lost, from jumps in the sequence number."},
    {"sequence_restarts", &DecoderCounters::sequence_restarts,
     "Sequence numbers that went back or repeated (a bridge reset; no gap counted)."},
    {"overflow", &DecoderCounters::overflow, "Readings with an axis in overflow (dropped)."},
    {"bad_lines", &DecoderCounters::bad_lines, "Text lines that did not parse."},
    {"lines_ignored", &DecoderCounters::lines_ignored,
     // Empty lines are skipped without a count.
     "Well-formed lines carrying no magnetometer sample (MotionCal Uni:, Cal1:, Cal2:)."},
    {"heartbeats", &DecoderCounters::heartbeats,
     "Heartbeat frames: the bridge is alive and has no sensor."},
};
static_assert(sizeof(DecoderCounters) == std::size(kCounterFields) * sizeof(std::uint64_t),
              "every DecoderCounters member needs its row in kCounterFields");

inline DecoderCounters& DecoderCounters::operator+=(const DecoderCounters& other) {
  for (const auto& field : kCounterFields) this->*field.member += other.*field.member;
  return *this;
}
inline DecoderCounters operator+(DecoderCounters a, const DecoderCounters& b) {
  return a += b;
}
inline bool operator==(const DecoderCounters& a, const DecoderCounters& b) {
  for (const auto& field : kCounterFields)
    if (a.*field.member != b.*field.member) return false;
  return true;
}

// Longest text line accepted, in bytes without its line end. A longer line is counted in
// bad_lines once and skipped up to the next CR or LF, so memory stays bounded.
inline constexpr std::size_t kMaxLineBytes = 256;

struct DecoderOptions {
  Format format = Format::automatic;
  Chip chip = Chip::hmc5883l;
  Units units = Units::counts;       // wanted unit of the samples handed on
  Units text_units = Units::counts;  // what an ascii line's numbers are in (declared by the user)
};

// The three numbers of one `ascii` line (no line end), in x, y, z order, as the ascii decoder
// reads them before its unit conversion and overflow check (FORMAT.md's grammar), or nullopt for
// a line it counts in bad_lines: also one longer than kMaxLineBytes or holding a byte outside
// printable ASCII and tab. `magcal fit` reads labelled lines of a file with it.
std::optional<std::array<double, 3>> parse_ascii_line(std::string_view line);

// The unit of the samples a decoder made with `options` hands on, once `detected` is the format
// it decodes (for `automatic`, before detection: options.units).
Units output_units(const DecoderOptions& options, Format detected);
// The option (of magcald and `magcal decode`) that output_units follows for `detected`, for
// advice: "--input-units" for ascii (a line's numbers stay in their declared unit, and counts
// have no gain to convert by), else "--units".
const char* units_option(Format detected);

// Why samples of `detected` cannot be had in options.units, as a usage error naming --units,
// or nullopt. MotionCal's integers are 0.1 uT, no register counts, so counts is refused for
// them: `magcal decode` and magcald refuse alike, from this one rule.
std::optional<std::string> units_refusal(const DecoderOptions& options, Format detected);

// Why a text decoder counted a line in bad_lines, for a person reading a file's bad lines
// (`magcal decode`); describe() words it.
enum class BadLineReason {
  no_number,      // no number on it: a header or a message
  number_count,   // not three numbers (BadLine::numbers says how many)
  grammar,        // three numbers, not in FORMAT.md's grammar (labels, glued or trailing words)
  not_motioncal,  // motioncal: no "Raw:" line of nine integers, nor another MotionCal record
  non_text_byte,  // a byte outside printable ASCII and tab (UART noise, a binary stream)
  overlong,       // longer than kMaxLineBytes
  not_finite,     // a value that is not finite once converted to the output unit
};

// One bad line: fixed size, no text kept, so a decoder's memory stays bounded.
struct BadLine {
  std::uint64_t line = 0;  // 1-based; LF, CR and CRLF each end one line
  BadLineReason reason = BadLineReason::grammar;
  std::size_t numbers = 0;  // the numbers on it (for a non-text byte or an overlong line, 0)
  unsigned char byte = 0;   // non_text_byte: the byte
};

// The first bad line of a stream, the first holding more than three numbers (a CSV of more
// columns than x, y, z) and the latest, each when there is one.
struct BadLines {
  std::optional<BadLine> first;
  std::optional<BadLine> first_wide;
  std::optional<BadLine> last;  // what the stream sends now (magcald's every-line-refused)
};

// "line 2: 9 numbers, where a line holds 3 (x, y, z)" and the like.
std::string describe(const BadLine& bad);

class Decoder {
 public:
  virtual ~Decoder() = default;
  // Feeds a chunk of bytes; appends every complete sample to `out`. Never throws for bad bytes.
  virtual void feed(const std::uint8_t* data, std::size_t size, std::vector<Sample>& out) = 0;
  virtual const DecoderCounters& counters() const = 0;
  // Bytes held of a frame or line not yet complete. At the end of an input they are a cut
  // frame or an unterminated line, counted by no counter (`magcal decode`: truncated_bytes).
  virtual std::size_t held_bytes() const = 0;
  // The format being decoded (for `automatic`, the detected one once known).
  virtual Format format() const = 0;
  // The bad lines to explain (text formats; binary frames have none).
  virtual BadLines bad_lines() const { return {}; }
  // The caller took a CRC-valid ack (command.hpp's AckParser) out of the stream before feeding
  // it: a binary bridge answered. `automatic`, still undecided, decides binary, as at a frame;
  // the other decoders ignore it.
  virtual void note_ack() {}
};

std::unique_ptr<Decoder> make_decoder(const DecoderOptions& options);

const char* to_string(Format format);  // "binary", "ascii", "motioncal", "auto"
const char* to_string(Chip chip);      // "hmc5883l", "qmc5883l"
std::optional<Format> parse_format(const std::string& text);  // also accepts "automatic"
std::optional<Chip> parse_chip(const std::string& text);      // any case, as units
// What parse_format (but `except`) and parse_chip take, as printed: "binary, ascii, motioncal,
// auto" and "hmc5883l, qmc5883l".
std::string format_names(std::initializer_list<Format> except = {});
std::string chip_names();
inline std::optional<Units> parse_units(const std::string& text) {
  return parse_unit(text);
}

// Sensitivity of a gain setting in LSB per gauss, from the datasheets:
//   HMC5883L CRB GN = 0..7 -> 1370, 1090, 820, 660, 440, 390, 330, 230 (default GN = 1)
//   QMC5883L CR1 (0x09) RNG bits 5:4 = 0 (+-2 G) -> 12000, 1 (+-8 G) -> 3000
// nullopt for a code the chip does not have. Inline: the binary decoder checks every frame's
// gain code with it, and an out-of-line call was 12 % of `magcal decode`.
inline std::optional<double> lsb_per_gauss(Chip chip, std::uint8_t gain_code) {
  // HMC5883L datasheet, Configuration Register B, "Gain Settings" table (LSB/Gauss).
  static constexpr std::array<double, 8> kHmc5883lLsbPerGauss = {1370, 1090, 820, 660,
                                                                 440,  390,  330, 230};
  // QMC5883L datasheet, control register 2 RNG: 2 G -> 12000 LSB/G, 8 G -> 3000 LSB/G.
  static constexpr std::array<double, 2> kQmc5883lLsbPerGauss = {12000, 3000};
  if (chip == Chip::hmc5883l) {
    if (gain_code < kHmc5883lLsbPerGauss.size()) return kHmc5883lLsbPerGauss[gain_code];
    return std::nullopt;
  }
  if (gain_code < kQmc5883lLsbPerGauss.size()) return kQmc5883lLsbPerGauss[gain_code];
  return std::nullopt;
}

// True for an axis count the chip writes when the axis is in overflow, not a reading: the
// HMC5883L's -4096 (frame.h MAGCAL_HMC5883L_OVERFLOW), the QMC5883L's saturated -32768 and 32767
// (it also sets OVL). The decoders drop a reading with such an axis, in frames and in text
// lines of counts; `magcal fit` drops such samples of a file in counts.
inline bool is_overflow_count(Chip chip, double count) {
  if (chip == Chip::hmc5883l) return count == MAGCAL_HMC5883L_OVERFLOW;
  return count == INT16_MIN || count == INT16_MAX;
}

// The chip id byte of a binary frame (frame.h MAGCAL_CHIP_*).
std::uint8_t chip_id(Chip chip);

}  // namespace magcal::protocol
