// The text decoders: `ascii` ("x,y,z", "x y z", "x=.. y=.. z=..", optional labels) and
// `motioncal` ("Raw:ax,ay,az,gx,gy,gz,mx,my,mz"). Both cut the stream into lines the same way.
//
// Resync policy: a line ends at CR or LF (so CRLF is a line and an empty line, which is skipped
// without a count). A line that does not parse is counted in bad_lines and dropped whole;
// decoding resumes with the next line; so is one whose reading is not finite once converted to
// the output unit. A line longer than kMaxLineBytes is counted once and
// skipped up to the next CR/LF, so memory is bounded. Any byte outside printable ASCII (and tab)
// makes its line bad: that is how UART noise usually shows, and it keeps a binary stream from
// being read as text.
#include <array>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <optional>
#include <string_view>

#include "decoders.hpp"
#include "magcal/motioncal_format.hpp"

namespace magcal::protocol::detail {
namespace {

bool is_text_byte(unsigned char c) {
  return c == '\t' || (c >= 0x20 && c < 0x7F);
}

// Parses a decimal number at the front of `text` (sign, digits, optional fraction, optional
// exponent; no "inf"/"nan"). Returns the number of characters used, 0 if none.
std::size_t parse_number(std::string_view text, double& value) {
  std::size_t i = 0;
  if (i < text.size() && (text[i] == '+' || text[i] == '-')) ++i;
  std::size_t digits = 0;
  while (i < text.size() && std::isdigit(static_cast<unsigned char>(text[i]))) ++i, ++digits;
  if (i < text.size() && text[i] == '.') {
    ++i;
    while (i < text.size() && std::isdigit(static_cast<unsigned char>(text[i]))) ++i, ++digits;
  }
  if (digits == 0) return 0;
  if (i < text.size() && (text[i] == 'e' || text[i] == 'E')) {
    std::size_t j = i + 1;
    if (j < text.size() && (text[j] == '+' || text[j] == '-')) ++j;
    std::size_t exponent_digits = 0;
    while (j < text.size() && std::isdigit(static_cast<unsigned char>(text[j])))
      ++j, ++exponent_digits;
    if (exponent_digits > 0) i = j;
  }
  // from_chars does not take a leading '+'.
  const std::size_t start = text[0] == '+' ? 1 : 0;
  const auto result = std::from_chars(text.data() + start, text.data() + i, value);
  if (result.ec != std::errc() || result.ptr != text.data() + i || !std::isfinite(value)) return 0;
  return i;
}

// The axis a label names ("x", "X", "mx", "magX", "mag_x" -> 0..2), or -1.
int axis_of_label(std::string_view label) {
  if (label.empty()) return -1;
  switch (std::tolower(static_cast<unsigned char>(label.back()))) {
    case 'x':
      return 0;
    case 'y':
      return 1;
    case 'z':
      return 2;
    default:
      return -1;
  }
}

bool same_prefix(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i + 1 < a.size(); ++i) {
    if (std::tolower(static_cast<unsigned char>(a[i])) !=
        std::tolower(static_cast<unsigned char>(b[i])))
      return false;
  }
  return true;
}

// Unit words a sketch may print after the numbers ("X: 1 Y: 2 Z: 3 uT"); ignored.
bool is_unit_word(std::string_view word) {
  for (std::string_view unit :
       {"uT", "ut", "nT", "mG", "mGa", "G", "Ga", "gauss", "Gauss", "counts", "LSB"}) {
    if (word == unit) return true;
  }
  return false;
}

bool is_separator(char c) {
  return c == ' ' || c == '\t' || c == ',' || c == ';' || c == '|' || c == '(' || c == ')' ||
         c == '[' || c == ']';
}

// The numbers on a line that does not parse, for its reason: words that start as a number
// ("12", "-3.5e2", "300uT"), between separators, ':' and '='.
std::size_t count_numbers(std::string_view line) {
  std::size_t numbers = 0;
  std::size_t i = 0;
  while (i < line.size()) {
    if (is_separator(line[i]) || line[i] == ':' || line[i] == '=') {
      ++i;
      continue;
    }
    double value = 0;
    if (parse_number(line.substr(i), value) > 0) ++numbers;
    while (i < line.size() && !is_separator(line[i]) && line[i] != ':' && line[i] != '=') ++i;
  }
  return numbers;
}

// One ascii line -> x, y, z. Grammar (tokens split by separators , ; | ( ) [ ] space tab):
//   line  := [label (':'|'=')] item item item {word}
//   item  := [axis (':'|'='|nothing)] number
// where every item has an axis label (x, y, z once each, same prefix: "mx my mz") or none does,
// and trailing words are units (is_unit_word: "uT", "mG", ...) that are ignored.
bool parse_ascii_grammar(std::string_view line, double xyz[3]) {
  struct Item {
    std::string_view label;
    double value;
  };
  std::array<Item, 3> items{};
  std::size_t count = 0;
  std::string_view pending_label;  // a word waiting for its number
  bool line_label_allowed = true;
  bool trailing_words = false;
  std::size_t i = 0;
  while (i < line.size()) {
    const char c = line[i];
    if (is_separator(c)) {
      ++i;
      continue;
    }
    const unsigned char uc = static_cast<unsigned char>(c);
    if (std::isalpha(uc) || c == '_') {
      std::size_t j = i;
      while (j < line.size() &&
             (std::isalnum(static_cast<unsigned char>(line[j])) || line[j] == '_'))
        ++j;
      const std::string_view word = line.substr(i, j - i);
      i = j;
      while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
      const bool has_colon = i < line.size() && (line[i] == ':' || line[i] == '=');
      if (has_colon) ++i;
      if (count == 3) {  // after the three numbers only unit words may follow
        if (has_colon || !is_unit_word(word)) return false;
        trailing_words = true;
        continue;
      }
      if (!pending_label.empty()) {
        // "mag: x=1 ..." -- the pending word was the line's label.
        if (!line_label_allowed || count != 0) return false;
        line_label_allowed = false;
      }
      pending_label = word;
      continue;
    }
    if (c == ':' || c == '=') return false;  // punctuation with no label
    if (trailing_words) return false;
    double value = 0;
    const std::size_t used = parse_number(line.substr(i), value);
    if (used == 0) return false;
    // A number glued to letters ("12abc") is not a number, except for a unit glued to the
    // last one ("300uT"), which the word branch above checks next.
    i += used;
    const bool glued_letter =
        i < line.size() && (std::isalpha(static_cast<unsigned char>(line[i])) || line[i] == '_');
    if (i < line.size() && !is_separator(line[i]) && !(glued_letter && count == 2)) return false;
    if (count == 3) return false;  // a fourth number
    items[count++] = Item{pending_label, value};
    pending_label = {};
    line_label_allowed = false;
  }
  if (count != 3 || !pending_label.empty()) return false;

  const int axis0 = axis_of_label(items[0].label);
  const bool all_labelled = !items[1].label.empty() && !items[2].label.empty();
  if (all_labelled) {
    // Every number labelled: either "mag: 1 2 3" style is impossible here, so the labels must
    // name x, y and z once each with a common prefix.
    bool seen[3] = {false, false, false};
    for (const Item& item : items) {
      const int axis = axis_of_label(item.label);
      if (axis < 0 || seen[axis] || !same_prefix(item.label, items[0].label)) return false;
      seen[axis] = true;
      xyz[axis] = item.value;
    }
    return true;
  }
  if (!items[1].label.empty() || !items[2].label.empty()) return false;
  // Only the first number may carry a label, and then it is the line's label ("mag: 1, 2, 3"),
  // unless it looks like an axis label ("x=1 2 3" is malformed).
  if (!items[0].label.empty() && axis0 >= 0) return false;
  for (std::size_t k = 0; k < 3; ++k) xyz[k] = items[k].value;
  return true;
}

// Parses a signed decimal integer in [begin, end) with optional surrounding spaces.
bool parse_field_int(std::string_view field, double& value) {
  std::size_t b = 0, e = field.size();
  while (b < e && (field[b] == ' ' || field[b] == '\t')) ++b;
  while (e > b && (field[e - 1] == ' ' || field[e - 1] == '\t')) --e;
  if (b == e) return false;
  if (field[b] == '+') {
    ++b;
    if (b == e || !std::isdigit(static_cast<unsigned char>(field[b]))) return false;
  }
  long long parsed = 0;
  const auto result = std::from_chars(field.data() + b, field.data() + e, parsed);
  if (result.ec != std::errc() || result.ptr != field.data() + e) return false;
  // MotionCal's fields are int16-sized; anything wider is not a sensor reading.
  if (parsed < -1000000 || parsed > 1000000) return false;
  value = static_cast<double>(parsed);
  return true;
}

enum class LineResult { sample, ignored, bad };

class TextDecoder : public Decoder {
 public:
  explicit TextDecoder(const DecoderOptions& options)
      : options_(options),
        // An ascii line's numbers are in the declared text_units: converted only between
        // physical units (output_units() in names.cpp follows the same rule).
        ascii_scale_(conversion_factor(options.text_units, options.units).value_or(1.0)) {}

  void feed(const std::uint8_t* data, std::size_t size, std::vector<Sample>& out) final {
    counters_.bytes_in += size;
    std::size_t i = 0;
    while (i < size) {
      // Find the end of the line (or of the chunk).
      std::size_t j = i;
      while (j < size && data[j] != '\n' && data[j] != '\r') ++j;
      const std::size_t piece = j - i;
      if (state_ == LineState::overlong) {
        counters_.bytes_discarded += piece;
      } else if (line_size_ + piece > kMaxLineBytes) {
        ++counters_.bad_lines;
        note_bad(BadLine{line_ends_ + 1, BadLineReason::overlong, 0, 0});
        counters_.bytes_discarded += line_size_ + piece;
        line_size_ = 0;
        state_ = LineState::overlong;
      } else if (j < size && line_size_ == 0) {
        // A whole line inside the chunk: parse it in place.
        finish_line(reinterpret_cast<const char*>(data + i), piece, out);
      } else {
        std::copy(data + i, data + j, line_.begin() + static_cast<std::ptrdiff_t>(line_size_));
        line_size_ += piece;
        state_ = LineState::in_line;
        if (j < size) {
          finish_line(line_.data(), line_size_, out);
          line_size_ = 0;
        }
      }
      if (piece > 0) after_cr_ = false;
      if (j < size) {  // consume the CR or LF
        state_ = LineState::line_start;
        // The LF of a CRLF ends no line of its own: line numbers as an editor shows them.
        if (!(data[j] == '\n' && after_cr_)) ++line_ends_;
        after_cr_ = data[j] == '\r';
        ++j;
      }
      i = j;
    }
  }

  const DecoderCounters& counters() const final { return counters_; }
  BadLines bad_lines() const final { return bad_; }
  // An overlong line's bytes are already counted in bytes_discarded.
  std::size_t held_bytes() const final { return state_ == LineState::in_line ? line_size_ : 0; }

 protected:
  virtual LineResult parse_line(std::string_view line, double xyz[3]) const = 0;
  // Why a line parse_line calls bad is bad, with the numbers on it.
  virtual BadLineReason bad_reason(std::size_t numbers) const = 0;

  const DecoderOptions options_;
  const double ascii_scale_;

 private:
  // How much of the current line has been seen.
  enum class LineState {
    line_start,  // at the start of a line: nothing of it held
    in_line,     // holding line_size_ bytes of a line shorter than kMaxLineBytes
    overlong,    // the line passed kMaxLineBytes: discarding up to the next CR or LF
  };

  void finish_line(const char* text, std::size_t size, std::vector<Sample>& out) {
    state_ = LineState::line_start;
    if (size == 0) return;  // the LF of a CRLF, or a blank line: not worth a count
    for (std::size_t k = 0; k < size; ++k) {
      if (!is_text_byte(static_cast<unsigned char>(text[k]))) {
        note_bad(BadLine{line_ends_ + 1, BadLineReason::non_text_byte, 0,
                         static_cast<unsigned char>(text[k])});
        reject(size);
        return;
      }
    }
    double xyz[3] = {0, 0, 0};
    switch (parse_line(std::string_view(text, size), xyz)) {
      case LineResult::bad: {
        const std::size_t numbers = count_numbers(std::string_view(text, size));
        note_bad(BadLine{line_ends_ + 1, bad_reason(numbers), numbers, 0});
        reject(size);
        return;
      }
      case LineResult::ignored:
        ++counters_.lines_ignored;
        return;
      case LineResult::sample:
        break;
    }
    if (is_overflow(xyz)) {
      ++counters_.overflow;
      return;
    }
    const double scale = options_.format == Format::ascii ? ascii_scale_ : 1.0;
    Sample sample;
    sample.x = xyz[0] * scale;
    sample.y = xyz[1] * scale;
    sample.z = xyz[2] * scale;
    // A finite number the conversion takes past the doubles ("1e308" gauss in mG) is no
    // reading: an inf sample would make every fit of the session refuse its input.
    if (!std::isfinite(sample.x) || !std::isfinite(sample.y) || !std::isfinite(sample.z)) {
      note_bad(BadLine{line_ends_ + 1, BadLineReason::not_finite, 3, 0});
      reject(size);
      return;
    }
    out.push_back(sample);
    ++counters_.frames_ok;
  }

  bool is_overflow(const double xyz[3]) const {
    if (options_.format != Format::ascii) return false;  // motioncal carries uT, not counts
    if (is_physical(options_.text_units)) return false;  // declared a field, not raw counts
    // Raw counts printed by a sketch: the chip's overflow markers, as in the binary decoder.
    for (int k = 0; k < 3; ++k)
      if (is_overflow_count(options_.chip, xyz[k])) return true;
    return false;
  }

  // Keeps the first bad line, the first with more numbers than x, y, z, and the latest: fixed
  // size, so memory stays bounded however many lines are bad.
  void note_bad(const BadLine& bad) {
    if (!bad_.first) bad_.first = bad;
    if (!bad_.first_wide && bad.numbers > 3) bad_.first_wide = bad;
    bad_.last = bad;
  }

  void reject(std::size_t size) {
    ++counters_.bad_lines;
    counters_.bytes_discarded += size;
  }

  DecoderCounters counters_;
  LineState state_ = LineState::line_start;
  std::array<char, kMaxLineBytes> line_{};
  std::size_t line_size_ = 0;
  std::uint64_t line_ends_ = 0;  // lines ended so far; the current line is line_ends_ + 1
  bool after_cr_ = false;        // the last byte seen was a CR (its LF, next, ends no line)
  BadLines bad_;
};

class AsciiDecoder final : public TextDecoder {
 public:
  using TextDecoder::TextDecoder;
  Format format() const override { return Format::ascii; }

 private:
  LineResult parse_line(std::string_view line, double xyz[3]) const override {
    return parse_ascii_grammar(line, xyz) ? LineResult::sample : LineResult::bad;
  }
  BadLineReason bad_reason(std::size_t numbers) const override {
    if (numbers == 0) return BadLineReason::no_number;
    return numbers == 3 ? BadLineReason::grammar : BadLineReason::number_count;
  }
};

class MotionCalDecoder final : public TextDecoder {
 public:
  using TextDecoder::TextDecoder;
  Format format() const override { return Format::motioncal; }

 private:
  // "Raw:ax,ay,az,gx,gy,gz,mx,my,mz": MotionCal-compatible sketches (PJRC, Adafruit) print the
  // accelerometer as a*8192/9.8, the gyro as dps*16 and the magnetometer as int(uT * 10), so
  // the last three fields are in units of 0.1 uT. They also print "Uni:" lines (the same
  // readings in SI floats) and MotionCal echoes "Cal1:"/"Cal2:"; those carry no new sample.
  LineResult parse_line(std::string_view line, double xyz[3]) const override {
    constexpr std::string_view kRaw = "Raw:";
    if (line.substr(0, kRaw.size()) != kRaw) {
      for (std::string_view other : kMotionCalOtherRecords) {
        if (line.substr(0, other.size()) == other) return LineResult::ignored;
      }
      return LineResult::bad;
    }
    std::string_view rest = line.substr(kRaw.size());
    double fields[kMotionCalRawFields] = {};
    for (std::size_t k = 0; k < kMotionCalRawFields; ++k) {
      const std::size_t comma = rest.find(',');
      if ((k + 1 < kMotionCalRawFields) != (comma != std::string_view::npos))
        return LineResult::bad;
      if (!parse_field_int(rest.substr(0, comma), fields[k])) return LineResult::bad;
      rest = comma == std::string_view::npos ? std::string_view() : rest.substr(comma + 1);
    }
    const double* mag = fields + kMotionCalRawFirstMagnetometerField;
    // Counts keeps MotionCal's integers as sent; a field unit divides them into uT first.
    const std::optional<double> factor = conversion_factor(Units::microtesla, options_.units);
    for (int k = 0; k < 3; ++k)
      xyz[k] = factor ? mag[k] / kMotionCalRawPerMicrotesla * *factor : mag[k];
    return LineResult::sample;
  }
  BadLineReason bad_reason(std::size_t) const override { return BadLineReason::not_motioncal; }
};

}  // namespace

std::unique_ptr<Decoder> make_ascii_decoder(const DecoderOptions& options) {
  return std::make_unique<AsciiDecoder>(options);
}
std::unique_ptr<Decoder> make_motioncal_decoder(const DecoderOptions& options) {
  return std::make_unique<MotionCalDecoder>(options);
}

}  // namespace magcal::protocol::detail

namespace magcal::protocol {

std::optional<std::array<double, 3>> parse_ascii_line(std::string_view line) {
  // The checks the decoder makes of every line before its grammar (feed, finish_line).
  if (line.size() > kMaxLineBytes) return std::nullopt;
  for (const char c : line)
    if (!detail::is_text_byte(static_cast<unsigned char>(c))) return std::nullopt;
  std::array<double, 3> xyz{};
  if (!detail::parse_ascii_grammar(line, xyz.data())) return std::nullopt;
  return xyz;
}

}  // namespace magcal::protocol
