// magcal-sim: plays a bridge with a magnetometer inside a device turned by hand. Writes the
// frames BridgeSimulator makes to stdout, a file, a tty (--output) or a fresh pty (--pty).
//
// Writing policy (a tty/pty is where the daemon reads):
//  - A full buffer (nobody reading, or reading slowly) blocks the sim in poll() -- backpressure,
//    as a USB CDC bridge gets when the host does not read. It never spins.
//  - --pty keeps its own slave descriptor open, so a reader may close and reopen the pty (a
//    daemon restart) without the sim seeing EIO; after the last frame it waits until the
//    reader has taken every byte (up to --linger seconds) before closing the pty.
//  - EIO on an --output tty (a hangup) is waited out: retry every 200 ms, one message.
//  - EPIPE (stdout's reader is gone): exit 0 quietly, like a producer in a pipeline.
//  - SIGINT/SIGTERM: stop after the current write, flush --samples-out, exit 0.
#include <fcntl.h>
#include <getopt.h>
#include <poll.h>
#include <pty.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "magcal/protocol/command.hpp"
#include "magcal/protocol/decoder.hpp"
#include "magcal/sim/simulator.hpp"

namespace {

volatile std::sig_atomic_t g_stop = 0;
extern "C" void on_signal(int) {
  g_stop = 1;
}

void print_usage(std::FILE* out) {
  std::fputs(
      "usage: magcal-sim [options]\n"
      "Plays a USB-serial bridge with a magnetometer inside a device turned by hand.\n"
      "\n"
      "  --format binary|ascii|motioncal   what the bridge sends (default binary)\n"
      "  --chip hmc5883l|qmc5883l          the magnetometer (default hmc5883l)\n"
      "  --gain CODE                       gain setting sent in binary frames (default 1)\n"
      "  --rate HZ                         frames per second, 0 = as fast as possible (default "
      "75)\n"
      "  --count N                         frames to emit (default: until interrupted)\n"
      "  --seed N                          random seed (default 1)\n"
      "  --noise SIGMA                     Gaussian sensor noise, counts (default 3.6)\n"
      "  --truth FILE.json                 {\"field_ut\": F, \"soft_iron\": [[..],[..],[..]],\n"
      "                                    \"hard_iron_ut\": [..]} (default: the thesis's shape)\n"
      "  --field UT                        the field's strength, uT (default 48, mid-latitude)\n"
      "  --cap DEG                         directions within DEG of --cap-axis (default 180 = "
      "all)\n"
      "  --cap-axis X,Y,Z                  axis of the cap (default 0,0,1)\n"
      "  --turn DEG                        RMS turning speed, degrees per frame (default 3)\n"
      "  --stuck x|y|z                     a failing sensor: that axis reads 17 counts\n"
      "  --faults corrupt=P,garbage=P,drop=P,overflow=P   fault probabilities per frame\n"
      "  --output PATH                     write to a file or tty (a tty is set raw)\n"
      "  --pty                             create a pseudo-tty, print its path as the first line\n"
      "                                    on stdout, then write the frames to it\n"
      "  --linger SECONDS                  --pty: after the last frame, wait up to this long for\n"
      "                                    the reader to take every byte (default 10)\n"
      "  --samples-out FILE                for each frame, 'x y z 1' (intact) or 'x y z 0'\n"
      "  --help, --version\n"
      "\n"
      "A reader that stops reading makes magcal-sim wait (backpressure, no busy loop); a tty that\n"
      "hangs up (EIO) is retried every 200 ms; a closed stdout pipe ends it quietly.\n"
      "SIGINT/SIGTERM end it cleanly (exit 0); --samples-out then lists the frames written.\n",
      out);
}

[[noreturn]] void usage_error(const std::string& message) {
  std::fprintf(stderr, "magcal-sim: %s\n", message.c_str());
  std::fputs("Try 'magcal-sim --help'.\n", stderr);
  std::exit(2);
}

double parse_number(const char* option, const char* text) {
  char* end = nullptr;
  errno = 0;
  const double value = std::strtod(text, &end);
  if (end == text || *end != '\0' || errno != 0) {
    usage_error(std::string("bad value '") + text + "' for --" + option);
  }
  return value;
}

std::uint64_t parse_count(const char* option, const char* text) {
  char* end = nullptr;
  errno = 0;
  if (*text == '-') usage_error(std::string("bad value '") + text + "' for --" + option);
  const unsigned long long value = std::strtoull(text, &end, 10);
  if (end == text || *end != '\0' || errno != 0) {
    usage_error(std::string("bad value '") + text + "' for --" + option);
  }
  return value;
}

void set_raw(int fd) {
  termios tio{};
  if (tcgetattr(fd, &tio) != 0) return;
  cfmakeraw(&tio);
  tcsetattr(fd, TCSANOW, &tio);
}

enum class WriteResult { ok, stopped, reader_gone };

// Writes all of [data, data+size) to fd, waiting (never spinning) while it cannot take more.
WriteResult write_all(int fd, const std::uint8_t* data, std::size_t size) {
  bool told_eio = false;
  while (size > 0) {
    const ssize_t n = ::write(fd, data, size);
    if (n > 0) {
      data += n;
      size -= static_cast<std::size_t>(n);
      continue;
    }
    if (g_stop) return WriteResult::stopped;
    if (n < 0 && errno == EINTR) continue;
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
      pollfd p{fd, POLLOUT, 0};
      ::poll(&p, 1, 200);
      continue;
    }
    if (n < 0 && errno == EPIPE) return WriteResult::reader_gone;
    if (n < 0 && errno == EIO) {
      if (!told_eio) {
        std::fputs("magcal-sim: the tty hung up; waiting for it to come back\n", stderr);
        told_eio = true;
      }
      ::usleep(200000);
      continue;
    }
    std::fprintf(stderr, "magcal-sim: write: %s\n", std::strerror(errno));
    std::exit(1);
  }
  return WriteResult::ok;
}

// --pty: waits until the reader has taken every byte from the slave's input queue.
void wait_for_reader(int slave_fd, double linger_s) {
  const int steps = static_cast<int>(linger_s * 50);
  int empty_in_a_row = 0;
  for (int i = 0; i < steps && !g_stop; ++i) {
    int queued = 0;
    if (::ioctl(slave_fd, FIONREAD, &queued) != 0) return;
    // Bytes can sit in the tty layer a moment before they are counted: require two empty looks.
    empty_in_a_row = queued == 0 ? empty_in_a_row + 1 : 0;
    if (empty_in_a_row >= 3) return;
    ::usleep(20000);
  }
}

timespec add_seconds(timespec t, double seconds) {
  const auto whole = static_cast<time_t>(seconds);
  t.tv_sec += whole;
  t.tv_nsec += static_cast<long>((seconds - static_cast<double>(whole)) * 1e9);
  while (t.tv_nsec >= 1000000000L) {
    t.tv_nsec -= 1000000000L;
    ++t.tv_sec;
  }
  return t;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace magcal;
  sim::SimOptions options;
  std::string output_path, samples_path, truth_path;
  std::optional<double> field_ut;  // --field, over the truth file's
  bool use_pty = false;
  double linger_s = 10;

  enum : int {
    kFormat = 256,
    kChip,
    kGain,
    kRate,
    kCount,
    kSeed,
    kNoise,
    kTruth,
    kField,
    kCap,
    kCapAxis,
    kTurn,
    kStuck,
    kFaults,
    kOutput,
    kPty,
    kLinger,
    kSamplesOut,
    kHelp,
    kVersion
  };
  static const option long_options[] = {{"format", required_argument, nullptr, kFormat},
                                        {"chip", required_argument, nullptr, kChip},
                                        {"gain", required_argument, nullptr, kGain},
                                        {"rate", required_argument, nullptr, kRate},
                                        {"count", required_argument, nullptr, kCount},
                                        {"seed", required_argument, nullptr, kSeed},
                                        {"noise", required_argument, nullptr, kNoise},
                                        {"truth", required_argument, nullptr, kTruth},
                                        {"field", required_argument, nullptr, kField},
                                        {"cap", required_argument, nullptr, kCap},
                                        {"cap-axis", required_argument, nullptr, kCapAxis},
                                        {"turn", required_argument, nullptr, kTurn},
                                        {"stuck", required_argument, nullptr, kStuck},
                                        {"faults", required_argument, nullptr, kFaults},
                                        {"output", required_argument, nullptr, kOutput},
                                        {"pty", no_argument, nullptr, kPty},
                                        {"linger", required_argument, nullptr, kLinger},
                                        {"samples-out", required_argument, nullptr, kSamplesOut},
                                        {"help", no_argument, nullptr, kHelp},
                                        {"version", no_argument, nullptr, kVersion},
                                        {nullptr, 0, nullptr, 0}};
  opterr = 0;
  for (;;) {
    const int c = getopt_long(argc, argv, "", long_options, nullptr);
    if (c == -1) break;
    const char* name = c >= kFormat && c <= kVersion ? long_options[c - kFormat].name : "";
    switch (c) {
      case kFormat: {
        const auto format = protocol::parse_format(optarg);
        if (!format || *format == protocol::Format::automatic) {
          usage_error(std::string("bad value '") + optarg +
                      "' for --format (binary, ascii, motioncal)");
        }
        options.format = *format;
        break;
      }
      case kChip: {
        const auto chip = protocol::parse_chip(optarg);
        if (!chip)
          usage_error(std::string("bad value '") + optarg + "' for --chip (hmc5883l, qmc5883l)");
        options.chip = *chip;
        break;
      }
      case kGain: {
        const std::uint64_t code = parse_count(name, optarg);
        if (code > 255) usage_error(std::string("bad value '") + optarg + "' for --gain");
        options.gain_code = static_cast<std::uint8_t>(code);
        break;
      }
      case kRate:
        options.rate_hz = parse_number(name, optarg);
        break;
      case kCount:
        options.count = parse_count(name, optarg);
        break;
      case kSeed:
        options.seed = parse_count(name, optarg);
        break;
      case kNoise:
        options.noise_counts = parse_number(name, optarg);
        break;
      case kTruth:
        truth_path = optarg;
        break;
      case kField:
        field_ut = parse_number(name, optarg);
        break;
      case kCap:
        options.cap_deg = parse_number(name, optarg);
        break;
      case kCapAxis: {
        double axis[3];
        if (std::sscanf(optarg, "%lf,%lf,%lf", &axis[0], &axis[1], &axis[2]) != 3) {
          usage_error(std::string("bad value '") + optarg + "' for --cap-axis (X,Y,Z)");
        }
        for (int k = 0; k < 3; ++k) options.cap_axis[k] = axis[k];
        break;
      }
      case kTurn:
        options.turn_deg_per_frame = parse_number(name, optarg);
        break;
      case kStuck:
        if (std::string(optarg) != "x" && std::string(optarg) != "y" && std::string(optarg) != "z")
          usage_error(std::string("bad value '") + optarg + "' for --stuck (x, y or z)");
        options.stuck_axis = optarg[0] - 'x';
        break;
      case kFaults:
        try {
          options.faults = sim::parse_faults(optarg);
        } catch (const std::invalid_argument& e) {
          usage_error(e.what());
        }
        break;
      case kOutput:
        output_path = optarg;
        break;
      case kPty:
        use_pty = true;
        break;
      case kLinger:
        linger_s = parse_number(name, optarg);
        break;
      case kSamplesOut:
        samples_path = optarg;
        break;
      case kHelp:
        print_usage(stdout);
        return 0;
      case kVersion:
        std::printf("magcal-sim %s\n", MAGCAL_VERSION);
        return 0;
      default:
        usage_error(std::string("unknown or incomplete option '") + argv[optind - 1] + "'");
    }
  }
  if (optind < argc) usage_error(std::string("unexpected argument '") + argv[optind] + "'");
  if (use_pty && !output_path.empty()) usage_error("--pty and --output exclude each other");
  if (!(linger_s >= 0)) usage_error("--linger must be >= 0");

  std::unique_ptr<sim::BridgeSimulator> simulator;
  try {
    if (!truth_path.empty()) options.truth = sim::load_truth_file(truth_path);
    if (field_ut) options.truth.field_ut = *field_ut;
    simulator = std::make_unique<sim::BridgeSimulator>(options);
  } catch (const std::invalid_argument& e) {
    usage_error(e.what());
  }

  struct sigaction action {};
  action.sa_handler = on_signal;
  sigemptyset(&action.sa_mask);
  sigaction(SIGINT, &action, nullptr);
  sigaction(SIGTERM, &action, nullptr);
  std::signal(SIGPIPE, SIG_IGN);

  int fd = STDOUT_FILENO;
  int pty_slave = -1;
  if (use_pty) {
    int master = -1;
    char slave_name[256] = {};
    if (::openpty(&master, &pty_slave, slave_name, nullptr, nullptr) != 0) {
      std::fprintf(stderr, "magcal-sim: openpty: %s\n", std::strerror(errno));
      return 1;
    }
    set_raw(pty_slave);
    ::fcntl(master, F_SETFL, ::fcntl(master, F_GETFL) | O_NONBLOCK);
    fd = master;
    std::printf("%s\n", slave_name);
    std::fflush(stdout);
  } else if (!output_path.empty()) {
    fd = ::open(output_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_NOCTTY | O_CLOEXEC, 0644);
    if (fd < 0) {
      std::fprintf(stderr, "magcal-sim: cannot open '%s': %s\n", output_path.c_str(),
                   std::strerror(errno));
      return 1;
    }
    if (::isatty(fd)) set_raw(fd);
  }

  std::FILE* samples_out = nullptr;
  if (!samples_path.empty()) {
    samples_out = std::fopen(samples_path.c_str(), "w");
    if (samples_out == nullptr) {
      std::fprintf(stderr, "magcal-sim: cannot open '%s': %s\n", samples_path.c_str(),
                   std::strerror(errno));
      return 1;
    }
  }

  // As fast as possible: batch frames into big writes. Paced: one write per frame, on time.
  const bool paced = options.rate_hz > 0;
  const std::size_t batch_bytes = paced ? 1 : 64 * 1024;
  std::vector<std::uint8_t> bytes;
  bytes.reserve(batch_bytes + 256);
  timespec start{};
  clock_gettime(CLOCK_MONOTONIC, &start);
  std::uint64_t frame_index = 0;
  std::string pending_samples;
  // With --pty the host may send commands (protocol/FORMAT.md): read from the master before
  // each frame, answered in the same stream. A rate change restarts the pacing at the new rate;
  // while streaming is stopped only the answers go out.
  protocol::CommandParser commands;
  std::uint64_t paced_from = 0;  // frame_index where the current rate's pacing began
  double paced_rate_hz = options.rate_hz;
  while (!g_stop && (!options.count || frame_index < *options.count)) {
    if (paced) {
      const timespec due =
          add_seconds(start, static_cast<double>(frame_index - paced_from) / paced_rate_hz);
      while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &due, nullptr) == EINTR && !g_stop) {
      }
      if (g_stop) break;
    }
    if (use_pty) {
      std::uint8_t in[256];
      std::vector<protocol::CommandFrame> frames;
      ssize_t n = 0;
      while ((n = ::read(fd, in, sizeof in)) > 0)
        commands.feed(in, static_cast<std::size_t>(n), frames);
      for (const protocol::CommandFrame& command : frames) simulator->command(command, bytes);
      if (paced && simulator->options().rate_hz != paced_rate_hz &&
          simulator->options().rate_hz > 0) {
        paced_rate_hz = simulator->options().rate_hz;
        paced_from = frame_index;
        clock_gettime(CLOCK_MONOTONIC, &start);
      }
      if (!simulator->streaming()) {
        if (!bytes.empty() && write_all(fd, bytes.data(), bytes.size()) != WriteResult::ok) break;
        bytes.clear();
        // Stopped: no frame is owed; wait for the next command (at most a frame period, so a
        // signal is seen soon).
        pollfd readable{fd, POLLIN, 0};
        ::poll(&readable, 1, paced ? std::max(1, static_cast<int>(1000 / paced_rate_hz)) : 2);
        paced_from = frame_index;
        clock_gettime(CLOCK_MONOTONIC, &start);
        continue;
      }
    }
    const sim::EmittedFrame frame = simulator->next_frame(bytes);
    ++frame_index;
    if (samples_out != nullptr) {
      char line[128];
      const int n = std::snprintf(line, sizeof line, "%.17g %.17g %.17g %d\n", frame.x, frame.y,
                                  frame.z, frame.intact ? 1 : 0);
      pending_samples.append(line, static_cast<std::size_t>(n));
    }
    const bool last = options.count && frame_index == *options.count;
    if (bytes.size() >= batch_bytes || last) {
      const WriteResult result = write_all(fd, bytes.data(), bytes.size());
      bytes.clear();
      if (result == WriteResult::reader_gone) break;
      if (result == WriteResult::stopped) break;
      // --samples-out lists the frames that were written (an interrupted batch is not).
      if (samples_out != nullptr) {
        std::fwrite(pending_samples.data(), 1, pending_samples.size(), samples_out);
        pending_samples.clear();
      }
    }
  }
  if (samples_out != nullptr && std::fclose(samples_out) != 0) {
    std::fprintf(stderr, "magcal-sim: writing '%s' failed\n", samples_path.c_str());
    return 1;
  }
  if (use_pty) {
    if (!g_stop) wait_for_reader(pty_slave, linger_s);
    ::close(pty_slave);
    ::close(fd);
  } else if (fd != STDOUT_FILENO) {
    ::close(fd);
  }
  return 0;
}
