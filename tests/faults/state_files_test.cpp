// The state dir's files changed between two runs of the real daemon — a samples file cut,
// emptied, replaced by a folder or a symlink, a result.json emptied, a session.json emptied or
// replaced by a folder — and what the restarted daemon serves: nothing lost, nothing invented,
// and the same answer from every route.
#include "fault_support.hpp"

namespace magcal::faults {
namespace {

constexpr int kOlderSamples = 100;
constexpr int kNewestSamples = 60;

// A state dir with two stopped, fitted, labelled sessions, and the daemon that wrote it gone.
class StateFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    auto daemon = daemon_on(pty_.slave_path(), {}, state());
    older_ = daemon->post("/start", R"({"label": "older"})").json()["id"];
    bridge_.send(pty_, kOlderSamples);
    ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == kOlderSamples; }, 10s));
    ASSERT_EQ(daemon->post("/stop").status, 200);
    ASSERT_EQ(daemon->post("/fit").status, 200);
    newest_ = daemon->post("/start", R"({"label": "newest"})").json()["id"];
    bridge_.send(pty_, kNewestSamples);
    ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == kNewestSamples; }, 10s));
    ASSERT_EQ(daemon->post("/stop").status, 200);
    ASSERT_EQ(daemon->post("/fit").status, 200);
    expect_clean_exit(*daemon);
  }

  fs::path state() const { return dir_.path() / "state"; }
  fs::path file(const std::string& id, const char* name) const {
    return state() / "sessions" / id / name;
  }
  std::unique_ptr<DaemonProcess> restart() { return daemon_on(pty_.slave_path(), {}, state()); }

  TempDir dir_{"magcal-state-files"};
  PtyPair pty_;
  Bridge bridge_{61};
  std::string older_, newest_;
};

bool contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

bool any_set_aside(const fs::path& original) {
  for (const auto& entry : fs::directory_iterator(original.parent_path()))
    if (entry.path().filename().string().rfind(original.filename().string() + ".corrupt-", 0) == 0)
      return true;
  return false;
}

TEST_F(StateFiles, TheNewestSessionsSamplesFileCutEmptiedOrSwappedIsRefusedNamingBothCounts) {
  struct Case {
    const char* name;
    void (*damage)(const fs::path& samples, const fs::path& older_samples);
    int holds;  // samples the damaged file holds
  };
  const Case cases[] = {
      {"cut to 20 samples",
       [](const fs::path& samples, const fs::path&) {
         const std::string text = read_text(samples);
         std::size_t end = 0;
         for (int line = 0; line < 21; ++line) end = text.find('\n', end) + 1;  // header + 20
         write_text(samples, text.substr(0, end));
       },
       20},
      {"emptied", [](const fs::path& samples, const fs::path&) { write_text(samples, ""); }, 0},
      {"a folder",
       [](const fs::path& samples, const fs::path&) {
         fs::remove(samples);
         fs::create_directory(samples);
       },
       0},
      {"a symlink to the older session's file",
       [](const fs::path& samples, const fs::path& older_samples) {
         fs::remove(samples);
         fs::create_symlink(older_samples, samples);
       },
       0},
  };
  const fs::path samples = file(newest_, "samples.csv");
  const std::string whole = read_text(samples);
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    std::error_code ignored;
    // The previous case's file set aside too: each case's is then its own.
    for (const auto& entry : fs::directory_iterator(samples.parent_path()))
      if (entry.path().filename().string().rfind("samples.csv.corrupt-", 0) == 0)
        fs::remove_all(entry.path(), ignored);
    fs::remove_all(samples, ignored);
    write_text(samples, whole);
    c.damage(samples, file(older_, "samples.csv"));
    auto daemon = restart();
    const json status = daemon->status();
    // The recorded count stands; /status says which file falls short.
    EXPECT_EQ(status["session"]["samples"], kNewestSamples) << status.dump();
    const std::string counts = "holds " + std::to_string(c.holds) + " of the " +
                               std::to_string(kNewestSamples) + " samples the session recorded";
    ASSERT_EQ(status["storage"]["incomplete"].size(), 1u) << status["storage"].dump();
    const std::string listed = status["storage"]["incomplete"][0];
    EXPECT_TRUE(contains(listed, samples.string()) && contains(listed, counts)) << listed;
    // Every route that would use its samples refuses them the same way, as an older session's.
    for (const auto& [method, path, body] :
         {std::tuple<std::string, std::string, std::string>{"GET", "/samples", ""},
          {"GET", "/sessions/" + newest_ + "/samples", ""},
          {"POST", "/fit", "{}"},
          {"POST", "/verify", R"({"calibration": "latest"})"},
          {"POST", "/verify", R"({"calibration": "latest", "session": ")" + newest_ + "\"}"}}) {
      SCOPED_TRACE(method + " " + path + " " + body);
      const auto reply = method == "GET" ? daemon->get(path) : daemon->post(path, body);
      EXPECT_EQ(reply.status, 409) << reply.body;
      const json error = json::parse(reply.body, nullptr, false)["error"];
      EXPECT_EQ(error["code"], "SAMPLES_UNAVAILABLE") << reply.body;
      EXPECT_TRUE(contains(error.value("message", ""), std::to_string(kNewestSamples)))
          << reply.body;
    }
    // Nothing was stored from the few samples: the fit on record is the one made of all 60.
    EXPECT_EQ(daemon->get("/sessions/" + newest_ + "/result").json()["samples"]["total"],
              kNewestSamples);
    expect_clean_exit(*daemon);
    if (std::string(c.name).rfind("a ", 0) == 0) {
      EXPECT_TRUE(any_set_aside(samples));
    }
  }
}

TEST_F(StateFiles, ASymlinkAtAnOlderSessionsSamplesFileIsRefusedNotFollowed) {
  const fs::path outside = dir_.path() / "outside.csv";
  write_text(outside, "x_counts,y_counts,z_counts\n" + std::string("1,2,3\n") + "4,5,6\n");
  const fs::path samples = file(older_, "samples.csv");
  fs::remove(samples);
  fs::create_symlink(outside, samples);
  auto daemon = restart();
  const auto reply = daemon->get("/sessions/" + older_ + "/samples");
  EXPECT_EQ(reply.status, 409) << reply.body;
  EXPECT_TRUE(contains(reply.body, "refusing to follow the symlink " + samples.string()))
      << reply.body;
  EXPECT_FALSE(contains(reply.body, "4,5,6")) << reply.body;
  const auto verify =
      daemon->post("/verify", R"({"calibration": "latest", "session": ")" + older_ + "\"}");
  EXPECT_EQ(verify.status, 409) << verify.body;
  expect_clean_exit(*daemon);
}

TEST_F(StateFiles, AnEmptiedResultJsonIsRestoredFromLatestResultSoEveryRouteAgrees) {
  const json latest_before = json::parse(read_text(state() / "latest_result.json"));
  const std::uint64_t seq = latest_before["result_seq"];
  ASSERT_EQ(latest_before["session_id"], newest_);
  write_text(file(newest_, "result.json"), "");
  auto daemon = restart();
  EXPECT_EQ(daemon->status()["latest_result"]["result_seq"], seq);
  const auto result = daemon->get("/result");
  ASSERT_EQ(result.status, 200) << result.body;
  EXPECT_EQ(result.json()["session_id"], newest_);
  EXPECT_EQ(daemon->get("/sessions/" + newest_ + "/result").status, 200);
  bool listed = false;
  const json results = daemon->get("/results").json();
  for (const auto& entry : results["results"])
    listed |= entry["kind"] == "fit" && entry["result_seq"] == seq;
  EXPECT_TRUE(listed) << results.dump().substr(0, 600);
  EXPECT_EQ(daemon->get("/sessions/" + newest_).json()["has_result"], true);
  // Written back whole, so the next start needs no copy.
  ASSERT_TRUE(wait_until(
      [&] {
        const json stored = json::parse(read_text(file(newest_, "result.json")), nullptr, false);
        return stored.is_object() && stored["result_seq"] == seq;
      },
      10s));
  EXPECT_TRUE(any_set_aside(file(newest_, "result.json")));
  expect_clean_exit(*daemon);
}

TEST_F(StateFiles, AnEmptiedSessionJsonIsRebuiltFromWhatItsOtherFilesSayOnly) {
  const json before = json::parse(read_text(file(older_, "session.json")));
  write_text(file(older_, "session.json"), "");
  auto daemon = restart();
  const json s = daemon->get("/sessions/" + older_).json();
  EXPECT_EQ(s["samples"], kOlderSamples) << s.dump();
  EXPECT_EQ(s["state"], "stopped");
  EXPECT_EQ(s["stop_reason"], nullptr) << "nothing says how it stopped";
  EXPECT_EQ(s["units"], "counts") << "the samples header names it";
  EXPECT_EQ(s["label"], "older") << "its result.json names it";
  EXPECT_EQ(s["chip"], before["chip"]);
  EXPECT_EQ(s["bridge"], before["bridge"]);
  EXPECT_EQ(s["max_samples"], nullptr);
  EXPECT_EQ(s["has_result"], true);
  EXPECT_EQ(s["coverage"]["source"], "result");
  EXPECT_FALSE(contains(daemon->log_text(), "was collecting")) << daemon->log_text();
  const auto samples = daemon->get("/sessions/" + older_ + "/samples");
  ASSERT_EQ(samples.status, 200) << samples.body;
  EXPECT_TRUE(contains(samples.body, "x_counts,y_counts,z_counts\n"))
      << samples.body.substr(0, 200);
  expect_clean_exit(*daemon);
}

TEST_F(StateFiles, AFolderAtSessionJsonIsSetAsideAndStorageStaysOk) {
  const fs::path session_file = file(newest_, "session.json");
  fs::remove(session_file);
  fs::create_directory(session_file);
  auto daemon = restart();
  const json storage = daemon->status()["storage"];
  EXPECT_TRUE(any_set_aside(session_file));
  bool listed = false;
  for (const auto& entry : storage["set_aside"])
    listed |= contains(entry.get<std::string>(), session_file.string() + ".corrupt-");
  EXPECT_TRUE(listed) << storage.dump();
  EXPECT_EQ(daemon->get("/sessions/" + newest_).json()["samples"], kNewestSamples);
  ASSERT_TRUE(wait_until([&] { return connected(*daemon); }, 10s));
  ASSERT_EQ(daemon->post("/start").status, 201);
  bridge_.send(pty_, 20);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 20; }, 10s));
  ASSERT_EQ(daemon->post("/stop").status, 200);
  EXPECT_EQ(daemon->status()["storage"]["ok"], true) << daemon->status()["storage"].dump();
  expect_clean_exit(*daemon);
}

}  // namespace
}  // namespace magcal::faults
