// The state dir's story across a wall clock stepped back and a session deleted by hand: the
// real daemon, real files, and its wall clock stepped by an LD_PRELOAD shim (clock_shim.c).
#include <cstdio>
#include <ctime>

#include "fault_support.hpp"

namespace magcal::faults {
namespace {

// A daemon whose wall clock is the machine's plus the seconds in `offset_file`.
std::unique_ptr<DaemonProcess> daemon_with_clock(const std::string& device, const fs::path& state,
                                                 const fs::path& offset_file) {
  // ASan wants its runtime first among the preloads; the shim wraps no allocation.
  return daemon_on(device, {}, state,
                   {std::string("LD_PRELOAD=") + MAGCAL_CLOCK_SHIM,
                    "MAGCAL_TEST_CLOCK_OFFSET_FILE=" + offset_file.string(),
                    "ASAN_OPTIONS=verify_asan_link_order=0:detect_leaks=1"});
}

// "2026-12-12T08:30:00Z" as seconds since the epoch (-1 for anything else).
long utc_seconds(const json& text) {
  std::tm parts{};
  if (!text.is_string() ||
      std::sscanf(text.get<std::string>().c_str(), "%4d-%2d-%2dT%2d:%2d:%2dZ", &parts.tm_year,
                  &parts.tm_mon, &parts.tm_mday, &parts.tm_hour, &parts.tm_min, &parts.tm_sec) != 6)
    return -1;
  parts.tm_year -= 1900;
  parts.tm_mon -= 1;
  return static_cast<long>(::timegm(&parts));
}

void set_offset(const fs::path& file, long seconds) {
  write_text(file, std::to_string(seconds) + "\n");
}

// Starts a session, sends `count` samples, stops it; its stopped session object.
json collect(DaemonProcess& daemon, PtyPair& pty, Bridge& bridge, const std::string& label,
             int count) {
  const auto started = daemon.post("/start", json{{"label", label}}.dump());
  EXPECT_EQ(started.status, 201) << started.body;
  bridge.send(pty, count);
  EXPECT_TRUE(wait_until(
      [&] { return session_samples(daemon) == static_cast<std::uint64_t>(count); }, 10s));
  const auto stopped = daemon.post("/stop");
  EXPECT_EQ(stopped.status, 200) << stopped.body;
  return stopped.json();
}

TEST(StateOrder, AClockSteppedBackBetweenTwoSessionsLeavesTheLaterOneNewestAfterARestart) {
  TempDir dir("magcal-clock");
  const fs::path state = dir.path() / "state";
  const fs::path offset = dir.path() / "offset";
  set_offset(offset, 0);
  std::string later_id;
  json later_fit;
  {
    PtyPair pty;
    auto daemon = daemon_with_clock(pty.slave_path(), state, offset);
    Bridge bridge(21);
    collect(*daemon, pty, bridge, "A", 400);
    ASSERT_EQ(daemon->post("/fit").status, 200);
    set_offset(offset, -3600);
    // B starts an hour "before" A; the clock is put right again while it collects.
    ASSERT_EQ(daemon->post("/start", R"({"label": "B"})").status, 201);
    bridge.clear_sent();
    bridge.send(pty, 200);
    ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 200; }, 10s));
    set_offset(offset, 0);
    bridge.send(pty, 200);
    ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 400; }, 10s));
    const json b = daemon->post("/stop").json();
    later_id = b["id"];
    // Measured on the start's timeline: the forward step moves neither the stop nor the span.
    const long started = utc_seconds(b["started_at"]), stopped = utc_seconds(b["stopped_at"]);
    EXPECT_GE(stopped, started) << b.dump();
    EXPECT_LT(stopped - started, 600) << b.dump();
    const auto fitted = daemon->post("/fit", R"({"model": "offset"})");
    ASSERT_EQ(fitted.status, 200) << fitted.body;
    later_fit = fitted.json();
    expect_clean_exit(*daemon);
  }
  set_offset(offset, -3600);
  PtyPair pty;
  auto daemon = daemon_with_clock(pty.slave_path(), state, offset);
  const json status = daemon->status();
  EXPECT_EQ(status["session"]["id"], later_id) << status.dump();
  EXPECT_EQ(status["session"]["label"], "B");
  EXPECT_EQ(status["latest_result"]["session_id"], later_id) << status.dump();
  const json result = daemon->get("/result").json();
  EXPECT_EQ(result["session_id"], later_id) << result.dump();
  EXPECT_EQ(result["calibration"], later_fit["calibration"]) << "B's offset fit, not A's";
  EXPECT_EQ(result["calibration"]["model"], "offset");
  const json sessions = daemon->get("/sessions").json()["sessions"];
  ASSERT_EQ(sessions.size(), 2u) << sessions.dump();
  EXPECT_EQ(sessions[0]["label"], "B") << "newest first";
  EXPECT_EQ(sessions[1]["label"], "A");
  auto samples = daemon->get("/samples");
  EXPECT_EQ(samples.headers["X-Magcal-Session"], later_id);
  expect_clean_exit(*daemon);
}

TEST(StateOrder, AFitOfARemovedSessionIsAnsweredButNeverBringsItsDirectoryBack) {
  TempDir dir("magcal-removed");
  const fs::path state = dir.path() / "state";
  std::string removed_id, kept_id;
  {
    PtyPair pty;
    auto daemon = daemon_on(pty.slave_path(), {}, state);
    Bridge bridge(22);
    kept_id = collect(*daemon, pty, bridge, "kept", 400)["id"];
    ASSERT_EQ(daemon->post("/fit").status, 200);
    bridge.clear_sent();
    removed_id = collect(*daemon, pty, bridge, "removed", 400)["id"];
    const fs::path folder = state / "sessions" / removed_id;
    // Its samples.csv is closed once its last samples are written.
    ASSERT_TRUE(wait_until(
        [&] {
          return json::parse(read_text(folder / "session.json"), nullptr, false)["state"] ==
                 "stopped";
        },
        10s));
    fs::remove_all(folder);
    const auto fitted = daemon->post("/fit");
    ASSERT_EQ(fitted.status, 200) << fitted.body;
    EXPECT_NE(fitted.json().value("not_saved", "").find("was removed"), std::string::npos)
        << fitted.body;
    EXPECT_EQ(daemon->status()["storage"]["removed"], json::array({removed_id}));
    EXPECT_EQ(daemon->get("/result").json()["session_id"], removed_id) << "served from memory";
    const auto verified = daemon->post("/verify", R"({"calibration": "latest"})");
    EXPECT_EQ(verified.status, 200) << verified.body;
    EXPECT_TRUE(verified.json().contains("not_saved")) << verified.body;
    expect_clean_exit(*daemon);
    EXPECT_FALSE(fs::exists(folder)) << "a write made the removed session's directory anew";
  }
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, state);
  const json sessions = daemon->get("/sessions").json()["sessions"];
  ASSERT_EQ(sessions.size(), 1u) << sessions.dump();
  EXPECT_EQ(sessions[0]["id"], kept_id);
  EXPECT_EQ(daemon->get("/result").json()["session_id"], kept_id);
  EXPECT_EQ(daemon->status()["latest_result"]["session_id"], kept_id);
  expect_clean_exit(*daemon);
}

}  // namespace
}  // namespace magcal::faults
