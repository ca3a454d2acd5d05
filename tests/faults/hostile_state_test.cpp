// Hostile surroundings of the real daemon: a second magcald on the same state dir, a state dir
// other users can write, symlinks and FIFOs planted where the daemon writes, and control
// characters in what clients send, as they reach the daemon's stderr (journald's input).
#include <sys/stat.h>
#include <unistd.h>

#include "fault_support.hpp"

namespace magcal::faults {
namespace {

// Starts magcald on `state` and waits for it to exit; its exit code (-1 if it did not exit in
// 10 s) and its log.
struct Refusal {
  int exit_code = -1;
  std::string log;
};
Refusal run_to_exit(const fs::path& state, const std::vector<std::string>& extra = {},
                    const std::vector<std::string>& command_prefix = {}) {
  DaemonConfig config;
  config.args = {"--device", "/nonexistent/magcal-test-device"};
  config.args.insert(config.args.end(), extra.begin(), extra.end());
  config.state_dir = state;
  config.command_prefix = command_prefix;
  DaemonProcess daemon(config);
  daemon.start();
  const auto status = daemon.wait_exit(10s);
  Refusal refusal;
  if (status && WIFEXITED(*status)) refusal.exit_code = WEXITSTATUS(*status);
  refusal.log = daemon.log_text();
  return refusal;
}

TEST(StateDirLock, SecondDaemonOnTheSameStateDirExitsNamingTheHolder) {
  TempDir dir("magcal-lock");
  const fs::path state = dir.path() / "state";
  PtyPair pty;
  auto first = daemon_on(pty.slave_path(), {}, state);
  ASSERT_EQ(first->post("/start").status, 201);
  Bridge bridge(3);
  bridge.send(pty, 100);
  ASSERT_TRUE(wait_until([&] { return session_samples(*first) == 100; }, 10s));

  const Refusal second = run_to_exit(state);
  EXPECT_EQ(second.exit_code, 1) << second.log;
  EXPECT_NE(second.log.find("in use by another magcald (pid " + std::to_string(first->pid()) + ")"),
            std::string::npos)
      << second.log;
  // The first one's live session was left alone.
  const json session = first->status()["session"];
  EXPECT_EQ(session["state"], "collecting");
  const json on_disk = json::parse(
      read_text(state / "sessions" / session["id"].get<std::string>() / "session.json"));
  EXPECT_EQ(on_disk["state"], "collecting");

  // Once the first has gone, the dir is free again.
  expect_clean_exit(*first);
  PtyPair pty2;
  auto third = daemon_on(pty2.slave_path(), {}, state);
  EXPECT_EQ(third->status()["session"]["stop_reason"], "daemon_restart") << third->log_text();
}

// A lock that is not a regular file cannot be held: two daemons would then share the dir.
// A FIFO must be refused too, not block the daemon in open().
TEST(StateDirLock, ALockThatIsNotARegularFileIsRefusedWithoutBlocking) {
  struct Case {
    const char* name;
    void (*plant)(const fs::path& lock);
  };
  const Case cases[] = {
      {"directory", [](const fs::path& lock) { fs::create_directory(lock); }},
      {"fifo", [](const fs::path& lock) { ASSERT_EQ(::mkfifo(lock.c_str(), 0644), 0); }},
      {"symlink",
       [](const fs::path& lock) {
         std::ofstream(lock.parent_path().parent_path() / "elsewhere") << "";
         fs::create_symlink(lock.parent_path().parent_path() / "elsewhere", lock);
       }},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    TempDir dir("magcal-lock-type");
    const fs::path state = dir.path() / "state";
    fs::create_directory(state);
    c.plant(state / "magcald.lock");
    const Refusal refusal = run_to_exit(state);
    EXPECT_EQ(refusal.exit_code, 1) << refusal.log;
    EXPECT_NE(refusal.log.find("magcald.lock"), std::string::npos) << refusal.log;
    EXPECT_NE(refusal.log.find("not a regular file"), std::string::npos) << refusal.log;
    EXPECT_FALSE(fs::exists(state / "sessions"));
  }
}

// What the daemon reads at start-up must be a small regular file: a FIFO would block open(), a
// device or a huge file would be read without end, and a directory would read as empty.
TEST(StartupFiles, AConfigOrTokenThatIsNotASmallRegularFileStopsStartup) {
  TempDir dir("magcal-startup-files");
  const fs::path fifo = dir.path() / "fifo";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  const fs::path huge = dir.path() / "huge.conf";
  std::ofstream(huge) << "";
  fs::resize_file(huge, 2 << 20);  // sparse: 2 MiB of NULs, beyond any config file
  struct Case {
    const char* option;
    fs::path file;
    const char* log;
  };
  const Case cases[] = {
      {"--config", fifo, "not a regular file"},
      {"--config", "/dev/null", "not a regular file"},
      {"--config", dir.path(), "not a regular file"},
      {"--config", huge, "larger than"},
      {"--token-file", fifo, "not a regular file"},
      {"--token-file", "/dev/null", "not a regular file"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(std::string(c.option) + " " + c.file.string());
    const Refusal refusal = run_to_exit(dir.path() / "state", {c.option, c.file.string()});
    EXPECT_EQ(refusal.exit_code, 2) << refusal.log;
    EXPECT_NE(refusal.log.find(c.file.string()), std::string::npos) << refusal.log;
    EXPECT_NE(refusal.log.find(c.log), std::string::npos) << refusal.log;
  }
}

// SIGHUP re-reads the token on the event loop: a token file swapped for a FIFO must neither
// freeze the loop nor drop the old token.
TEST(StartupFiles, ATokenFileReplacedByAFifoIsRefusedOnReloadAndTheLoopGoesOn) {
  TempDir dir("magcal-reload-fifo");
  const fs::path token = dir.path() / "token";
  std::ofstream(token) << "old-token\n";
  fs::permissions(token, fs::perms::owner_read | fs::perms::owner_write);
  PtyPair pty;
  DaemonConfig config;
  config.args = {"--device", pty.slave_path(), "--format",
                 "binary",   "--token-file",   token.string()};
  config.state_dir = dir.path() / "state";
  DaemonProcess daemon(config);
  daemon.set_token("old-token");
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  ASSERT_TRUE(wait_until([&] { return connected(daemon); }, 10s)) << daemon.log_text();
  ASSERT_EQ(daemon.post("/start").status, 201);

  fs::remove(token);
  ASSERT_EQ(::mkfifo(token.c_str(), 0600), 0);
  daemon.send_signal(SIGHUP);
  ASSERT_TRUE(wait_until(
      [&] { return daemon.log_text().find("the old token stays in use") != std::string::npos; },
      10s))
      << daemon.log_text();
  EXPECT_NE(daemon.log_text().find("not a regular file"), std::string::npos) << daemon.log_text();
  // The loop still reads the device: samples sent after the reload arrive.
  Bridge bridge(4);
  bridge.send(pty, 100);
  EXPECT_TRUE(wait_until([&] { return session_samples(daemon) == 100; }, 10s)) << daemon.log_text();
  EXPECT_EQ(http_get(daemon.port(), "/status", std::string("old-token")).status, 200);
  expect_clean_exit(daemon);
}

TEST(StateDirOwnership, WorldWritableStateDirWithoutStickyBitIsRefused) {
  TempDir dir("magcal-perm");
  const fs::path state = dir.path() / "state";
  fs::create_directory(state);
  ASSERT_EQ(::chmod(state.c_str(), 0777), 0);
  const Refusal refusal = run_to_exit(state);
  EXPECT_EQ(refusal.exit_code, 1) << refusal.log;
  EXPECT_NE(refusal.log.find("writable by every user (mode 0777)"), std::string::npos)
      << refusal.log;
  EXPECT_FALSE(fs::exists(state / "sessions"));
}

TEST(StateDirOwnership, StateDirOwnedByAnotherUserIsRefused) {
  ASSERT_EQ(::geteuid(), 0u) << "needs root to give the dir to another user (CI runs as root)";
  TempDir dir("magcal-owner");
  const fs::path state = dir.path() / "state";
  fs::create_directory(state);
  // As the probe found it: a 1777 dir that nobody owns.
  ASSERT_EQ(::chown(state.c_str(), 65534, 65534), 0);
  ASSERT_EQ(::chmod(state.c_str(), 01777), 0);
  const Refusal refusal = run_to_exit(state);
  EXPECT_EQ(refusal.exit_code, 1) << refusal.log;
  EXPECT_NE(refusal.log.find("owned by uid 65534"), std::string::npos) << refusal.log;
  EXPECT_NE(refusal.log.find("give it to this user: chown -R 0:0 " + state.string()),
            std::string::npos)
      << refusal.log;
  EXPECT_FALSE(fs::exists(state / "sessions"));
}

// What root's magcald leaves, met by nobody's: a dir root made (0755), with root's 0644 lock
// and sessions/ in it. Root's lock opens read-only and flock takes it, so only a real write
// shows the dir is not nobody's to write.
TEST(StateDirOwnership, AStateDirRootLeftIsRefusedToAnotherUserWithTheChownFix) {
  ASSERT_EQ(::geteuid(), 0u) << "needs root to leave root's files (CI runs as root)";
  TempDir dir("magcal-root-left");
  fs::permissions(dir.path(), fs::perms(0755));  // nobody may reach the state dir
  const fs::path state = dir.path() / "state";
  const fs::path lock = state / "magcald.lock";
  for (const bool root_ran_it : {false, true}) {
    SCOPED_TRACE(root_ran_it ? "lock and sessions/ there" : "empty");
    fs::create_directory(state);
    ASSERT_EQ(::chmod(state.c_str(), 0755), 0);
    if (root_ran_it) {
      PtyPair pty;
      auto daemon = daemon_on(pty.slave_path(), {}, state);
      expect_clean_exit(*daemon);
      ASSERT_TRUE(fs::exists(lock));
      ASSERT_TRUE(fs::is_directory(state / "sessions"));
    }
    const std::string before = fs::exists(lock) ? read_text(lock) : "";
    const Refusal refusal = run_to_exit(state, {}, kAsNobody);
    EXPECT_EQ(refusal.exit_code, 1) << refusal.log;
    const std::string cause =
        root_ran_it ? "cannot create a file in it" : "cannot create " + lock.string();
    EXPECT_NE(refusal.log.find(state.string() + " is not writable by uid 65534 (nobody) (" + cause +
                               ": Permission denied)"),
              std::string::npos)
        << refusal.log;
    EXPECT_NE(
        refusal.log.find("a directory this user (uid 65534) can open and write: chown -R "
                         "65534:65534 " +
                         state.string() + " (the packaged unit's StateDirectory= does this itself"),
        std::string::npos)
        << refusal.log;
    EXPECT_EQ(refusal.log.find("remove it"), std::string::npos) << refusal.log;
    EXPECT_EQ(fs::exists(lock), root_ran_it);
    EXPECT_EQ(fs::exists(lock) ? read_text(lock) : "", before) << "the lock left as it was";
    EXPECT_EQ(fs::exists(state / "sessions"), root_ran_it);
    fs::remove_all(state);
  }
}

// nobody's own dir, but root's 0700 sessions/ from a run as root: the sessions in it would be
// invisible to nobody (and their ids given again), so it is refused, naming sessions/.
TEST(StateDirOwnership, ASessionsDirRootLeftIsRefusedNotIgnored) {
  ASSERT_EQ(::geteuid(), 0u) << "needs root to leave root's files (CI runs as root)";
  TempDir dir("magcal-root-sessions");
  fs::permissions(dir.path(), fs::perms(0755));
  const fs::path state = dir.path() / "state";
  const fs::path sessions = state / "sessions";
  std::string id;
  {
    PtyPair pty;
    auto daemon = daemon_on(pty.slave_path(), {}, state);
    const auto started = daemon->post("/start");
    ASSERT_EQ(started.status, 201) << started.body;
    id = started.json()["id"];
    ASSERT_EQ(daemon->post("/stop").status, 200);
    expect_clean_exit(*daemon);
  }
  ASSERT_EQ(::chmod(sessions.c_str(), 0700), 0);
  for (const fs::path& mine : {state, state / "magcald.lock"})
    ASSERT_EQ(::chown(mine.c_str(), kNobody, kNobody), 0) << mine;
  const Refusal refusal = run_to_exit(state, {}, kAsNobody);
  EXPECT_EQ(refusal.exit_code, 1) << refusal.log;
  EXPECT_NE(refusal.log.find("refusing state dir " + state.string() + ": " + sessions.string() +
                             " is not writable by uid 65534 (nobody) (cannot open it: "
                             "Permission denied)"),
            std::string::npos)
      << refusal.log;
  EXPECT_NE(refusal.log.find("chown -R 65534:65534 " + state.string()), std::string::npos)
      << refusal.log;
  std::vector<std::string> names;
  for (const auto& entry : fs::directory_iterator(sessions))
    names.push_back(entry.path().filename().string());
  EXPECT_EQ(names, std::vector<std::string>{id}) << "no session added beside it";
}

// A file outside the state dir that a planted symlink points at.
fs::path victim_file(const fs::path& dir) {
  const fs::path victim = dir / "victim";
  std::ofstream(victim) << "precious\n";
  return victim;
}

TEST(StateDirSymlinks, APlantedTempFileSymlinkIsRefusedAndReportedNeverWrittenThrough) {
  TempDir dir("magcal-symlink");
  const fs::path state = dir.path() / "state";
  const fs::path victim = victim_file(dir.path());
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, state);
  fs::create_symlink(victim, state / "latest_result.json.tmp");
  ASSERT_EQ(daemon->post("/start").status, 201);
  Bridge bridge(8);
  bridge.send(pty, 300);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 300; }, 10s));
  ASSERT_EQ(daemon->post("/stop").status, 200);
  ASSERT_EQ(daemon->post("/fit").status, 200);
  const json storage = daemon->status()["storage"];
  EXPECT_EQ(storage["ok"], false) << storage.dump();
  EXPECT_NE(storage["error"].get<std::string>().find("refusing to follow the symlink"),
            std::string::npos)
      << storage.dump();
  EXPECT_EQ(read_text(victim), "precious\n");
  EXPECT_TRUE(fs::is_symlink(state / "latest_result.json.tmp"));
  EXPECT_FALSE(fs::exists(state / "latest_result.json"));
  EXPECT_NE(daemon->log_text().find("refusing to follow the symlink"), std::string::npos);
  expect_clean_exit(*daemon);
}

TEST(StateDirSymlinks, APlantedSamplesSymlinkInAPreCreatedSessionDirGetsNoSamples) {
  TempDir dir("magcal-symlink");
  const fs::path state = dir.path() / "state";
  const fs::path victim = victim_file(dir.path());
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, state);
  // Session ids are predictable (UTC start second, then a counter from 1): plant the next ones.
  const auto now = std::chrono::system_clock::now();
  for (int second = -1; second <= 30; ++second) {
    const std::time_t t = std::chrono::system_clock::to_time_t(now + std::chrono::seconds(second));
    char id[32];
    std::strftime(id, sizeof id, "%Y%m%d-%H%M%S-1", std::gmtime(&t));
    fs::create_directories(state / "sessions" / id);
    fs::create_symlink(victim, state / "sessions" / id / "samples.csv");
  }
  const auto started = daemon->post("/start");
  ASSERT_EQ(started.status, 201);
  const std::string id = started.json()["id"];
  ASSERT_TRUE(fs::is_symlink(state / "sessions" / id / "samples.csv")) << id << " was not planted";
  Bridge bridge(9);
  bridge.send(pty, 200);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 200; }, 10s));
  json storage;
  ASSERT_TRUE(wait_until(
      [&] {
        storage = daemon->status()["storage"];
        return storage["ok"] == false;
      },
      10s))
      << storage.dump();
  EXPECT_NE(storage["error"].get<std::string>().find("refusing to follow the symlink"),
            std::string::npos)
      << storage.dump();
  ASSERT_EQ(daemon->post("/stop").status, 200);
  EXPECT_EQ(read_text(victim), "precious\n");
  EXPECT_EQ(daemon->status()["session"]["samples"], 200);  // collection went on in memory
  expect_clean_exit(*daemon);
}

// A FIFO nobody reads, planted where the daemon writes its temp files: an open() of it for
// writing would block the writer for good (and the I/O thread behind it). Expected: refused as
// "not a regular file", named in /status and the log; collection and the API go on; once the
// FIFOs are gone every file is written, and every sample is there after a restart.
TEST(StateDirFifos, PlantedTempFileFifosAreRefusedAndNothingIsLostOnceTheyAreGone) {
  TempDir dir("magcal-fifo");
  const fs::path state = dir.path() / "state";
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, state);
  const auto started = daemon->post("/start");
  ASSERT_EQ(started.status, 201);
  const std::string id = started.json()["id"];
  const fs::path session_dir = state / "sessions" / id;
  Bridge bridge(10);
  bridge.send(pty, 300);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 300; }, 10s));
  const std::vector<fs::path> fifos = {session_dir / "session.json.tmp",
                                       session_dir / "result.json.tmp"};
  for (const auto& fifo : fifos) ASSERT_EQ(::mkfifo(fifo.c_str(), 0644), 0) << fifo;

  // The fit writes session.json and result.json through them.
  const auto fitted = daemon->post("/fit");
  ASSERT_EQ(fitted.status, 200) << fitted.body;
  const json storage = daemon->status()["storage"];
  EXPECT_EQ(storage["ok"], false) << storage.dump();
  const std::string error = storage["error"].is_string() ? storage["error"] : "";
  EXPECT_NE(error.find("not a regular file"), std::string::npos) << storage.dump();
  EXPECT_NE(error.find(session_dir.string()), std::string::npos) << storage.dump();
  EXPECT_NE(daemon->log_text().find("not a regular file"), std::string::npos);
  // The I/O thread goes on reading the device.
  bridge.send(pty, 200);
  EXPECT_TRUE(wait_until([&] { return session_samples(*daemon) == 500; }, 10s))
      << daemon->log_text();

  for (const auto& fifo : fifos) fs::remove(fifo);
  ASSERT_TRUE(wait_until([&] { return daemon->status()["storage"]["ok"] == true; }, 10s))
      << daemon->status()["storage"].dump();
  ASSERT_EQ(daemon->post("/stop").status, 200);
  const json served = daemon->get("/result").json();
  EXPECT_EQ(json::parse(read_text(session_dir / "result.json"))["result"], served);
  expect_clean_exit(*daemon);

  daemon->start();
  ASSERT_TRUE(daemon->wait_healthy()) << daemon->log_text();
  EXPECT_EQ(daemon->get("/sessions/" + id).json()["samples"], 500);
  EXPECT_EQ(parse_samples_csv(daemon->get("/samples").body), bridge.sent());
  EXPECT_EQ(daemon->get("/result").json(), served);
}

TEST(LogInjection, ControlCharactersFromClientsAreEscapedInTheDaemonsStderr) {
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path());
  const json body = {{"label", std::string("x\n<0>magcald: FAKE EMERGENCY\x1b[31m\r\t") +
                                   std::string(1, '\0') + "\xc2\x9b" + "end"}};
  ASSERT_EQ(daemon->post("/start", body.dump()).status, 201);
  ASSERT_EQ(daemon->post("/stop").status, 200);
  ASSERT_TRUE(wait_until(
      [&] { return daemon->log_text().find("FAKE EMERGENCY") != std::string::npos; }, 10s));
  const std::string log = daemon->log_text();
  std::istringstream lines(log);
  std::string line;
  while (std::getline(lines, line)) {
    EXPECT_NE(line.rfind("<0>", 0), 0u) << "a line at emergency priority: " << line;
    EXPECT_TRUE(line.size() >= 3 && line[0] == '<' && line[2] == '>') << "not a log line: " << line;
  }
  for (const char raw : {'\x1b', '\0', '\r', '\t'})
    EXPECT_EQ(log.find(raw), std::string::npos) << "raw byte " << int(raw) << " in:\n" << log;
  EXPECT_EQ(log.find("\xc2\x9b"), std::string::npos) << "a raw C1 control (CSI)";
  EXPECT_NE(log.find("(x\\n<0>magcald: FAKE EMERGENCY\\x1b[31m\\r\\t\\x00\\xc2\\x9bend)"),
            std::string::npos)
      << log;
}

}  // namespace
}  // namespace magcal::faults
