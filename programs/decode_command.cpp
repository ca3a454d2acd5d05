// `magcal decode`: decodes a bridge capture (a file or stdin) the way the daemon would and
// prints one sample per line, "x y z" in device axes, then the decoder's counters as JSON on
// stderr -- debugging a bridge without running the daemon, as gpsdecode serves gpsd.
//
// Speed: the input is read in 1 MiB chunks and the output formatted into a 1 MiB buffer with
// std::to_chars (integers, the common case for counts, take the integer path).
//
// Units: the output is in the unit the counters' "units" names, always. MotionCal's integers
// are 0.1 uT, so by default they are printed in uT; a conversion the stream cannot support
// (ascii counts to a field unit: a text line carries no gain) is a usage error, found when the
// format is known and before any sample is printed.
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <optional>
#include <stdexcept>
#include <string>
#include <variant>
#include <vector>

#include "commands.hpp"
#include "magcal/cli/option_table.hpp"
#include "magcal/motioncal_format.hpp"
#include "magcal/protocol/decoder.hpp"

namespace magcal::programs {
namespace {

constexpr const char* kDecodeUsageLine = "usage: magcal decode [options] FILE|-";

// The SIGINT or SIGTERM that stops the decoding, 0 until one comes. A live tty never reaches
// end of file, so the read loop ends on a signal and prints the counters before the signal
// ends the program. The handler only sets this (nothing else is async-signal-safe to do).
volatile std::sig_atomic_t g_stop_signal = 0;
extern "C" void on_stop_signal(int signal_number) {
  g_stop_signal = signal_number;
}

// SA_RESETHAND: a second Ctrl-C ends the program at once (stdout blocked by a paused pager).
// No SA_RESTART: a blocked write to stdout returns EINTR and gives up.
sigset_t catch_stop_signals() {
  sigset_t signals;
  sigemptyset(&signals);
  struct sigaction action {};
  action.sa_handler = on_stop_signal;
  action.sa_flags = static_cast<int>(SA_RESETHAND);  // glibc defines it as 0x80000000u
  sigemptyset(&action.sa_mask);
  for (const int signal_number : {SIGINT, SIGTERM}) {
    // One ignored when we started stays so (a shell script's `magcal decode ... &` ignores
    // SIGINT): then it never stops us, as before.
    struct sigaction inherited {};
    sigaction(signal_number, nullptr, &inherited);
    if (inherited.sa_handler == SIG_IGN) continue;
    sigaddset(&signals, signal_number);
    sigaction(signal_number, &action, nullptr);
  }
  return signals;
}

// Waits until `fd` has input (or its end); false once a stop signal came. The signals are
// blocked from the check until ppoll unblocks them atomically, so one arriving in between ends
// the wait instead of leaving a read blocked on an idle tty.
bool wait_for_input(int fd, const sigset_t& stop_signals) {
  sigset_t before;
  sigprocmask(SIG_BLOCK, &stop_signals, &before);
  if (g_stop_signal == 0) {
    pollfd input{fd, POLLIN, 0};
    ::ppoll(&input, 1, nullptr, &before);  // an error is left to the read that follows
  }
  const bool go_on = g_stop_signal == 0;
  sigprocmask(SIG_SETMASK, &before, nullptr);
  return go_on;
}

struct DecodeCommandOptions {
  protocol::DecoderOptions decoder;
  std::optional<protocol::Units> units;  // --units as given; decoder.units stays counts without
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
        cli::lasting_text("what the bridge sends: one of " + protocol::format_names())},
       [](O& o, V v) {
         const auto format = protocol::parse_format(v);
         if (!format) throw std::invalid_argument("is not one of " + protocol::format_names());
         o.decoder.format = *format;
       }},
      {{"chip", "C", "hmc5883l",
        cli::lasting_text("the magnetometer, one of " + protocol::chip_names() +
                          ", for text formats' overflow markers (binary frames name it)")},
       [](O& o, V v) {
         const auto chip = protocol::parse_chip(v);
         if (!chip) throw std::invalid_argument("is not one of " + protocol::chip_names());
         o.decoder.chip = *chip;
       }},
      {{"units", "U", "binary: counts; motioncal: uT; ascii: --input-units",
        cli::lasting_text("unit of the output: one of " + unit_names() +
                          " (binary: each frame by its own gain; motioncal: from its 0.1 uT, not "
                          "counts; ascii: from --input-units when both are uT, gauss or mG, else "
                          "a usage error)")},
       [](O& o, V v) {
         o.units = parse_known_units(v);
         o.decoder.units = *o.units;
       }},
      {{"input-units", "U", "counts",
        cli::lasting_text("what ascii lines carry: one of " + unit_names())},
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
      "the output (\"units\") and truncated_bytes, the bytes of a frame or line the end of the\n"
      "input cut off. A live tty has no end: Ctrl-C (SIGINT) or SIGTERM prints the counters,\n"
      "then the signal ends the program (a shell's $? is 130 or 143; a second one ends it at\n"
      "once). Values in uT, gauss or mG are printed to 0.00001 gauss (0.001 uT,\n"
      "0.01 mG), below any supported chip's resolution. A tty whose other side hung up (EIO, a\n"
      "closed pseudo-tty) ends the input as end of file does. Bad lines of a text stream are\n"
      "explained on stderr before the counters: the first one's number and reason, and the\n"
      "first with more than three numbers (a CSV of more columns: `magcal fit --columns`\n"
      "reads it). Exit status: 0 samples decoded,\n"
      "1 none decoded, 2 usage or input error (also a --units the stream cannot be converted\n"
      "to).\n"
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

  // Sets the unit the next samples are printed in: its decimals, and the factor a MotionCal
  // count (0.1 uT) printed in uT is divided by.
  void set_units(protocol::Units units, double divisor) {
    divisor_ = divisor;
    decimals_ = -1;
    const double per_gauss = unit_info(units).per_gauss;
    if (per_gauss > 0)
      decimals_ = kGaussDecimals - static_cast<int>(std::lround(std::log10(per_gauss)));
  }

  void sample(const protocol::Sample& s) {
    if (kSize - used_ < kMaxLine) flush();
    char* p = buffer_.data() + used_;
    char* const end = buffer_.data() + kSize;
    p = number(p, end, s.x / divisor_);
    *p++ = ' ';
    p = number(p, end, s.y / divisor_);
    *p++ = ' ';
    p = number(p, end, s.z / divisor_);
    *p++ = '\n';
    used_ = static_cast<std::size_t>(p - buffer_.data());
  }

  bool flush() {
    std::size_t done = 0;
    while (done < used_) {
      const ssize_t n = ::write(STDOUT_FILENO, buffer_.data() + done, used_ - done);
      if (n < 0 && errno == EINTR && g_stop_signal == 0) continue;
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

  // The finest step printed in a field unit, 1e-5 gauss (0.001 uT): an eighth of the finest
  // sensor step (QMC5883L at 2 G, 12000 LSB/G) and far coarser than the rounding of a
  // conversion, which printed 101 * 0.1 as 10.100000000000001.
  static constexpr int kGaussDecimals = 5;

  char* number(char* p, char* end, double v) const {
    // Integral values (counts) print as integers.
    if (v == std::trunc(v) && std::abs(v) < 1e15) {
      return std::to_chars(p, end, static_cast<long long>(v)).ptr;
    }
    // Counts, and values too large for a fixed form of bounded length: the shortest exact form.
    if (decimals_ < 0 || !(std::abs(v) < 1e15)) return std::to_chars(p, end, v).ptr;
    char* const first = p;
    p = std::to_chars(p, end, v, std::chars_format::fixed, decimals_).ptr;
    while (p[-1] == '0') --p;  // a fixed form of a non-integer always has a '.'
    if (p[-1] == '.') --p;
    if (p - first == 2 && first[0] == '-' && first[1] == '0') {  // rounded to zero
      first[0] = '0';
      p = first + 1;
    }
    return p;
  }

  std::vector<char> buffer_;
  std::size_t used_ = 0;
  bool failed_ = false;
  int decimals_ = -1;     // fraction digits in a field unit; -1: counts, the shortest form
  double divisor_ = 1.0;  // 10 for MotionCal's 0.1 uT integers printed in uT
};

// What a decoded stream is printed in, once its format is known: the unit, and what the
// decoder's values are divided by to be in it.
struct OutputUnits {
  protocol::Units units = protocol::Units::counts;
  double divisor = 1.0;
};

// The output units for `format`, or a usage error message when --units asks for what the
// stream cannot give.
std::variant<OutputUnits, std::string> output_units_for(const DecodeCommandOptions& command,
                                                        protocol::Format format) {
  const protocol::DecoderOptions& options = command.decoder;
  if (format == protocol::Format::motioncal) {
    if (!command.units) return OutputUnits{protocol::Units::microtesla, kMotionCalRawPerMicrotesla};
    if (auto refusal = protocol::units_refusal(options, format)) return *refusal;
  }
  if (format == protocol::Format::ascii && command.units && *command.units != options.text_units &&
      !conversion_factor(options.text_units, *command.units)) {
    return std::string("--units ") + to_string(*command.units) + ": the ascii lines carry " +
           to_string(options.text_units) +
           " (--input-units), and a text line has no gain to convert by; give --input-units "
           "with the unit the lines are in (uT, gauss or mG), or no --units";
  }
  return OutputUnits{protocol::output_units(options, format), 1.0};
}

void print_counters(const protocol::Decoder& decoder, protocol::Units units) {
  // One line of JSON, the counters in kCounterFields' order.
  std::string line = std::string("{\"format\": \"") + protocol::to_string(decoder.format()) +
                     "\", \"units\": \"" + protocol::to_string(units) + "\"";
  for (const auto& field : protocol::kCounterFields)
    line += std::string(", \"") + field.name +
            "\": " + std::to_string(decoder.counters().*field.member);
  // Not a decoder counter (the daemon's stream has no end): what the input's end cut off.
  line += ", \"truncated_bytes\": " + std::to_string(decoder.held_bytes()) + "}\n";
  std::fputs(line.c_str(), stderr);
}

// Why lines were bad, before the counters (which stay the last line of stderr): the first bad
// line, and for lines of more numbers than x, y, z (a logger's ax,..,mz CSV) the command that
// reads such a file.
void explain_bad_lines(const protocol::Decoder& decoder, const std::string& name) {
  const std::uint64_t count = decoder.counters().bad_lines;
  const protocol::BadLines bad = decoder.bad_lines();
  if (count == 0 || !bad.first) return;
  std::string text = "magcal decode: " + name + ": " + std::to_string(count) +
                     (count == 1 ? " bad line" : " bad lines") + ", the first is " +
                     protocol::describe(*bad.first) + "\n";
  if (bad.first_wide)
    text += "magcal decode: " + name + ": " + protocol::describe(*bad.first_wide) +
            ": `magcal fit --columns a,b,c` reads files of more columns than x, y, z (1-based "
            "indices or a header's names, e.g. --columns 7,8,9 or mx,my,mz)\n";
  std::fputs(text.c_str(), stderr);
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

  // Asked before reading: a hung-up tty fails tcgetattr too, so isatty() then says no.
  const bool tty = isatty(fd) == 1;
  const auto decoder = protocol::make_decoder(options);
  std::vector<std::uint8_t> chunk(1 << 20);
  std::vector<protocol::Sample> samples;
  samples.reserve(chunk.size() / 16 + 16);
  OutputBuffer out;
  std::uint64_t decoded = 0;
  int status = 0;
  // Before detection, what an undetected stream would be printed in.
  std::optional<OutputUnits> units;
  const auto choose_units = [&](protocol::Format format) {
    auto chosen = output_units_for(command, format);
    if (const auto* message = std::get_if<std::string>(&chosen)) {
      usage_error(*message);
      return false;
    }
    units = std::get<OutputUnits>(chosen);
    out.set_units(units->units, units->divisor);
    return true;
  };
  if (options.format != protocol::Format::automatic && !choose_units(options.format)) {
    if (fd != STDIN_FILENO) ::close(fd);
    return 2;
  }
  const sigset_t stop_signals = catch_stop_signals();
  for (;;) {
    if (!wait_for_input(fd, stop_signals)) break;
    const ssize_t n = ::read(fd, chunk.data(), chunk.size());
    if (n < 0 && errno == EINTR) continue;
    // A tty reads EIO once its other side has closed (a pty's writer, a hung-up line): nothing
    // more will come, which is the end of this input, not a failure to read it.
    if (n < 0 && errno == EIO && tty) break;
    if (n < 0) {
      std::fprintf(stderr, "magcal decode: read '%s': %s\n", path.c_str(), std::strerror(errno));
      status = 2;
      break;
    }
    if (n == 0) break;
    samples.clear();
    decoder->feed(chunk.data(), static_cast<std::size_t>(n), samples);
    if (!units && decoder->format() != protocol::Format::automatic &&
        !choose_units(decoder->format())) {
      if (fd != STDIN_FILENO) ::close(fd);
      return 2;  // a usage error: no counters, whose "units" would be the refused one
    }
    for (const protocol::Sample& s : samples) out.sample(s);
    decoded += samples.size();
    // A short read means the input is idle (a live tty, a pipe): show what came, don't hold it.
    if (static_cast<std::size_t>(n) < chunk.size()) out.flush();
    if (out.failed()) break;  // stdout closed (e.g. piped into head): stop quietly
  }
  if (fd != STDIN_FILENO) ::close(fd);
  out.flush();
  explain_bad_lines(*decoder, path == "-" ? "stdin" : path);
  print_counters(*decoder, units ? units->units
                                 : protocol::output_units(options, protocol::Format::automatic));
  if (const int signal_number = g_stop_signal) {
    // Ended by the signal as before it was caught, so a caller sees the signal, not an exit.
    std::signal(signal_number, SIG_DFL);
    std::raise(signal_number);
    return 128 + signal_number;
  }
  if (status != 0) return status;
  return decoded > 0 ? 0 : 1;
}

}  // namespace magcal::programs
