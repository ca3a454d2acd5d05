// GET /samples?from=N on the real daemon over a real pty and real HTTP: only rows N… of the
// session, the session's id and the next index in reply headers, bad indices refused with 400.
// GET /sessions/{id}/samples: an older session's samples from its file, and what a missing or
// cut file answers there and to POST /verify.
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
#include "sim_bridge.hpp"
#include "text_files.hpp"

using namespace std::chrono_literals;
using namespace magcal::testing;  // the harness of tests/support
using nlohmann::json;

namespace {

// The CSV's lines after its chip line and header.
std::vector<std::string> rows(const std::string& csv) {
  std::vector<std::string> out;
  std::size_t pos = csv.find('\n', csv.starts_with("# chip: ") ? csv.find('\n') + 1 : 0);
  while (pos != std::string::npos && pos + 1 < csv.size()) {
    const std::size_t end = csv.find('\n', pos + 1);
    out.push_back(csv.substr(pos + 1, end - pos - 1));
    pos = end;
  }
  return out;
}

// Peak resident memory of a process in kB (VmHWM of /proc/PID/status), 0 if unread.
std::size_t peak_rss_kb(pid_t pid) {
  std::ifstream status("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(status, line))
    if (line.starts_with("VmHWM:")) return std::stoul(line.substr(6));
  return 0;
}

// A state dir with two stopped sessions as magcald writes them: an older one of `count` samples
// (rows in the shortest round-trip form, as magcald formats them) and a newer one of 10.
// Returns the older one's samples.csv.
std::filesystem::path write_two_sessions(const std::filesystem::path& state, int count) {
  const auto write_session = [&](const std::string& id, int samples) {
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
  };
  const auto older = write_session("20261201-120000-1", count);
  write_session("20261201-140000-2", 10);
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

class SamplesFrom : public ::testing::Test {
 protected:
  void SetUp() override { daemon = daemon_on(pty.slave_path()); }

  // Starts a session and waits until it holds `frames` samples; returns its id.
  std::string collect(int frames) {
    const auto started = daemon->post("/start");
    EXPECT_EQ(started.status, 201) << started.body;
    bridge.send(pty, frames);
    EXPECT_TRUE(wait_until(
        [&] { return session_samples(*daemon) == static_cast<std::uint64_t>(frames); }, 20s))
        << daemon->log_text();
    return started.json()["id"].get<std::string>();
  }

  PtyPair pty;
  Bridge bridge;
  std::unique_ptr<DaemonProcess> daemon;
};

}  // namespace

TEST_F(SamplesFrom, OnlyRowsFromTheIndexOnWithTheSessionAndTheNextIndex) {
  const std::string id = collect(300);
  ASSERT_EQ(daemon->post("/stop").status, 200);
  const auto all = daemon->get("/samples");
  ASSERT_EQ(all.status, 200);
  EXPECT_EQ(header_of(all, "X-Magcal-Session"), id);
  EXPECT_EQ(header_of(all, "X-Magcal-Samples-Next"), "300");
  const auto all_rows = rows(all.body);
  ASSERT_EQ(all_rows.size(), 300u);
  // The chip's comment line, then the header naming the unit.
  EXPECT_EQ(all.body.rfind("# chip: hmc5883l\nx_uT,y_uT,z_uT\n", 0), 0u);

  const auto later = daemon->get("/samples?from=100");
  ASSERT_EQ(later.status, 200);
  EXPECT_EQ(later.body.rfind("# chip: hmc5883l\nx_uT,y_uT,z_uT\n", 0), 0u) << "the same header";
  EXPECT_EQ(rows(later.body), std::vector<std::string>(all_rows.begin() + 100, all_rows.end()));
  EXPECT_EQ(header_of(later, "X-Magcal-Samples-Next"), "300");
  EXPECT_EQ(header_of(later, "X-Magcal-Session"), id);

  EXPECT_EQ(daemon->get("/samples?from=0").body, all.body);
  const auto last = daemon->get("/samples?from=299");
  EXPECT_EQ(rows(last.body), std::vector<std::string>{all_rows.back()});
  // At or beyond the end: the chip line and the header only.
  for (const std::string from : {"300", "301", "1000000", "999999999999999999"}) {
    SCOPED_TRACE(from);
    const auto none = daemon->get("/samples?from=" + from);
    EXPECT_EQ(none.status, 200);
    EXPECT_EQ(none.body, "# chip: hmc5883l\nx_uT,y_uT,z_uT\n");
    EXPECT_EQ(header_of(none, "X-Magcal-Samples-Next"), "300");
  }
}

TEST_F(SamplesFrom, ANonIntegerOrNegativeIndexIs400WithTheErrorEnvelope) {
  collect(20);
  for (const std::string query :
       {"from=-1", "from=abc", "from=1.5", "from=", "from=+3", "from=%201", "from=0x10", "from=1e3",
        "from=1&from=2", "from=1000000000000000000000"}) {
    SCOPED_TRACE(query);
    const auto reply = daemon->get("/samples?" + query);
    EXPECT_EQ(reply.status, 400) << reply.body;
    const json body = reply.json();
    ASSERT_TRUE(body.is_object()) << reply.body;
    EXPECT_EQ(body["error"]["code"], "BAD_REQUEST");
    EXPECT_NE(body["error"]["message"].get<std::string>().find("from"), std::string::npos);
  }
}

TEST_F(SamplesFrom, PollingFromTheNextIndexAddsUpToTheWholeCollectingSession) {
  collect(50);  // a first, stopped session: the next one's rows must not mix with it
  ASSERT_EQ(daemon->post("/stop").status, 200);
  const std::string id = collect(120);
  const auto first = daemon->get("/samples");
  ASSERT_EQ(first.status, 200);
  EXPECT_EQ(header_of(first, "X-Magcal-Session"), id);
  ASSERT_EQ(header_of(first, "X-Magcal-Samples-Next"), "120");
  bridge.send(pty, 80);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 200; }, 20s));
  const auto second = daemon->get("/samples?from=120");
  EXPECT_EQ(header_of(second, "X-Magcal-Session"), id);
  EXPECT_EQ(header_of(second, "X-Magcal-Samples-Next"), "200");
  EXPECT_EQ(rows(second.body).size(), 80u);
  std::vector<std::string> polled = rows(first.body);
  const auto added = rows(second.body);
  polled.insert(polled.end(), added.begin(), added.end());
  EXPECT_EQ(polled, rows(daemon->get("/samples").body));
}

TEST_F(SamplesFrom, AnOlderSessionsSamplesAreServedAsSamplesServedThemWhenItWasCurrent) {
  const std::string old_id = collect(300);
  ASSERT_EQ(daemon->post("/stop").status, 200);
  const auto when_current = daemon->get("/samples");
  ASSERT_EQ(when_current.status, 200);
  EXPECT_EQ(daemon->get("/sessions/" + old_id + "/samples").body, when_current.body);
  const std::string new_id = collect(120);

  const auto old = daemon->get("/sessions/" + old_id + "/samples");
  ASSERT_EQ(old.status, 200) << old.body;
  EXPECT_EQ(old.body, when_current.body) << "the same chip line, header and rows, from its file";
  EXPECT_EQ(header_of(old, "X-Magcal-Session"), old_id);
  EXPECT_EQ(header_of(old, "X-Magcal-Samples-Next"), "300");
  EXPECT_EQ(rows(old.body).size(), 300u);
  // The collecting session's, from memory.
  const auto current = daemon->get("/sessions/" + new_id + "/samples");
  EXPECT_EQ(current.body, daemon->get("/samples").body);

  const auto unknown = daemon->get("/sessions/20200101-000000-9/samples");
  EXPECT_EQ(unknown.status, 404);
  EXPECT_EQ(unknown.json()["error"]["code"], "NO_SUCH_SESSION");
  const auto with_query = daemon->get("/sessions/" + old_id + "/samples?from=3");
  EXPECT_EQ(with_query.status, 400) << "it takes no parameters: " << with_query.body;
}

TEST_F(SamplesFrom, AMissingOrCutSamplesFileIsSamplesUnavailableNamingTheFile) {
  const std::string old_id = collect(300);
  ASSERT_EQ(daemon->post("/stop").status, 200);
  ASSERT_EQ(daemon->post("/fit").status, 200);
  collect(50);
  ASSERT_EQ(daemon->post("/stop").status, 200);
  const std::filesystem::path file = daemon->state_dir() / "sessions" / old_id / "samples.csv";
  const std::string verify = R"({"calibration": "latest", "session": ")" + old_id + R"("})";
  ASSERT_EQ(daemon->post("/verify", verify).status, 200);

  const auto expect_unavailable = [&](const std::string& why) {
    for (const auto& reply :
         {daemon->post("/verify", verify), daemon->get("/sessions/" + old_id + "/samples")}) {
      EXPECT_EQ(reply.status, 409) << reply.body;
      const json body = reply.json();
      ASSERT_TRUE(body.is_object()) << reply.body;
      EXPECT_EQ(body["error"]["code"], "SAMPLES_UNAVAILABLE");
      const std::string message = body["error"]["message"].get<std::string>();
      EXPECT_NE(message.find(file.string() + why), std::string::npos) << message;
    }
  };

  // Cut to its header and 100 rows: part of a session would pass for the whole.
  const std::string text = read_text(file);
  std::size_t end = 0;
  for (int line = 0; line < 101; ++line) end = text.find('\n', end) + 1;
  write_text(file, text.substr(0, end));
  expect_unavailable(" holds 100 of the 300 samples the session recorded");

  std::filesystem::remove(file);
  expect_unavailable(" is missing");
}

// An older session is read from its file a block at a time, not loaded whole: the reply is its
// file's rows under the chip line, and the daemon's peak memory grows by far less than the file
// (before, 300,000 samples grew it by the file's text and the samples both, ~24 MB).
TEST(OlderSessionSamples, AreServedAsTheirFileHoldsThemInBoundedMemory) {
  TempDir state("magcal-older-samples");
  const auto file = write_two_sessions(state.path(), 300'000);
  const std::string text = read_text(file);
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, state.path());
  const std::size_t before_kb = peak_rss_kb(daemon->pid());
  const auto reply = daemon->get("/sessions/20261201-120000-1/samples");
  ASSERT_EQ(reply.status, 200) << reply.body.substr(0, 300);
  EXPECT_TRUE(reply.body == "# chip: hmc5883l\n" + text) << "the file's rows, byte for byte";
  EXPECT_EQ(header_of(reply, "X-Magcal-Samples-Next"), "300000");
  EXPECT_EQ(header_of(reply, "X-Magcal-Session"), "20261201-120000-1");
  const std::size_t grown_kb = peak_rss_kb(daemon->pid()) - before_kb;
  EXPECT_LT(grown_kb, text.size() / 1024 / 4)
      << "peak RSS grew by " << grown_kb << " kB for a " << text.size() / 1024 << " kB file";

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
