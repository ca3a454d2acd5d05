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
#include <string>
#include <vector>

#include "commands.hpp"
#include "magcal/protocol/decoder.hpp"

namespace magcal::tools {
namespace {

void print_decode_usage(std::FILE* out) {
  std::fputs(
      "usage: magcal decode [--format binary|ascii|motioncal|auto] [--chip hmc5883l|qmc5883l]\n"
      "                     [--units counts|ut|gauss|mg] [--input-units U] FILE|-\n"
      "Decodes a bridge capture (FILE, or - for stdin) and prints one sample per line, 'x y z'\n"
      "in device axes; the decoder's counters go to stderr as JSON at the end.\n"
      "  --format  what the bridge sends (default auto: detected from the stream)\n"
      "  --chip    the magnetometer, for text formats' overflow markers (binary frames name it)\n"
      "  --units   counts (default; motioncal: its 0.1 uT integers), ut, gauss or mg (binary:\n"
      "            each frame by its own gain; motioncal: from 0.1 uT; ascii: from\n"
      "            --input-units when that is ut, gauss or mg, else unchanged)\n"
      "  --input-units  what ascii lines carry: counts (default), ut, gauss or mg\n"
      "The unit of the output goes to stderr with the counters (\"units\").\n"
      "Exit status: 0 samples decoded, 1 none decoded, 2 usage or input error.\n",
      out);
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
  std::fprintf(stderr, "magcal decode: %s\n", message.c_str());
  print_decode_usage(stderr);
  return 2;
}

}  // namespace

int run_decode_command(int argc, char** argv) {
  protocol::DecoderOptions options;
  std::string path;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&](const char* name) -> const char* {
      if (i + 1 >= argc) return nullptr;
      (void)name;
      return argv[++i];
    };
    if (arg == "--help" || arg == "-h") {
      print_decode_usage(stdout);
      return 0;
    }
    if (arg == "--format") {
      const char* v = value("format");
      const auto format = v ? protocol::parse_format(v) : std::nullopt;
      if (!format) return usage_error("--format needs binary, ascii, motioncal or auto");
      options.format = *format;
    } else if (arg == "--chip") {
      const char* v = value("chip");
      const auto chip = v ? protocol::parse_chip(v) : std::nullopt;
      if (!chip) return usage_error("--chip needs hmc5883l or qmc5883l");
      options.chip = *chip;
    } else if (arg == "--units") {
      const char* v = value("units");
      const auto units = v ? protocol::parse_units(v) : std::nullopt;
      if (!units || *units == protocol::Units::unknown)
        return usage_error("--units needs counts, ut, gauss or mg");
      options.units = *units;
    } else if (arg == "--input-units") {
      const char* v = value("input-units");
      const auto units = v ? protocol::parse_units(v) : std::nullopt;
      if (!units || *units == protocol::Units::unknown)
        return usage_error("--input-units needs counts, ut, gauss or mg");
      options.text_units = *units;
    } else if (arg.size() > 1 && arg[0] == '-') {
      return usage_error("unknown option '" + arg + "'");
    } else if (path.empty()) {
      path = arg;
    } else {
      return usage_error("more than one input given");
    }
  }
  if (path.empty()) return usage_error("no input given (a FILE, or - for stdin)");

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

}  // namespace magcal::tools
