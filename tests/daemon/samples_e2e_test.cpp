// GET /samples?from=N on the real daemon over a real pty and real HTTP: only rows N… of the
// session, the session's id and the next index in reply headers, bad indices refused with 400.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "daemon_harness.hpp"
#include "daemon_on.hpp"
#include "sim_bridge.hpp"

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
