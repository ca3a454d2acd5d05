// `magcal decode`: decodes a bridge capture (a file or stdin) the way the daemon would and
// prints one sample per line, "x y z" in device axes, then the decoder's counters as JSON on
// stderr -- debugging a bridge without running the daemon, as gpsdecode serves gpsd.
//
// Speed: the input is read in 1 MiB chunks and the output formatted into a 1 MiB buffer with
// std::to_chars (integers, the common case for counts, take the integer path).
#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#include "commands.hpp"
#include "magcal/cli/option_table.hpp"
#include "magcal/protocol/decoder.hpp"

namespace magcal::programs {
namespace {

constexpr const char* kDecodeUsageLine = "usage: magcal decode [options] FILE|-";

struct DecodeCommandOptions {
  protocol::DecoderOptions decoder;
  bool help = false;
};

protocol::Units parse_known_units(const std::string& text) {
  const auto units = protocol::parse_units(text);
  if (!units || *units == protocol::Units::unknown)
    throw std::invalid_argument("is not one of " + unit_names());
  return *units;
}

// Every option of `magcal decode`: the parser and --help both come from this table.
const std::vector<cli::Option<DecodeCommandOptions>>& decode_options() {
  using O = DecodeCommandOptions;
  using V = const std::string&;
  static const std::vector<cli::Option<O>> table = {
      {{"format", "F", "auto: detected from the stream",
        "what the bridge sends: binary, ascii, motioncal or auto"},
       [](O& o, V v) {
         const auto format = protocol::parse_format(v);
         if (!format) throw std::invalid_argument("is not one of " + protocol::format_names());
         o.decoder.format = *format;
       }},
      {{"chip", "C", "hmc5883l",
        "the magnetometer, hmc5883l or qmc5883l, for text formats' overflow markers (binary "
        "frames name it)"},
       [](O& o, V v) {
         const auto chip = protocol::parse_chip(v);
         if (!chip) throw std::invalid_argument("is not one of " + protocol::chip_names());
         o.decoder.chip = *chip;
       }},
      {{"units", "U", "counts; motioncal: its 0.1 uT integers",
        "unit of the output: counts, uT, gauss or mG (binary: each frame by its own gain; "
        "motioncal: from 0.1 uT; ascii: from --input-units when that is uT, gauss or mG, else "
        "unchanged)"},
       [](O& o, V v) { o.decoder.units = parse_known_units(v); }},
      {{"input-units", "U", "counts", "what ascii lines carry: counts, uT, gauss or mG"},
       [](O& o, V v) { o.decoder.text_units = parse_known_units(v); }},
      {{"help", "", "", "this text"}, [](O& o, V) { o.help = true; }},
  };
  return table;
}

void print_decode_help() {
  const std::string text =
      std::string(kDecodeUsageLine) +
      "\n\n"
      "Decodes a bridge capture (FILE, or - for stdin) and prints one sample per line, 'x y z'\n"
      "in device axes; the decoder's counters go to stderr as JSON at the end, with the unit of\n"
      "the output (\"units\"). Exit status: 0 samples decoded, 1 none decoded, 2 usage or input\n"
      "error.\n"
      "\n"
      "options:\n" +
      cli::options_help(decode_options());
  std::fputs(text.c_str(), stdout);
}

class OutputBuffer {
 public:
  OutputBuffer() : buffer_(kSize) {}
  ~OutputBuffer() { flush(); }
  OutputBuffer(const OutputBuffer&) = delete;
  OutputBuffer& operator=(const OutputBuffer&) = delete;

  void sample(const protocol::Sample& s) {
    if (kSize - used_ < kMaxLine) flush();
    char* p = buffer_.data() + used_;
    char* const end = buffer_.data() + kSize;
    p = number(p, end, s.x);
    *p++ = ' ';
    p = number(p, end, s.y);
    *p++ = ' ';
    p = number(p, end, s.z);
    *p++ = '\n';
    used_ = static_cast<std::size_t>(p - buffer_.data());
  }

  bool flush() {
    std::size_t done = 0;
    while (done < used_) {
      const ssize_t n = ::write(STDOUT_FILENO, buffer_.data() + done, used_ - done);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        failed_ = true;
        break;
      }
      done += static_cast<std::size_t>(n);
    }
    used_ = 0;
    return !failed_;
  }
  bool failed() const { return failed_; }

 private:
  static constexpr std::size_t kSize = 1 << 20;
  static constexpr std::size_t kMaxLine = 3 * 32 + 4;

  static char* number(char* p, char* end, double v) {
    // Integral values (counts) print as integers; others in the shortest exact form.
    if (v == std::trunc(v) && std::abs(v) < 1e15) {
      return std::to_chars(p, end, static_cast<long long>(v)).ptr;
    }
    return std::to_chars(p, end, v).ptr;
  }

  std::vector<char> buffer_;
  std::size_t used_ = 0;
  bool failed_ = false;
};

void print_counters(const protocol::Decoder& decoder, const protocol::DecoderOptions& options) {
  // One line of JSON, the counters in kCounterFields' order.
  std::string line = std::string("{\"format\": \"") + protocol::to_string(decoder.format()) +
                     "\", \"units\": \"" +
                     protocol::to_string(protocol::output_units(options, decoder.format())) + "\"";
  for (const auto& field : protocol::kCounterFields)
    line += std::string(", \"") + field.name +
            "\": " + std::to_string(decoder.counters().*field.member);
  line += "}\n";
  std::fputs(line.c_str(), stderr);
}

int usage_error(const std::string& message) {
  cli::print_usage_error(stderr, "magcal decode", kDecodeUsageLine, message);
  return 2;
}

}  // namespace

int run_decode_command(int argc, char** argv) {
  DecodeCommandOptions command;
  std::vector<std::string> operands;
  try {
    operands = cli::parse(decode_options(), argc, argv, command);
  } catch (const cli::UsageError& error) {
    return usage_error(error.what());
  }
  if (command.help) {
    print_decode_help();
    return 0;
  }
  if (operands.empty()) return usage_error("no input given (a FILE, or - for stdin)");
  if (operands.size() > 1) return usage_error("more than one input given");
  const std::string& path = operands[0];
  const protocol::DecoderOptions& options = command.decoder;

  int fd = STDIN_FILENO;
  if (path != "-") {
    fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) {
      std::fprintf(stderr, "magcal decode: cannot open '%s': %s\n", path.c_str(),
                   std::strerror(errno));
      return 2;
    }
  }

  const auto decoder = protocol::make_decoder(options);
  std::vector<std::uint8_t> chunk(1 << 20);
  std::vector<protocol::Sample> samples;
  samples.reserve(chunk.size() / 16 + 16);
  OutputBuffer out;
  std::uint64_t decoded = 0;
  int status = 0;
  for (;;) {
    const ssize_t n = ::read(fd, chunk.data(), chunk.size());
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      std::fprintf(stderr, "magcal decode: read '%s': %s\n", path.c_str(), std::strerror(errno));
      status = 2;
      break;
    }
    if (n == 0) break;
    samples.clear();
    decoder->feed(chunk.data(), static_cast<std::size_t>(n), samples);
    for (const protocol::Sample& s : samples) out.sample(s);
    decoded += samples.size();
    // A short read means the input is idle (a live tty, a pipe): show what came, don't hold it.
    if (static_cast<std::size_t>(n) < chunk.size()) out.flush();
    if (out.failed()) break;  // stdout closed (e.g. piped into head): stop quietly
  }
  if (fd != STDIN_FILENO) ::close(fd);
  out.flush();
  print_counters(*decoder, options);
  if (status != 0) return status;
  return decoded > 0 ? 0 : 1;
}

}  // namespace magcal::programs
