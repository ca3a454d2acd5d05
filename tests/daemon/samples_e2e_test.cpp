// GET /samples?from=N on the real daemon over a real pty and real HTTP: only rows N… of the
// session, the session's id and the next index in reply headers, bad indices refused with 400.
// GET /sessions/{id}/samples: an older session's samples from its file, and what a missing or
// cut file answers there and to POST /verify.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <filesystem>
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
