// The real magcal-sim and magcal decode binaries: files, a pty read back through a real tty
// read, signals, a reader that goes away, and bad command lines.
#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <termios.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <array>
#include <cerrno>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "magcal/protocol/command.hpp"
#include "magcal/protocol/decoder.hpp"
#include "magcal/sim/simulator.hpp"
#include "process.hpp"
#include "temp_dir.hpp"

namespace magcal::testing {
namespace {

namespace fs = std::filesystem;

const std::string kSim = MAGCAL_SIM_EXE;
const std::string kMagcal = MAGCAL_EXE;

struct Sent {
  std::array<double, 3> xyz;
  bool intact;
};

// What one `magcal decode` run left: its exit status, its stdout as text and as samples, and
// the counters it writes to stderr.
struct Decoded {
  int status = -1;
  std::string out;
  std::vector<std::array<double, 3>> samples;
  std::string counters;
};

class SimProcess : public ::testing::Test {
 protected:
  std::string path(const char* name) const { return (dir_.path() / name).string(); }
  // Runs `magcal decode ARGS...` (stdin from `stdin_path` when given) and reads what it printed.
  Decoded decode(const std::vector<std::string>& args, const std::string& stdin_path = "") const;

  TempDir dir_{"magcal-sim-test"};
};

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// --samples-out's lines: after its head, the chip line and the header (whose text
// SamplesOutIsFittedAsItIsAndFindsTheTruth checks), 'x y z 1' or 'x y z 0'.
std::vector<Sent> read_sent(const std::string& path) {
  std::vector<Sent> sent;
  std::istringstream in(read_text(path));
  std::string line;
  std::getline(in, line);
  EXPECT_TRUE(line.starts_with("# chip: ")) << line;
  std::getline(in, line);
  EXPECT_TRUE(line.ends_with(" intact")) << line;
  Sent s{};
  int intact = 0;
  while (in >> s.xyz[0] >> s.xyz[1] >> s.xyz[2] >> intact) {
    s.intact = intact == 1;
    sent.push_back(s);
  }
  EXPECT_TRUE(in.eof()) << "a line of " << path << " is not 'x y z 0|1'";
  return sent;
}

std::vector<std::array<double, 3>> read_decoded(const std::string& path) {
  std::vector<std::array<double, 3>> decoded;
  std::istringstream in(read_text(path));
  std::array<double, 3> v{};
  while (in >> v[0] >> v[1] >> v[2]) decoded.push_back(v);
  return decoded;
}

Decoded SimProcess::decode(const std::vector<std::string>& args,
                           const std::string& stdin_path) const {
  std::vector<std::string> argv = {kMagcal, "decode"};
  argv.insert(argv.end(), args.begin(), args.end());
  SpawnOptions io;
  io.stdin_path = stdin_path;
  io.stdout_path = path("decoded.txt");
  io.stderr_path = path("counters.json");
  Decoded decoded;
  decoded.status = run(argv, io);
  decoded.out = read_text(path("decoded.txt"));
  decoded.samples = read_decoded(path("decoded.txt"));
  decoded.counters = read_text(path("counters.json"));
  return decoded;
}

// Every decoded sample must be the next intact sent sample (in order); returns how many of the
// intact ones came out.
std::size_t check_against_sent(const std::vector<std::array<double, 3>>& decoded,
                               const std::vector<Sent>& sent) {
  std::size_t next = 0;
  for (const auto& d : decoded) {
    while (next < sent.size() && !(sent[next].intact && sent[next].xyz == d)) ++next;
    EXPECT_LT(next, sent.size()) << "decoded " << d[0] << " " << d[1] << " " << d[2]
                                 << " was not sent intact";
    if (next == sent.size()) return 0;
    ++next;
  }
  return decoded.size();
}

std::size_t count_intact(const std::vector<Sent>& sent) {
  std::size_t n = 0;
  for (const Sent& s : sent) n += s.intact ? 1 : 0;
  return n;
}

TEST_F(SimProcess, FaultyBinaryStreamDecodesOnlyIntactFrames) {
  ASSERT_EQ(run({kSim, "--rate", "0", "--count", "20000", "--seed", "4", "--faults",
                 "corrupt=0.05,garbage=0.05", "--output", path("capture.bin"), "--samples-out",
                 path("sent.txt")}),
            0);
  const auto sent = read_sent(path("sent.txt"));
  ASSERT_EQ(sent.size(), 20000u);
  const std::size_t intact = count_intact(sent);
  EXPECT_LT(intact, 20000u);  // the faults happened
  for (const char* format : {"binary", "auto"}) {
    SCOPED_TRACE(format);
    const Decoded d = decode({"--format", format, path("capture.bin")});
    ASSERT_EQ(d.status, 0) << d.counters;
    const std::size_t matched = check_against_sent(d.samples, sent);
    EXPECT_GE(static_cast<double>(matched), 0.95 * static_cast<double>(intact));
    EXPECT_NE(d.counters.find("\"format\": \"binary\""), std::string::npos) << d.counters;
    EXPECT_NE(d.counters.find("\"frames_ok\": " + std::to_string(d.samples.size())),
              std::string::npos)
        << d.counters;
  }
}

// A capture cut mid-frame: the frames before the cut decode, and the cut frame's bytes are
// reported as truncated_bytes, not lost from every count.
TEST_F(SimProcess, DecodeCountsTheFrameTheEndOfACaptureCutOff) {
  ASSERT_EQ(
      run({kSim, "--rate", "0", "--count", "11", "--seed", "3", "--output", path("capture.bin")}),
      0);
  const std::string whole = read_text(path("capture.bin"));
  ASSERT_EQ(whole.size(), 11u * MAGCAL_FRAME_SIZE);
  {
    std::ofstream cut(path("cut.bin"), std::ios::binary);
    cut << whole.substr(0, 10 * MAGCAL_FRAME_SIZE + 8);  // 8 bytes of the 11th frame
  }
  for (const char* format : {"binary", "auto"}) {
    SCOPED_TRACE(format);
    const Decoded d = decode({"--format", format, path("cut.bin")});
    ASSERT_EQ(d.status, 0) << d.counters;
    EXPECT_NE(d.counters.find("\"frames_ok\": 10,"), std::string::npos) << d.counters;
    EXPECT_NE(d.counters.find("\"truncated_bytes\": 8}"), std::string::npos) << d.counters;
  }
  // An unterminated last text line is held the same way.
  {
    std::ofstream text(path("lines.txt"));
    text << "1 2 3\n4 5";
  }
  const Decoded d = decode({"--format", "ascii", path("lines.txt")});
  ASSERT_EQ(d.status, 0) << d.counters;
  EXPECT_NE(d.counters.find("\"truncated_bytes\": 3}"), std::string::npos) << d.counters;
}

// A bridge capture given to magcal fit as if it were text said only that a field of NUL bytes
// is not a number: the message names a binary capture and the pipe that reads it, which does.
TEST_F(SimProcess, FitOfABinaryCaptureSaysToDecodeItFirstAndThatPipeFits) {
  ASSERT_EQ(
      run({kSim, "--rate", "0", "--count", "2000", "--seed", "5", "--output", path("cap.bin")}), 0);
  SpawnOptions io;
  io.stdout_path = path("fit.json");
  io.stderr_path = path("fit.err");
  EXPECT_EQ(run({kMagcal, "fit", path("cap.bin")}, io), 2);
  const std::string err = read_text(path("fit.err"));
  EXPECT_NE(err.find("this looks like a binary capture of the bridge, which `magcal decode FILE | "
                     "magcal fit -` reads"),
            std::string::npos)
      << err;
  const Decoded d = decode({path("cap.bin")});
  ASSERT_EQ(d.status, 0) << d.counters;
  io.stdin_path = path("decoded.txt");
  EXPECT_EQ(run({kMagcal, "fit", "-"}, io), 0) << read_text(path("fit.err"));
  // A text file's bad line is not called binary.
  {
    std::ofstream text(path("bad.txt"));
    text << "1 2 3\n4 five 6\n";
  }
  io.stdin_path.clear();
  EXPECT_EQ(run({kMagcal, "fit", path("bad.txt")}, io), 2);
  EXPECT_EQ(read_text(path("fit.err")).find("binary"), std::string::npos)
      << read_text(path("fit.err"));
}

// ascii lines come out as sent; MotionCal's integers of 0.1 uT come out in uT, each the double
// nearest a tenth of what was sent, as the counters' "units" say and --samples-out writes them.
TEST_F(SimProcess, TextStreamsDecodeExactly) {
  for (const char* format : {"ascii", "motioncal"}) {
    const bool motioncal = std::string(format) == "motioncal";
    SCOPED_TRACE(format);
    ASSERT_EQ(run({kSim, "--format", format, "--rate", "0", "--count", "3000", "--seed", "9",
                   "--output", path("capture.txt"), "--samples-out", path("sent.txt")}),
              0);
    const auto sent = read_sent(path("sent.txt"));
    ASSERT_EQ(sent.size(), 3000u);
    // Through stdin ("-") this time.
    const Decoded d = decode({"--format", format, "-"}, path("capture.txt"));
    ASSERT_EQ(d.status, 0) << d.counters;
    const auto& decoded = d.samples;
    ASSERT_EQ(decoded.size(), sent.size());
    for (std::size_t i = 0; i < sent.size(); ++i) {
      ASSERT_TRUE(sent[i].intact);
      ASSERT_EQ(decoded[i], sent[i].xyz) << i;
    }
    EXPECT_NE(d.counters.find(motioncal ? "\"units\": \"uT\"" : "\"units\": \"counts\""),
              std::string::npos)
        << d.counters;
  }
}

// What `magcal decode` prints is in the unit its counters name: a conversion the stream cannot
// support is refused before any sample is printed, and converted values print without the
// rounding noise of the conversion (101 * 0.1 is 10.100000000000001 as a double).
TEST_F(SimProcess, DecodePrintsInTheUnitItNamesOrRefuses) {
  std::ofstream(path("ascii.txt")) << "100 200 300\n101 -51 7\n";
  std::ofstream(path("motioncal.txt")) << "Raw:1,2,3,4,5,6,101,-51,300\nUni:0,0,0,0,0,0,0,0,0\n";
  struct Case {
    std::vector<std::string> args;
    int status;
    std::string out;    // stdout, whole
    std::string units;  // the counters' "units"; empty: no counters
    std::string error;  // part of stderr
  };
  const std::vector<Case> cases = {
      {{"ascii.txt"}, 0, "100 200 300\n101 -51 7\n", "counts", ""},
      {{"--units", "gauss", "ascii.txt"}, 2, "", "", "no gain to convert by"},
      {{"--format", "ascii", "--units", "uT", "ascii.txt"}, 2, "", "", "--input-units"},
      {{"--input-units", "uT", "--units", "gauss", "ascii.txt"},
       0,
       "1 2 3\n1.01 -0.51 0.07\n",
       "gauss",
       ""},
      {{"motioncal.txt"}, 0, "10.1 -5.1 30\n", "uT", ""},
      {{"--units", "uT", "motioncal.txt"}, 0, "10.1 -5.1 30\n", "uT", ""},
      {{"--units", "gauss", "motioncal.txt"}, 0, "0.101 -0.051 0.3\n", "gauss", ""},
      {{"--units", "mG", "motioncal.txt"}, 0, "101 -51 300\n", "mG", ""},
      {{"--units", "counts", "motioncal.txt"}, 2, "", "", "0.1 uT, not register counts"},
  };
  for (const Case& c : cases) {
    std::string legend;
    for (const std::string& arg : c.args) legend += arg + " ";
    SCOPED_TRACE(legend);
    std::vector<std::string> argv = {kMagcal, "decode"};
    for (const std::string& arg : c.args)
      argv.push_back(arg.ends_with(".txt") ? path(arg.c_str()) : arg);
    SpawnOptions io;
    io.stdout_path = path("out.txt");
    io.stderr_path = path("err.txt");
    EXPECT_EQ(run(argv, io), c.status);
    EXPECT_EQ(read_text(path("out.txt")), c.out);
    const std::string err = read_text(path("err.txt"));
    if (c.units.empty()) {
      EXPECT_EQ(err.find("\"units\""), std::string::npos) << err;
    } else {
      EXPECT_NE(err.find("\"units\": \"" + c.units + "\""), std::string::npos) << err;
    }
    EXPECT_NE(err.find(c.error), std::string::npos) << err;
  }
}

// Binary frames converted by their gain print to 0.00001 G (0.001 uT), below any chip's step,
// and read back within half that step of the exact conversion.
TEST_F(SimProcess, DecodedBinaryFramesInUtPrintToAThousandthOfAMicrotesla) {
  ASSERT_EQ(run({kSim, "--rate", "0", "--count", "500", "--seed", "7", "--output",
                 path("capture.bin"), "--samples-out", path("sent.txt")}),
            0);
  const Decoded in_counts = decode({path("capture.bin")});
  ASSERT_EQ(in_counts.status, 0) << in_counts.counters;
  const Decoded in_ut = decode({"--units", "uT", path("capture.bin")});
  ASSERT_EQ(in_ut.status, 0) << in_ut.counters;
  const auto& counts = in_counts.samples;
  const auto& ut = in_ut.samples;
  ASSERT_EQ(counts.size(), ut.size());
  ASSERT_GT(counts.size(), 0u);
  const std::string& text = in_ut.out;
  // The simulator's default HMC5883L gain: 1090 LSB/gauss, 100 uT per gauss.
  constexpr double kUtPerCount = 100.0 / 1090;
  for (std::size_t i = 0; i < counts.size(); ++i)
    for (std::size_t k = 0; k < 3; ++k)
      ASSERT_NEAR(ut[i][k], counts[i][k] * kUtPerCount, 0.0005) << i;
  for (std::istringstream in(text); in;) {
    std::string number;
    if (!(in >> number)) break;
    const auto point = number.find('.');
    ASSERT_TRUE(point == std::string::npos || number.size() - point - 1 <= 3) << number;
  }
}

// Reads everything a pty carries until the sim closes it.
std::vector<std::uint8_t> read_pty_until_closed(const std::string& slave_path, bool& raw) {
  const int fd = ::open(slave_path.c_str(), O_RDONLY | O_NOCTTY);
  EXPECT_GE(fd, 0) << slave_path;
  std::vector<std::uint8_t> bytes;
  if (fd < 0) return bytes;
  termios tio{};
  raw = ::tcgetattr(fd, &tio) == 0 && (tio.c_lflag & ICANON) == 0 && (tio.c_lflag & ECHO) == 0 &&
        (tio.c_oflag & OPOST) == 0;
  std::array<std::uint8_t, 4096> chunk{};
  for (;;) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 20000) <= 0) break;  // nothing for 20 s: give up (the test then fails)
    const ssize_t n = ::read(fd, chunk.data(), chunk.size());
    if (n > 0) {
      bytes.insert(bytes.end(), chunk.begin(), chunk.begin() + n);
      continue;
    }
    if (n < 0 && errno == EINTR) continue;
    break;  // 0 or EIO: the sim closed its side
  }
  ::close(fd);
  return bytes;
}

std::string read_first_line(int fd) {
  std::string line;
  char c = 0;
  while (::read(fd, &c, 1) == 1 && c != '\n') line += c;
  return line;
}

TEST_F(SimProcess, PtyStreamReadBackThroughARealTty) {
  for (const char* rate : {"0", "4000"}) {  // as fast as possible, and paced
    SCOPED_TRACE(rate);
    SpawnOptions io;
    io.stdout_to_pipe = true;
    const Child sim =
        spawn({kSim, "--pty", "--rate", rate, "--count", "4000", "--seed", "3", "--faults",
               "corrupt=0.05,garbage=0.05", "--samples-out", path("sent.txt")},
              io);
    const std::string slave = read_first_line(sim.stdout_pipe);
    ASSERT_EQ(slave.rfind("/dev/pts/", 0), 0u) << slave;
    bool raw = false;
    const auto bytes = read_pty_until_closed(slave, raw);
    EXPECT_TRUE(raw);
    ::close(sim.stdout_pipe);
    ASSERT_EQ(wait_for(sim), 0);

    protocol::DecoderOptions options;
    options.format = protocol::Format::binary;
    auto decoder = protocol::make_decoder(options);
    std::vector<protocol::Sample> samples;
    decoder->feed(bytes.data(), bytes.size(), samples);
    std::vector<std::array<double, 3>> decoded;
    for (const auto& s : samples) decoded.push_back({s.x, s.y, s.z});
    const auto sent = read_sent(path("sent.txt"));
    ASSERT_EQ(sent.size(), 4000u);
    const std::size_t matched = check_against_sent(decoded, sent);
    EXPECT_GE(static_cast<double>(matched), 0.95 * static_cast<double>(count_intact(sent)));
  }
}

// `magcal decode` of a pty: when magcal-sim closes its side, the tty reads EIO, and that is the
// end of the input as end of file is: every frame decoded, exit 0, no read error said.
TEST_F(SimProcess, DecodeOfAPtyWhoseWriterClosedEndsAsAtEndOfFile) {
  SpawnOptions sim_io;
  sim_io.stdout_to_pipe = true;
  const Child sim = spawn({kSim, "--pty", "--rate", "0", "--count", "300", "--seed", "3",
                           "--samples-out", path("sent.txt")},
                          sim_io);
  const std::string slave = read_first_line(sim.stdout_pipe);
  ASSERT_EQ(slave.rfind("/dev/pts/", 0), 0u) << slave;
  const Decoded d = decode({"--format", "binary", slave});
  EXPECT_EQ(d.status, 0) << d.counters;
  ::close(sim.stdout_pipe);
  ASSERT_EQ(wait_for(sim), 0);
  const auto sent = read_sent(path("sent.txt"));
  ASSERT_EQ(sent.size(), 300u);
  EXPECT_EQ(d.samples.size(), 300u);
  EXPECT_EQ(check_against_sent(d.samples, sent), d.samples.size());
  EXPECT_EQ(d.counters.find("Input/output error"), std::string::npos) << d.counters;
  EXPECT_NE(d.counters.find("\"frames_ok\": 300"), std::string::npos) << d.counters;
}

TEST_F(SimProcess, SigtermStopsCleanlyAndSamplesMatchWhatWasWritten) {
  const Child sim = spawn({kSim, "--rate", "200", "--format", "ascii", "--output",
                           path("capture.txt"), "--samples-out", path("sent.txt")});
  // Stopped once it has written frames, so there is something to compare.
  ASSERT_TRUE(poll_until(
      [&] {
        std::error_code error;
        return std::filesystem::file_size(path("capture.txt"), error) > 0 && !error;
      },
      std::chrono::seconds(30)));
  ::kill(sim.pid, SIGTERM);
  ASSERT_EQ(wait_for(sim, std::chrono::seconds(10)), 0);
  const auto sent = read_sent(path("sent.txt"));
  EXPECT_GT(sent.size(), 0u);
  const Decoded d = decode({"--format", "ascii", path("capture.txt")});
  ASSERT_EQ(d.status, 0) << d.counters;
  EXPECT_EQ(d.samples.size(), sent.size());
}

TEST_F(SimProcess, OutputToATtySetsItRawAndDeliversEveryFrame) {
  int master = -1, slave = -1;
  char slave_name[256] = {};
  ASSERT_EQ(::openpty(&master, &slave, slave_name, nullptr, nullptr), 0);
  termios cooked{};
  ASSERT_EQ(::tcgetattr(slave, &cooked), 0);
  ASSERT_NE(cooked.c_lflag & ICANON, 0u);  // a fresh pty is cooked: the sim must change that
  const Child sim = spawn({kSim, "--rate", "0", "--count", "3000", "--seed", "12", "--output",
                           slave_name, "--samples-out", path("sent.txt")});
  // Read the master side while the sim writes (the pty buffer is only a few KB).
  std::vector<std::uint8_t> bytes;
  std::array<std::uint8_t, 4096> chunk{};
  for (;;) {
    pollfd p{master, POLLIN, 0};
    if (::poll(&p, 1, 2000) <= 0) break;  // quiet for 2 s after the sim is done
    const ssize_t n = ::read(master, chunk.data(), chunk.size());
    if (n <= 0) break;
    bytes.insert(bytes.end(), chunk.begin(), chunk.begin() + n);
  }
  ASSERT_EQ(wait_for(sim), 0);
  termios after{};
  ASSERT_EQ(::tcgetattr(slave, &after), 0);
  EXPECT_EQ(after.c_lflag & (ICANON | ECHO), 0u);
  EXPECT_EQ(after.c_oflag & OPOST, 0u);  // no LF -> CRLF translation of binary data
  ::close(slave);
  ::close(master);
  EXPECT_EQ(bytes.size(), 3000u * 16u);
  protocol::DecoderOptions options;
  options.format = protocol::Format::binary;
  auto decoder = protocol::make_decoder(options);
  std::vector<protocol::Sample> samples;
  decoder->feed(bytes.data(), bytes.size(), samples);
  const auto sent = read_sent(path("sent.txt"));
  ASSERT_EQ(samples.size(), sent.size());
  for (std::size_t i = 0; i < sent.size(); ++i) {
    ASSERT_EQ((std::array<double, 3>{samples[i].x, samples[i].y, samples[i].z}), sent[i].xyz);
  }
}

// `magcal-sim > /dev/ttyUSB1`: a cooked tty would turn each 0x0A into 0D 0A and corrupt every
// frame, so binary output to a tty on stdout is refused with the options that write one whole.
TEST_F(SimProcess, BinaryOutputToATtyOnStdoutIsRefusedWithTheOptionsThatWriteOne) {
  int master = -1, slave = -1;
  char slave_name[256] = {};
  ASSERT_EQ(::openpty(&master, &slave, slave_name, nullptr, nullptr), 0);
  SpawnOptions io;
  io.stdout_path = slave_name;
  io.stderr_path = path("err.txt");
  EXPECT_EQ(run({kSim, "--rate", "0", "--count", "100", "--seed", "12"}, io), 2);
  const std::string err = read_text(path("err.txt"));
  EXPECT_NE(err.find("stdout is a terminal"), std::string::npos) << err;
  EXPECT_NE(err.find("--output PATH"), std::string::npos) << err;
  EXPECT_NE(err.find("--pty"), std::string::npos) << err;
  termios after{};
  ASSERT_EQ(::tcgetattr(slave, &after), 0);
  EXPECT_NE(after.c_lflag & ICANON, 0u);  // the terminal is left as it was
  ::fcntl(master, F_SETFL, ::fcntl(master, F_GETFL) | O_NONBLOCK);
  std::array<std::uint8_t, 64> chunk{};
  EXPECT_LE(::read(master, chunk.data(), chunk.size()), 0) << "a frame reached the tty";
  // Text formats are lines a terminal shows: still written.
  io.stderr_path = path("err2.txt");
  EXPECT_EQ(run({kSim, "--rate", "0", "--count", "3", "--format", "ascii"}, io), 0)
      << read_text(path("err2.txt"));
  ::close(slave);
  ::close(master);
}

char process_state(pid_t pid) {
  const std::string stat = read_text("/proc/" + std::to_string(pid) + "/stat");
  const std::size_t close_paren = stat.rfind(')');
  return close_paren != std::string::npos && close_paren + 2 < stat.size() ? stat[close_paren + 2]
                                                                           : '?';
}

TEST_F(SimProcess, ReaderGoneDoesNotMakeTheSimSpin) {
  SpawnOptions io;
  io.stdout_to_pipe = true;
  const Child sim = spawn({kSim, "--pty", "--rate", "0"}, io);
  const std::string slave = read_first_line(sim.stdout_pipe);
  ASSERT_EQ(slave.rfind("/dev/pts/", 0), 0u) << slave;
  {
    const int fd = ::open(slave.c_str(), O_RDONLY | O_NOCTTY);
    ASSERT_GE(fd, 0);
    std::array<std::uint8_t, 4096> chunk{};
    EXPECT_GT(::read(fd, chunk.data(), chunk.size()), 0);
    ::close(fd);  // the reader goes away; the sim keeps writing into a filling buffer
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  // A spinning writer is always runnable ('R'); a waiting one sleeps ('S').
  int running = 0;
  for (int i = 0; i < 20; ++i) {
    running += process_state(sim.pid) == 'R' ? 1 : 0;
    std::this_thread::sleep_for(std::chrono::milliseconds(25));
  }
  EXPECT_LE(running, 3);
  // A new reader still gets data (the sim waited, it did not give up).
  {
    const int fd = ::open(slave.c_str(), O_RDONLY | O_NOCTTY);
    ASSERT_GE(fd, 0);
    std::array<std::uint8_t, 4096> chunk{};
    pollfd p{fd, POLLIN, 0};
    EXPECT_EQ(::poll(&p, 1, 5000), 1);
    EXPECT_GT(::read(fd, chunk.data(), chunk.size()), 0);
    ::close(fd);
  }
  ::kill(sim.pid, SIGINT);
  EXPECT_EQ(wait_for(sim, std::chrono::seconds(10)), 0);
  ::close(sim.stdout_pipe);
}

// magcal-sim --pty answers the bridge's commands on the same line (protocol/FORMAT.md), as the
// firmware does: read back through a real tty with the host's AckParser.
TEST_F(SimProcess, PtyAnswersCommandsAndAStuckAxisFailsTheSelfTest) {
  SpawnOptions io;
  io.stdout_to_pipe = true;
  const Child sim = spawn({kSim, "--pty", "--rate", "100", "--stuck", "z"}, io);
  const std::string slave = read_first_line(sim.stdout_pipe);
  ASSERT_EQ(slave.rfind("/dev/pts/", 0), 0u) << slave;
  const int fd = ::open(slave.c_str(), O_RDWR | O_NOCTTY);
  ASSERT_GE(fd, 0);
  termios tio{};
  ASSERT_EQ(::tcgetattr(fd, &tio), 0);
  cfmakeraw(&tio);
  ASSERT_EQ(::tcsetattr(fd, TCSANOW, &tio), 0);
  protocol::AckParser parser;
  std::vector<protocol::Ack> acks;
  auto ask = [&](protocol::Command command, std::initializer_list<std::uint8_t> args,
                 std::uint16_t sequence) -> std::optional<protocol::Ack> {
    const auto frame = protocol::encode_command(sequence, command, args);
    EXPECT_EQ(::write(fd, frame.data(), frame.size()), static_cast<ssize_t>(frame.size()));
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    while (std::chrono::steady_clock::now() < deadline) {
      for (const auto& ack : acks)
        if (ack.sequence == sequence) return ack;
      pollfd p{fd, POLLIN, 0};
      if (::poll(&p, 1, 1000) != 1) continue;
      std::array<std::uint8_t, 4096> chunk{};
      const ssize_t n = ::read(fd, chunk.data(), chunk.size());
      if (n > 0) parser.feed(chunk.data(), static_cast<std::size_t>(n), acks);
    }
    return std::nullopt;
  };
  const auto identify = ask(protocol::Command::identify, {}, 1);
  ASSERT_TRUE(identify.has_value());
  const auto id = protocol::parse_identity(*identify);
  ASSERT_TRUE(id.has_value());
  EXPECT_EQ(id->chip, protocol::Chip::hmc5883l);
  EXPECT_EQ(id->rate_hz, 100u);
  const auto rate = ask(protocol::Command::set_rate, {160}, 2);
  ASSERT_TRUE(rate.has_value());
  EXPECT_TRUE(rate->ok());
  const auto test = ask(protocol::Command::self_test, {}, 3);
  ASSERT_TRUE(test.has_value());
  const auto reading = protocol::parse_self_test(*test);
  ASSERT_TRUE(reading.has_value());
  const auto judgement = protocol::judge_self_test(*reading);
  EXPECT_FALSE(judgement.pass);
  ASSERT_FALSE(judgement.reasons.empty());
  EXPECT_EQ(judgement.reasons[0], "z positive bias 17 counts outside 243..575");
  const auto nonsense = ask(protocol::Command::set_range, {42}, 4);
  ASSERT_TRUE(nonsense.has_value());
  EXPECT_EQ(nonsense->status, protocol::AckStatus::unsupported_value);
  ::close(fd);
  ::kill(sim.pid, SIGINT);
  EXPECT_EQ(wait_for(sim, std::chrono::seconds(10)), 0);
  ::close(sim.stdout_pipe);
}

// At the default HMC5883L gain 1 (datasheet: 1090 LSB/G; 1 G = 100 uT) a field of F uT reads
// F / 100 * 1090 counts, centred on the hard iron in counts.
TEST_F(SimProcess, TruthFileAndFieldSetTheModelInMicrotesla) {
  {
    std::ofstream truth(path("truth.json"));
    truth << R"({"field_ut": 50, "soft_iron": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],)"
          << R"( "hard_iron_ut": [10, -5, 2.5]})";
  }
  for (const auto& [extra, field_ut] :
       {std::pair{std::vector<std::string>{}, 50.0},
        std::pair{std::vector<std::string>{"--field", "25"}, 25.0}}) {
    SCOPED_TRACE(field_ut);
    std::vector<std::string> argv = {kSim,
                                     "--rate",
                                     "0",
                                     "--count",
                                     "500",
                                     "--noise",
                                     "0",
                                     "--truth",
                                     path("truth.json"),
                                     "--format",
                                     "ascii",
                                     "--output",
                                     path("capture.txt"),
                                     "--samples-out",
                                     path("sent.txt")};
    argv.insert(argv.end(), extra.begin(), extra.end());
    ASSERT_EQ(run(argv), 0);
    constexpr double kCountsPerUt = 1090.0 / 100;
    for (const Sent& s : read_sent(path("sent.txt"))) {
      const double dx = s.xyz[0] - 10 * kCountsPerUt, dy = s.xyz[1] + 5 * kCountsPerUt,
                   dz = s.xyz[2] - 2.5 * kCountsPerUt;
      // Give or take the rounding to whole counts (<= 0.87).
      EXPECT_NEAR(std::sqrt(dx * dx + dy * dy + dz * dz), field_ut * kCountsPerUt, 1.0);
    }
  }
}

// --samples-out is read as it is by `magcal fit`, no option given: its header picks the columns
// and names their unit, its chip line the chip, and the fit finds the truth the simulator was
// given, in that unit.
TEST_F(SimProcess, SamplesOutIsFittedAsItIsAndFindsTheTruth) {
  const struct {
    const char* format;
    protocol::Chip chip;
    Unit unit;
    const char* head;
    // 1 % of the field (523 counts, 48 uT): a fit of the wrong columns or unit is off by far
    // more, and 3000 samples' noise moves b by well under a tenth of it (measured: 0.21 counts,
    // 0.0011 uT).
    double b_tolerance;
  } cases[] = {
      {"binary", protocol::Chip::hmc5883l, Unit::counts,
       "# chip: hmc5883l\nx_counts y_counts z_counts intact\n", 5.2},
      {"motioncal", protocol::Chip::qmc5883l, Unit::microtesla,
       "# chip: qmc5883l\nx_uT y_uT z_uT intact\n", 0.48},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.format);
    ASSERT_EQ(run({kSim, "--rate", "0", "--count", "3000", "--seed", "5", "--format", c.format,
                   "--chip", protocol::to_string(c.chip), "--output", "/dev/null", "--samples-out",
                   path("sent.txt")}),
              0);
    EXPECT_TRUE(read_text(path("sent.txt")).starts_with(c.head));
    SpawnOptions io;
    io.stdout_path = path("fit.json");
    io.stderr_path = path("fit.err");
    ASSERT_EQ(run({kMagcal, "fit", path("sent.txt")}, io), 0) << read_text(path("fit.err"));
    EXPECT_EQ(read_text(path("fit.err")), "");
    const auto fit = nlohmann::json::parse(read_text(path("fit.json")));
    EXPECT_EQ(fit.at("samples").at("total"), 3000);
    EXPECT_EQ(fit.at("units"), to_string(c.unit));
    EXPECT_EQ(fit.at("chip"), protocol::to_string(c.chip));
    const sim::TrueCalibration truth =
        sim::true_calibration({}, c.chip, sim::chip_defaults(c.chip).gain_code, c.unit);
    for (std::size_t i = 0; i < 3; ++i)
      EXPECT_NEAR(fit.at("calibration").at("b").at(i).get<double>(), truth.b[i], c.b_tolerance)
          << "axis " << i;
  }
}

// The chip line names the overflow marker: a QMC5883L's 32767 or -32768 is not fitted, as
// magcal decode drops it, and counted in samples.overflow (the HMC5883L's -4096 would not be it).
TEST_F(SimProcess, SamplesOutOfAQmcLeavesItsOverflowMarkersOutOfTheFit) {
  ASSERT_EQ(run({kSim, "--rate", "0", "--count", "3000", "--seed", "6", "--chip", "qmc5883l",
                 "--overflow", "0.05", "--output", "/dev/null", "--samples-out", path("sent.txt")}),
            0);
  const std::size_t overflowed = 3000 - count_intact(read_sent(path("sent.txt")));
  EXPECT_GT(overflowed, 100u);  // the faults happened (about 150 expected)
  SpawnOptions io;
  io.stdout_path = path("fit.json");
  io.stderr_path = path("fit.err");
  ASSERT_EQ(run({kMagcal, "fit", path("sent.txt")}, io), 0) << read_text(path("fit.err"));
  const auto fit = nlohmann::json::parse(read_text(path("fit.json")));
  EXPECT_EQ(fit.at("samples").at("overflow"), overflowed);
  EXPECT_EQ(fit.at("samples").at("total"), 3000 - overflowed);
  EXPECT_NE(read_text(path("fit.err")).find("qmc5883l's overflow marker"), std::string::npos)
      << read_text(path("fit.err"));
}

TEST_F(SimProcess, TheCommandLineAndTheDaemonsSpecMakeTheSameBytes) {
  // magcal-sim's options and `magcald --device sim:...` are read through one table: the same
  // settings in either syntax make the same stream.
  const std::string spec =
      "rate=0,count=400,seed=9,cap=40,cap-axis=1:1:0,noise=2,corrupt=0.05,drop=0.02,gain=3,"
      "turn=5,format=binary";
  magcal::sim::BridgeSimulator simulator(magcal::sim::parse_sim_spec(spec));
  std::vector<std::uint8_t> expected;
  for (int i = 0; i < 400; ++i) simulator.next_frame(expected);
  const std::string from_spec(expected.begin(), expected.end());
  const std::vector<std::vector<std::string>> command_lines = {
      {"--cap-axis", "1,1,0", "--corrupt", "0.05", "--drop", "0.02"},
      {"--cap-axis=1:1:0", "--faults", "corrupt=0.05,drop=0.02"},
  };
  for (const auto& options : command_lines) {
    SCOPED_TRACE(options[0]);
    std::vector<std::string> argv = {
        kSim,           "--rate",  "0", "--count", "400", "--seed", "9", "--cap",
        "40",           "--noise", "2", "--gain",  "3",   "--turn", "5", "--output",
        path("out.bin")};
    argv.insert(argv.end(), options.begin(), options.end());
    ASSERT_EQ(run(argv), 0);
    const std::string bytes = read_text(path("out.bin"));
    EXPECT_EQ(bytes.size(), from_spec.size());
    EXPECT_TRUE(bytes == from_spec);
  }
}

TEST_F(SimProcess, CommandLineErrorsAreExitStatusTwoWithAMessage) {
  const std::vector<std::pair<std::vector<std::string>, const char*>> cases = {
      {{kSim, "--rate", "abc"}, "--rate"},
      {{kSim, "--faults", "foo=1"}, "foo"},
      {{kSim, "--format", "auto"}, "--format"},
      {{kSim, "--truth", "/nonexistent/truth.json"}, "truth"},
      {{kSim, "--cap", "0"}, "cap"},
      {{kSim, "--field", "0"}, "field"},
      {{kSim, "--cap-axis", "1,0"}, "--cap-axis"},
      {{kSim, "--corrupt", "2"}, "--corrupt"},
      {{kSim, "--bogus"}, "--bogus"},
      {{kMagcal, "decode"}, "no input"},
      {{kMagcal, "decode", "--format", "nmea", "x"}, "--format"},
      {{kMagcal, "decode", "--units", "tesla", "x"}, "--units"},
      {{kMagcal, "decode", "/nonexistent/capture.bin"}, "cannot open"},
  };
  for (const auto& [argv, mention] : cases) {
    SCOPED_TRACE(argv[1]);
    SpawnOptions io;
    io.stdout_path = path("out.txt");
    io.stderr_path = path("err.txt");
    EXPECT_EQ(run(argv, io), 2);
    EXPECT_NE(read_text(path("err.txt")).find(mention), std::string::npos)
        << read_text(path("err.txt"));
  }
  SpawnOptions io;
  io.stdout_path = path("out.txt");
  EXPECT_EQ(run({kSim, "--help"}, io), 0);
  EXPECT_NE(read_text(path("out.txt")).find("--samples-out"), std::string::npos);
  EXPECT_EQ(run({kSim, "--version"}, io), 0);
  EXPECT_EQ(read_text(path("out.txt")).rfind("magcal-sim ", 0), 0u);
  // Nothing decodable: exit status 1, counters still reported.
  { std::ofstream(path("empty.bin")) << "nothing to see\n"; }
  io.stderr_path = path("err.txt");
  EXPECT_EQ(run({kMagcal, "decode", path("empty.bin")}, io), 1);
  EXPECT_NE(read_text(path("err.txt")).find("\"bad_lines\": 1"), std::string::npos);
}

}  // namespace
}  // namespace magcal::testing
