// No damaged state file ever blocks start-up: a state dir with two sessions (the older one
// fitted, the newest one fitted too) is damaged one way per case — truncated, cut, garbage,
// wrong types, NUL bytes, a directory where a file belongs — and the daemon must start, set the
// damaged file aside as "<name>.corrupt-<time>", say so in /status and the log, keep serving
// every session, and go on collecting into the same state dir.
#include <csignal>
#include <random>

#include "fault_support.hpp"

namespace magcal::faults {
namespace {

constexpr int kOlderSamples = 100;
constexpr int kNewestSamples = 60;

struct Ids {
  std::string older, newest;
};

std::string random_bytes(std::size_t size, std::uint32_t seed, bool allow_newline) {
  std::mt19937 random(seed);
  std::string bytes(size, '\0');
  for (auto& byte : bytes) {
    do {
      byte = static_cast<char>(random() & 0xff);
    } while (!allow_newline && byte == '\n');
  }
  return bytes;
}

struct DamageCase {
  const char* name;
  // Damages the state dir; returns the path (relative to the state dir) expected to be set
  // aside, or "" when the damage is tolerated without setting anything aside.
  std::string (*damage)(const fs::path& state, const Ids& ids);
  int newest_samples;  // samples the newest session must have after the restart
  bool older_keeps_result;
  // Its samples.csv then holds fewer than it recorded: its count stays, its samples are refused.
  bool newest_refused;
};

void PrintTo(const DamageCase& damage, std::ostream* out) {
  *out << damage.name;
}

std::string newest_dir(const Ids& ids) {
  return "sessions/" + ids.newest;
}
std::string older_dir(const Ids& ids) {
  return "sessions/" + ids.older;
}

const DamageCase kCases[] = {
    {"SessionJsonEmpty",
     [](const fs::path& state, const Ids& ids) {
       const std::string file = newest_dir(ids) + "/session.json";
       write_text(state / file, "");
       return file;
     },
     kNewestSamples, true, false},
    {"SessionJsonCutInHalf",
     [](const fs::path& state, const Ids& ids) {
       const std::string file = newest_dir(ids) + "/session.json";
       const std::string text = read_text(state / file);
       write_text(state / file, text.substr(0, text.size() / 2));
       return file;
     },
     kNewestSamples, true, false},
    {"SessionJsonGarbage",
     [](const fs::path& state, const Ids& ids) {
       const std::string file = older_dir(ids) + "/session.json";
       write_text(state / file, random_bytes(2000, 1, true));
       return file;
     },
     kNewestSamples, true, false},
    {"SessionJsonWrongTypes",
     [](const fs::path& state, const Ids& ids) {
       // Parses as JSON, names the right session, but every field has the wrong type: loaded
       // with defaults (the samples come from samples.csv), nothing to set aside.
       write_text(state / newest_dir(ids) / "session.json",
                  R"({"id": ")" + ids.newest +
                      R"(", "state": "stopped", "samples": "many", "started_at": 5,
                      "label": ["x"], "coverage": 7, "rate_hz": "fast", "max_samples": -1})");
       return std::string();
     },
     kNewestSamples, true, false},
    {"ResultJsonGarbage",
     [](const fs::path& state, const Ids& ids) {
       const std::string file = older_dir(ids) + "/result.json";
       write_text(state / file, random_bytes(500, 2, true));
       return file;
     },
     kNewestSamples, false, false},
    {"ResultJsonCut",
     [](const fs::path& state, const Ids& ids) {
       const std::string file = older_dir(ids) + "/result.json";
       const std::string text = read_text(state / file);
       write_text(state / file, text.substr(0, text.size() - 10));
       return file;
     },
     kNewestSamples, false, false},
    {"LatestResultEmpty",
     [](const fs::path& state, const Ids&) {
       write_text(state / "latest_result.json", "");
       return std::string("latest_result.json");
     },
     kNewestSamples, true, false},
    {"SamplesGarbageLines",
     [](const fs::path& state, const Ids& ids) {
       // Three malformed lines in the middle: dropped, the good ones kept.
       const std::string file = newest_dir(ids) + "/samples.csv";
       std::string text = read_text(state / file);
       const auto middle = text.find('\n', text.size() / 2) + 1;
       text.insert(middle, "1,2,three\n" + random_bytes(40, 3, false) + "\n,,\n");
       write_text(state / file, text);
       return file;
     },
     kNewestSamples, true, false},
    {"SamplesNulLine",
     [](const fs::path& state, const Ids& ids) {
       // A line overwritten with NUL bytes (what a crash on some file systems leaves): that one
       // sample is lost, so the rest no longer passes for the session.
       const std::string file = newest_dir(ids) + "/samples.csv";
       std::string text = read_text(state / file);
       const auto start = text.find('\n', text.size() / 2) + 1;
       const auto end = text.find('\n', start);
       std::fill(text.begin() + static_cast<long>(start), text.begin() + static_cast<long>(end),
                 '\0');
       write_text(state / file, text);
       return file;
     },
     kNewestSamples, true, true},
    {"SamplesBinaryTail",
     [](const fs::path& state, const Ids& ids) {
       // 4 KiB of binary junk without a line end after the last sample: a torn last line,
       // dropped and counted (torn_lines_dropped), nothing to set aside.
       const std::string file = newest_dir(ids) + "/samples.csv";
       std::ofstream(state / file, std::ios::binary | std::ios::app)
           << random_bytes(4096, 4, false);
       return std::string();
     },
     kNewestSamples, true, false},
    {"SamplesFileIsADirectory",
     [](const fs::path& state, const Ids& ids) {
       // Not a regular file at all (an ifstream opens a directory without complaint): set aside
       // and reported; the session keeps its count, its samples refused as lost.
       const std::string file = newest_dir(ids) + "/samples.csv";
       fs::remove(state / file);
       fs::create_directory(state / file);
       return file;
     },
     kNewestSamples, true, true},
    {"StrayFileNamedLikeASession",
     [](const fs::path& state, const Ids&) {
       write_text(state / "sessions" / "20261212-000000-999", "not a session directory\n");
       fs::create_directory(state / "sessions" / "not-a-session");
       return std::string();
     },
     kNewestSamples, true, false},
};

class CorruptState : public ::testing::TestWithParam<DamageCase> {};

TEST_P(CorruptState, StartsSetsTheFileAsideAndReportsIt) {
  const DamageCase& damage = GetParam();
  TempDir state("magcal-corrupt");
  PtyPair pty;
  Bridge bridge(51);
  Ids ids;
  {  // Two sessions, both fitted, then a clean stop.
    auto daemon = daemon_on(pty.slave_path(), {}, state.path());
    ids.older = daemon->post("/start").json()["id"];
    bridge.send(pty, kOlderSamples);
    ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == kOlderSamples; }, 5s));
    ASSERT_EQ(daemon->post("/stop").status, 200);
    ASSERT_EQ(daemon->post("/fit").status, 200);
    ids.newest = daemon->post("/start").json()["id"];
    bridge.send(pty, kNewestSamples);
    ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == kNewestSamples; }, 5s));
    ASSERT_EQ(daemon->post("/stop").status, 200);
    ASSERT_EQ(daemon->post("/fit").status, 200);
    daemon->send_signal(SIGTERM);
    ASSERT_TRUE(daemon->wait_exit(5s));
  }
  const std::string set_aside = damage.damage(state.path(), ids);

  DaemonConfig config;
  config.args = {"--device", pty.slave_path(), "--format", "binary", "--units", "counts"};
  config.state_dir = state.path();
  DaemonProcess daemon(config);
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << "start-up blocked by " << damage.name << "\n"
                                     << daemon.log_text();
  const json status = daemon.status();
  const json storage = status["storage"];
  std::cout << "[ figures  ] " << damage.name << ": storage " << storage.dump() << "\n";

  if (!set_aside.empty()) {
    // Renamed next to where it was, listed in /status, named in the log.
    const fs::path original = state.path() / set_aside;
    bool renamed = false;
    for (const auto& entry : fs::directory_iterator(original.parent_path()))
      renamed |= entry.path().filename().string().rfind(original.filename().string() + ".corrupt-",
                                                        0) == 0;
    EXPECT_TRUE(renamed) << set_aside << " was not set aside";
    bool listed = false;
    for (const auto& entry : storage["set_aside"])
      listed |= entry.get<std::string>().find(set_aside) != std::string::npos;
    EXPECT_TRUE(listed) << storage.dump();
    EXPECT_NE(daemon.log_text().find("set aside"), std::string::npos) << daemon.log_text();
  } else {
    EXPECT_EQ(storage["set_aside"].size(), 0u) << storage.dump();
  }

  // Every session is still served.
  const json sessions = daemon.get("/sessions").json();
  ASSERT_TRUE(sessions.is_object());
  ASSERT_EQ(sessions["sessions"].size(), 2u) << sessions.dump();
  EXPECT_EQ(sessions["sessions"][0]["id"], ids.newest);
  EXPECT_EQ(sessions["sessions"][1]["id"], ids.older);
  for (const auto& id : {ids.older, ids.newest})
    EXPECT_EQ(daemon.get("/sessions/" + id).status, 200) << id;
  EXPECT_EQ(status["session"]["id"], ids.newest);
  EXPECT_EQ(status["session"]["samples"], damage.newest_samples) << status.dump();
  const auto served = daemon.get("/samples");
  ASSERT_EQ(served.status, damage.newest_refused ? 409 : 200) << served.body;
  const auto kept = damage.newest_refused ? std::vector<Reading>() : parse_samples_csv(served.body);
  if (!damage.newest_refused) {
    EXPECT_EQ(kept.size(), static_cast<std::size_t>(damage.newest_samples));
  }
  // What was kept of the newest session are frames that were sent to it, in order.
  const auto all_sent = bridge.sent();
  const std::vector<Reading> newest_sent(all_sent.begin() + kOlderSamples, all_sent.end());
  std::size_t matched = 0;
  for (const auto& reading : kept) {
    while (matched < newest_sent.size() && !(newest_sent[matched] == reading)) ++matched;
    EXPECT_LT(matched, newest_sent.size()) << "a sample that was never sent";
  }
  EXPECT_EQ(daemon.get("/sessions/" + ids.older + "/result").status,
            damage.older_keeps_result ? 200 : 404);
  EXPECT_EQ(daemon.get("/sessions/" + ids.newest + "/result").status, 200);
  EXPECT_EQ(daemon.get("/result").status, 200);

  // The state dir is still usable: a new session collects and is written.
  ASSERT_TRUE(wait_until([&] { return connected(daemon); }, 5s));
  const auto started = daemon.post("/start");
  ASSERT_EQ(started.status, 201) << started.body;
  bridge.send(pty, 20);
  ASSERT_TRUE(wait_until([&] { return session_samples(daemon) == 20; }, 5s));
  ASSERT_EQ(daemon.post("/stop").status, 200);
  EXPECT_EQ(daemon.status()["storage"]["ok"], true) << daemon.status()["storage"].dump();
  const std::string id = started.json()["id"];
  EXPECT_EQ(parse_samples_csv(read_text(state.path() / "sessions" / id / "samples.csv")).size(),
            20u);
  EXPECT_TRUE(daemon.running());
}

// Two files of the session a kill -9 interrupted are damaged at once (session.json cut inside
// an array, samples.csv with a malformed line and a torn last one): both are set aside, the
// torn line is counted, the session and its samples come back from what was good.
TEST(CorruptState, TwoDamagedFilesAtOnceAreBothSetAsideAndTheTornLineCounted) {
  TempDir state("magcal-corrupt");
  PtyPair pty;
  std::string id;
  {
    auto daemon = daemon_on(pty.slave_path(), {}, state.path());
    id = daemon->post("/start").json()["id"];
    Bridge bridge(52);
    bridge.send(pty, 100);
    ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 100; }, 10s));
    ASSERT_EQ(daemon->post("/stop").status, 200);
    daemon->kill9();
  }
  const fs::path session_dir = state.path() / "sessions" / id;
  write_text(session_dir / "session.json", "{\"id\": 12, \"state\": [");
  std::ofstream(session_dir / "samples.csv", std::ios::app) << "1,2,three\n4,5";
  DaemonConfig config;
  config.args = {"--device", pty.slave_path()};
  config.state_dir = state.path();
  DaemonProcess daemon(config);
  magcal::testing::start_healthy(daemon);
  const json status = daemon.status();
  EXPECT_EQ(status["session"]["id"], id);
  EXPECT_EQ(status["session"]["samples"], 100);
  EXPECT_EQ(status["storage"]["torn_lines_dropped"], 1);
  EXPECT_EQ(status["storage"]["set_aside"].size(), 2u) << status["storage"].dump();
  EXPECT_NE(daemon.log_text().find("set aside"), std::string::npos);
  bool found_corrupt = false;
  for (const auto& entry : fs::directory_iterator(session_dir))
    found_corrupt |= entry.path().filename().string().rfind("session.json.corrupt-", 0) == 0;
  EXPECT_TRUE(found_corrupt);
}

INSTANTIATE_TEST_SUITE_P(Damage, CorruptState, ::testing::ValuesIn(kCases),
                         [](const ::testing::TestParamInfo<DamageCase>& param_info) {
                           return std::string(param_info.param.name);
                         });

// Directories under sessions/ that are no session are left in place and listed in /status
// storage.skipped with the reason, so an operator reading /status with curl sees them as the
// log says them: one a crash left holding a self-test only, an empty one, one by another name.
TEST(CorruptState, DirectoriesThatAreNoSessionAreListedInStatusWithTheReason) {
  TempDir state("magcal-corrupt");
  const fs::path sessions = state.path() / "sessions";
  fs::create_directories(sessions / "20261212-083000-4");
  write_text(sessions / "20261212-083000-4" / "selftest.json", "{\"self_tests\": []}\n");
  fs::create_directories(sessions / "20261212-090000-5");
  fs::create_directories(sessions / "lost+found");
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, state.path());
  const json storage = daemon->status()["storage"];
  const std::string never =
      "no session.json and no samples.csv: the session never reached the disk";
  const json expected = json::array(
      {{{"name", "20261212-083000-4"}, {"reason", never + ", it holds selftest.json"}},
       {{"name", "20261212-090000-5"}, {"reason", never + ", it is empty"}},
       {{"name", "lost+found"}, {"reason", "not a session directory: its name is no session id"}}});
  EXPECT_EQ(storage["skipped"], expected) << storage.dump();
  EXPECT_EQ(daemon->get("/sessions").json()["sessions"].size(), 0u);
  EXPECT_TRUE(fs::exists(sessions / "20261212-083000-4" / "selftest.json"));
  EXPECT_TRUE(fs::exists(sessions / "20261212-090000-5"));
  // Their ids stay taken: the next session's counter is above them.
  const auto started = daemon->post("/start");
  ASSERT_EQ(started.status, 201) << started.body;
  EXPECT_TRUE(started.json()["id"].get<std::string>().ends_with("-6")) << started.body;
  expect_clean_exit(*daemon);
}

}  // namespace
}  // namespace magcal::faults
