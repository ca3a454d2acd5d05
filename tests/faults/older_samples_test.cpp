// An older session's samples served from its samples.csv (GET /sessions/{id}/samples), read a
// block at a time: the reply is the file's rows and the daemon's peak RSS hardly grows; a file
// edited before the reply is refused, one cut while it is sent cuts the reply short. Here, not in
// tests/daemon, because it bounds the daemon's RSS (not measurable under qemu-user).
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include "daemon_harness.hpp"
#include "daemon_on.hpp"
#include "fault_support.hpp"
#include "process_run.hpp"
#include "text_files.hpp"

using namespace std::chrono_literals;
using namespace magcal::testing;  // the harness of tests/support
using nlohmann::json;

namespace {

// A figure of /proc/PID/status in kB ("VmHWM:", peak resident memory), 0 if unread.
std::size_t status_kb(pid_t pid, const std::string& field) {
  std::ifstream status("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(status, line))
    if (line.starts_with(field)) return std::stoul(line.substr(field.size()));
  return 0;
}

std::size_t peak_rss_kb(pid_t pid) {
  return status_kb(pid, "VmHWM:");
}

// A stopped session `id` of `samples` samples in `state`, as magcald writes it (rows in the
// shortest round-trip form, as magcald formats them). Returns its samples.csv.
std::filesystem::path write_session(const std::filesystem::path& state, const std::string& id,
                                    int samples) {
  const auto dir = state / "sessions" / id;
  std::filesystem::create_directories(dir);
  write_text(
      dir / "session.json",
      R"({"id": ")" + id + R"(", "label": null, "state": "stopped", )" +
          R"("started_at": "2026-12-01T12:00:00Z", "stopped_at": "2026-12-01T13:00:00Z", )" +
          R"("samples": )" + std::to_string(samples) +
          R"(, "rate_hz": 75.0, "stop_reason": "requested", "coverage": {"fraction": 0.0, )" +
          R"("regions_total": 100, "regions_hit": 0, "hit": ")" + std::string(100, '0') +
          R"("}, "has_result": false, "max_samples": 5000000, "duration_s": null, )" +
          R"("auto_stop_coverage": null, "bridge": null, "chip": "hmc5883l", )" +
          R"("units": "uT", "chip_source": "device", "result_acceptance": null, )" +
          R"("format_version": 2})" + "\n");
  std::string text = "x_uT,y_uT,z_uT\n";
  char line[96];
  for (int i = 0; i < samples; ++i) {
    const double u = -1 + 2.0 * (i + 0.5) / samples, phi = 2.39996 * i;
    const double axes[3] = {50 * std::sqrt(1 - u * u) * std::cos(phi) + 10,
                            50 * std::sqrt(1 - u * u) * std::sin(phi) - 5, 50 * u + 3};
    char* cursor = line;
    for (int axis = 0; axis < 3; ++axis) {
      cursor = std::to_chars(cursor, line + sizeof line, axes[axis]).ptr;
      *cursor++ = axis < 2 ? ',' : '\n';
    }
    text.append(line, cursor);
  }
  write_text(dir / "samples.csv", text);
  return dir / "samples.csv";
}

// A state dir with two stopped sessions: an older one of `count` samples and a newer one of 10.
// Returns the older one's samples.csv.
std::filesystem::path write_two_sessions(const std::filesystem::path& state, int count) {
  const auto older = write_session(state, "20261201-120000-1", count);
  write_session(state, "20261201-140000-2", 10);
  return older;
}

// A chunked HTTP/1.1 reply read off a raw socket: its head, its body decoded, and whether the
// final (empty) chunk came, which is how a client tells a whole body from one cut short.
struct ChunkedReply {
  std::string head;
  std::string body;
  bool complete = false;
};

ChunkedReply decode_chunked(const std::string& raw) {
  ChunkedReply reply;
  const std::size_t head_end = raw.find("\r\n\r\n");
  if (head_end == std::string::npos) return reply;
  reply.head = raw.substr(0, head_end);
  std::size_t pos = head_end + 4;
  while (true) {
    const std::size_t line_end = raw.find("\r\n", pos);
    if (line_end == std::string::npos) return reply;
    const std::size_t size = std::stoul(raw.substr(pos, line_end - pos), nullptr, 16);
    if (size == 0) {
      reply.complete = raw.compare(line_end, 4, "\r\n\r\n") == 0;
      return reply;
    }
    if (line_end + 2 + size + 2 > raw.size()) {  // a chunk cut off: keep what came
      reply.body += raw.substr(line_end + 2, size);
      return reply;
    }
    reply.body += raw.substr(line_end + 2, size);
    pos = line_end + 2 + size + 2;
  }
}

// GET `path` with a small receive buffer, so the daemon can be no more than its socket buffers
// ahead of what was read; `between` runs once `after_bytes` of the reply have come. Reads to EOF.
std::string raw_get(int port, const std::string& path, std::size_t after_bytes,
                    const std::function<void()>& between) {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  const int small = 16384;
  ::setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &small, sizeof small);
  const timeval limit{60, 0};  // only so that a daemon that never ends the reply fails the test
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &limit, sizeof limit);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<std::uint16_t>(port));
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  std::string raw;
  if (::connect(fd, reinterpret_cast<const sockaddr*>(&address), sizeof address) == 0) {
    const std::string request =
        "GET " + path + " HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n";
    if (::send(fd, request.data(), request.size(), MSG_NOSIGNAL) ==
        static_cast<ssize_t>(request.size())) {
      bool ran = false;
      char buffer[4096];
      for (;;) {
        const ssize_t got = ::recv(fd, buffer, sizeof buffer, 0);
        if (got <= 0) break;
        raw.append(buffer, static_cast<std::size_t>(got));
        if (!ran && raw.size() >= after_bytes) {
          between();
          ran = true;
        }
      }
    }
  }
  ::close(fd);
  return raw;
}

std::string header_of(const HttpResult& reply, const std::string& name) {
  const auto it = reply.headers.find(name);
  return it == reply.headers.end() ? std::string("<absent>") : it->second;
}

}  // namespace

// An older session is read from its file a block at a time, not loaded whole: the reply is its
// file's rows under the chip line, and the daemon's peak memory grows by far less than the file
// (before, 300,000 samples grew it by the file's text and the samples both, ~24 MB).
TEST(OlderSessionSamples, AreServedAsTheirFileHoldsThemInBoundedMemory) {
  TempDir state("magcal-older-samples");
  const auto file = write_two_sessions(state.path(), 300'000);
  const std::string text = read_text(file);
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, state.path(), magcal::faults::rss_measuring_env());
  const std::size_t before_kb = peak_rss_kb(daemon->pid());
  const auto reply = daemon->get("/sessions/20261201-120000-1/samples");
  ASSERT_EQ(reply.status, 200) << reply.body.substr(0, 300);
  EXPECT_TRUE(reply.body == "# chip: hmc5883l\n" + text) << "the file's rows, byte for byte";
  EXPECT_EQ(header_of(reply, "X-Magcal-Samples-Next"), "300000");
  EXPECT_EQ(header_of(reply, "X-Magcal-Session"), "20261201-120000-1");
  const std::size_t grown_kb = peak_rss_kb(daemon->pid()) - before_kb;
  // ASan's own records of each block weigh on RSS too (kUnderAsan): a looser bound there, still
  // well under the file that a whole read would add.
  const std::size_t bound_kb = text.size() / 1024 / (magcal::faults::kUnderAsan ? 2 : 4);
  EXPECT_LT(grown_kb, bound_kb) << "peak RSS grew by " << grown_kb << " kB for a "
                                << text.size() / 1024 << " kB file";

  // One row edited into garbage: refused before the first byte, as a cut file is.
  const std::size_t row = text.find('\n', text.size() / 2) + 1;
  write_text(file, text.substr(0, row) + "edited\n" + text.substr(text.find('\n', row) + 1));
  const auto edited = daemon->get("/sessions/20261201-120000-1/samples");
  EXPECT_EQ(edited.status, 409) << edited.body.substr(0, 300);
  EXPECT_EQ(edited.json()["error"]["code"], "SAMPLES_UNAVAILABLE");
  EXPECT_NE(edited.body.find(" holds 299999 of the 300000 samples the session recorded "
                             "(1 malformed lines)"),
            std::string::npos)
      << edited.body;
}

// POST /verify reads an older session with room reserved for session.json's count. A count
// edited to 1e12 over a 600-row file is refused as any short file is, naming both counts, and
// reserves no more than the file's bytes can hold: the daemon's peak of address space (VmPeak,
// which counts an allocation never touched, as RSS does not) grows far less than the 24 TB
// that 1e12 samples would take.
TEST(OlderSessionSamples, ASessionJsonClaimingTrillionsOfSamplesIsRefusedWithoutAllocatingThem) {
  TempDir state("magcal-older-samples-claim");
  const auto file = write_session(state.path(), "20261201-120000-1", 600);
  write_session(state.path(), "20261201-140000-2", 600);
  const auto session_json = file.parent_path() / "session.json";
  std::string saved = read_text(session_json);
  const std::string count = R"("samples": 600,)";
  ASSERT_NE(saved.find(count), std::string::npos) << saved;
  saved.replace(saved.find(count), count.size(), R"("samples": 1000000000000,)");
  write_text(session_json, saved);
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, state.path());
  ASSERT_EQ(daemon->post("/fit").status, 200) << "the newest session's fit, to verify with";
  // Its growth, not its value: under ASan the shadow memory alone maps ~20 TB at start.
  const std::size_t peak_before_kb = status_kb(daemon->pid(), "VmPeak:");
  ASSERT_GT(peak_before_kb, 0u);
  const auto verified =
      daemon->post("/verify", R"({"calibration": "latest", "session": "20261201-120000-1"})");
  EXPECT_EQ(verified.status, 409) << verified.body;
  EXPECT_EQ(verified.json()["error"]["code"], "SAMPLES_UNAVAILABLE") << verified.body;
  EXPECT_NE(verified.body.find(file.string() +
                               " holds 600 of the 1000000000000 samples the session recorded"),
            std::string::npos)
      << verified.body;
  const std::size_t grown_kb = status_kb(daemon->pid(), "VmPeak:") - peak_before_kb;
  EXPECT_LT(grown_kb, std::size_t{16} << 20) << "VmPeak grew by " << grown_kb << " kB";  // 16 GiB
  EXPECT_EQ(daemon->get("/health").status, 200);
}

// A file with a malformed line among all of the session's rows is served (the check counted
// them all), but not as its bytes: its rows are parsed again as they are sent, the bad line
// left out, and the reply is the rows of the file without it.
TEST(OlderSessionSamples, AFileWithAMalformedLineBesideAllItsRowsIsSentWithoutThatLine) {
  TempDir state("magcal-older-samples-malformed");
  const auto file = write_two_sessions(state.path(), 20'000);
  const std::string text = read_text(file);
  const std::size_t row = text.find('\n', text.size() / 2) + 1;
  write_text(file, text.substr(0, row) + "not,a,sample\n" + text.substr(row));
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, state.path());
  const auto reply = daemon->get("/sessions/20261201-120000-1/samples");
  ASSERT_EQ(reply.status, 200) << reply.body.substr(0, 300);
  EXPECT_TRUE(reply.body == "# chip: hmc5883l\n" + text) << "the rows without the malformed line";
  EXPECT_EQ(header_of(reply, "X-Magcal-Samples-Next"), "20000");
}

// The file is read again while the reply is sent: cut meanwhile, the reply ends without its
// final chunk (the client sees a transfer cut short), never as a shorter CSV that looks whole.
TEST(OlderSessionSamples, AFileCutWhileItIsSentEndsTheReplyWithoutItsFinalChunk) {
  TempDir state("magcal-older-samples-cut");
  const auto file = write_two_sessions(state.path(), 300'000);
  const std::string text = read_text(file);
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, state.path());
  // ~17 MB: more than the daemon's socket buffers can hold ahead of a client that waits.
  const std::string raw = raw_get(daemon->port(), "/sessions/20261201-120000-1/samples", 65536,
                                  [&] { std::filesystem::resize_file(file, text.size() / 8); });
  const ChunkedReply reply = decode_chunked(raw);
  EXPECT_NE(reply.head.find("HTTP/1.1 200"), std::string::npos) << reply.head;
  EXPECT_NE(reply.head.find("X-Magcal-Samples-Next: 300000"), std::string::npos) << reply.head;
  EXPECT_FALSE(reply.complete) << "a cut file must not end the reply as if whole";
  const std::string whole = "# chip: hmc5883l\n" + text;
  EXPECT_LT(reply.body.size(), whole.size());
  EXPECT_TRUE(whole.starts_with(reply.body)) << "what came is the file's beginning";
  EXPECT_TRUE(wait_until(
      [&] {
        return daemon->log_text().find("GET /sessions/20261201-120000-1/samples cut short") !=
               std::string::npos;
      },
      10s))
      << daemon->log_text();
  // Served whole again once the file holds the samples again.
  write_text(file, text);
  EXPECT_TRUE(daemon->get("/sessions/20261201-120000-1/samples").body == whole);
}

// The newest session is sent from memory; when the next session starts mid-reply, memory holds
// the new one's rows, and the reply goes on from the stopped session's samples.csv to its end.
// (Before, the reply was cut there with nothing logged.)
TEST(NewestSessionSamples, GoOnFromItsFileWhenTheNextSessionStartsMidReply) {
  TempDir state("magcal-newest-samples");
  write_session(state.path(), "20261201-120000-1", 10);
  const auto file = write_session(state.path(), "20261201-140000-2", 300'000);
  const std::string text = read_text(file);
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, state.path());
  int started = 0;
  // ~17 MB: more than the daemon's socket buffers can hold ahead of a client that waits.
  const std::string raw = raw_get(daemon->port(), "/sessions/20261201-140000-2/samples", 65536,
                                  [&] { started = daemon->post("/start").status; });
  EXPECT_EQ(started, 201);
  const ChunkedReply reply = decode_chunked(raw);
  EXPECT_NE(reply.head.find("HTTP/1.1 200"), std::string::npos) << reply.head;
  EXPECT_NE(reply.head.find("X-Magcal-Samples-Next: 300000"), std::string::npos) << reply.head;
  EXPECT_TRUE(reply.complete) << "cut after " << reply.body.size() << " bytes\n"
                              << daemon->log_text();
  EXPECT_TRUE(reply.body == "# chip: hmc5883l\n" + text)
      << "the file's rows, byte for byte: " << reply.body.size() << " bytes for "
      << text.size() + 17;
  // It did go on from the file, not from memory that happened to be there still.
  EXPECT_NE(daemon->log_text().find("is no longer the newest; its samples from "),
            std::string::npos)
      << daemon->log_text();
}

// If its samples.csv does not hold the rows still to send (cut here; a full disk can keep them
// pending), the reply is cut (no final chunk) and the log says why, never a shorter CSV.
TEST(NewestSessionSamples, AreCutAndLoggedWhenItsFileLacksTheRestAtTheNextStart) {
  TempDir state("magcal-newest-samples-cut");
  write_session(state.path(), "20261201-120000-1", 10);
  const auto file = write_session(state.path(), "20261201-140000-2", 300'000);
  const std::string text = read_text(file);
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, state.path());
  const std::string raw =
      raw_get(daemon->port(), "/sessions/20261201-140000-2/samples", 65536, [&] {
        std::filesystem::resize_file(file, text.size() / 2);
        EXPECT_EQ(daemon->post("/start").status, 201);
      });
  const ChunkedReply reply = decode_chunked(raw);
  EXPECT_NE(reply.head.find("HTTP/1.1 200"), std::string::npos) << reply.head;
  EXPECT_FALSE(reply.complete) << "a reply lacking rows must not end as if whole";
  EXPECT_TRUE(("# chip: hmc5883l\n" + text).starts_with(reply.body));
  EXPECT_TRUE(wait_until(
      [&] {
        return daemon->log_text().find("GET /sessions/20261201-140000-2/samples cut short with ") !=
               std::string::npos;
      },
      10s))
      << daemon->log_text();
  EXPECT_NE(daemon->log_text().find("is no longer the newest and "), std::string::npos)
      << daemon->log_text();
}

// A file rewritten in place to the same length while it is sent: every row still parses and
// the count holds, so only the file's times tell. The reply ends without its final chunk, logged,
// rather than as a whole CSV of rows from two files. (Before, it ended whole, mixed.)
TEST(OlderSessionSamples, AFileRewrittenInPlaceAtTheSameLengthEndsTheReplyCut) {
  TempDir state("magcal-older-samples-rewritten");
  const auto file = write_two_sessions(state.path(), 300'000);
  const std::string text = read_text(file);
  std::string edited = text;
  std::replace(edited.begin(), edited.end(), '1', '2');
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, state.path());
  const std::string raw =
      raw_get(daemon->port(), "/sessions/20261201-120000-1/samples", 65536, [&] {
        std::fstream out(file, std::ios::in | std::ios::out | std::ios::binary);  // no truncation
        out.write(edited.data(), static_cast<std::streamsize>(edited.size()));
      });
  ASSERT_EQ(std::filesystem::file_size(file), text.size());
  const ChunkedReply reply = decode_chunked(raw);
  EXPECT_NE(reply.head.find("HTTP/1.1 200"), std::string::npos) << reply.head;
  EXPECT_FALSE(reply.complete) << "rows of two files must not end as one whole CSV";
  EXPECT_TRUE(wait_until(
      [&] {
        return daemon->log_text().find(
                   "GET /sessions/20261201-120000-1/samples cut short at its "
                   "end: " +
                   file.string() + " changed while it was sent") != std::string::npos;
      },
      10s))
      << daemon->log_text();
  // The file as it is now is served whole (its rows reformatted, so compared by their count).
  const auto again = daemon->get("/sessions/20261201-120000-1/samples");
  EXPECT_EQ(again.status, 200);
  EXPECT_EQ(std::count(again.body.begin(), again.body.end(), '\n'), 300'002);
  EXPECT_NE(again.body, "# chip: hmc5883l\n" + text);
}

// curl --limit-rate reads in bursts: curl 7.88 takes up to 100 buffers at once, then sleeps until
// its average is back at the rate, 4 to 10 s at 1 MB/s with nothing taken. Such a client gets the
// whole file, byte for byte. (Before, the 5 s bound reset it after 12 to 18 MB; so 55 MB here,
// about 50 s.)
TEST(OlderSessionSamples, ARateLimitedCurlGetsTheWholeFile) {
  TempDir state("magcal-older-samples-curl");
  const auto file = write_two_sessions(state.path(), 1'000'000);
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, state.path());
  TempDir scratch("magcal-older-samples-curl-out");
  const auto out = scratch.path() / "samples.csv";
  const std::string url =
      "http://127.0.0.1:" + std::to_string(daemon->port()) + "/sessions/20261201-120000-1/samples";
  const auto begun = std::chrono::steady_clock::now();
  const RunResult curl = run(
      {"/usr/bin/curl", "-sS", "--fail-with-body", "--limit-rate", "1M", "-o", out.string(), url},
      scratch.path(), 120s);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - begun).count();
  EXPECT_EQ(curl.exit_code, 0) << curl.err << daemon->log_text();
  const std::string got = read_text(out);
  EXPECT_TRUE(got == "# chip: hmc5883l\n" + read_text(file))
      << "the file's rows, byte for byte: " << got.size() << " bytes came";
  EXPECT_EQ(daemon->log_text().find("reset after"), std::string::npos) << daemon->log_text();
  std::printf("[ measured ] curl --limit-rate 1M took %zu bytes in %.1f s\n", got.size(), seconds);
}

// A client that takes nothing is still reset once the stall bound passes, and logged.
TEST(OlderSessionSamples, AClientThatTakesNothingIsResetAfterTheStallBound) {
  TempDir state("magcal-older-samples-dead");
  write_two_sessions(state.path(), 300'000);
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {"--download-stall-timeout", "1"}, state.path());
  // Takes the first 64 KiB and then nothing: raw_get reads on only once the daemon lets go.
  const std::string raw =
      raw_get(daemon->port(), "/sessions/20261201-120000-1/samples", 65536, [&] {
        EXPECT_TRUE(wait_until(
            [&] {
              return daemon->log_text().find("the client took none of it for 1000 ms") !=
                     std::string::npos;
            },
            30s))
            << daemon->log_text();
      });
  EXPECT_FALSE(decode_chunked(raw).complete) << "a reset reply must not end as if whole";
  EXPECT_NE(
      daemon->log_text().find("reply to GET /sessions/20261201-120000-1/samples reset after "),
      std::string::npos)
      << daemon->log_text();
}
