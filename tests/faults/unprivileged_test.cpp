// The state dir's permissions change under a running daemon. Only an unprivileged user sees
// EACCES (root passes every permission check), so ctest runs this binary under
//   setpriv --reuid=65534 --regid=65534 --clear-groups
// and each test fails at once when it finds itself running as root.
// Expected: storage.ok = false with the kernel's reason, collection goes on in memory, no exit;
// when access returns everything collected meanwhile is written. A dir or lock it cannot open
// at start is refused: it never runs without the lock. Nor does it start on a dir (or sessions/)
// it cannot write: its sessions would be lost at the next restart.
#include <sys/stat.h>

#include <map>

#include "fault_support.hpp"

namespace magcal::faults {
namespace {

void set_mode(const fs::path& path, mode_t mode) {
  ASSERT_EQ(::chmod(path.c_str(), mode), 0) << path << ": " << std::strerror(errno);
}

// Starts magcald on `state` and waits for it to exit: its exit code (-1 if it did not exit in
// 10 s) and its log.
struct Refusal {
  int exit_code = -1;
  std::string log;
};
Refusal run_to_exit(const fs::path& state) {
  DaemonConfig config;
  config.args = {"--device", "/nonexistent/magcal-test-device"};
  config.state_dir = state;
  DaemonProcess daemon(config);
  daemon.start();
  const auto status = daemon.wait_exit(10s);
  Refusal refusal;
  if (status && WIFEXITED(*status)) refusal.exit_code = WEXITSTATUS(*status);
  refusal.log = daemon.log_text();
  return refusal;
}

json wait_storage(const DaemonProcess& daemon, bool ok) {
  json storage;
  wait_until(
      [&] {
        storage = daemon.status()["storage"];
        return storage.is_object() && storage["ok"] == ok;
      },
      10s);
  return storage;
}

TEST(UnprivilegedStateDir, TurningUnreadableWhileCollectingIsReportedAndRecovered) {
  ASSERT_NE(::geteuid(), 0u) << "run as an unprivileged user: root ignores the mode bits";
  TempDir dir("magcal-eacces");
  const fs::path state = dir.path() / "state";
  fs::create_directory(state);
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, state);
  const auto first = daemon->post("/start");
  ASSERT_EQ(first.status, 201) << first.body;
  const std::string first_id = first.json()["id"];
  Bridge bridge(5);
  bridge.send(pty, 200);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 200; }, 10s));

  set_mode(state, 0);
  const auto stopped = daemon->post("/stop");
  EXPECT_EQ(stopped.status, 200) << stopped.body;
  json storage = wait_storage(*daemon, false);
  ASSERT_EQ(storage["ok"], false) << storage.dump();
  EXPECT_NE(storage["error"].get<std::string>().find("Permission denied"), std::string::npos)
      << storage.dump();
  // A new session starts in memory while the dir stays unreadable.
  const auto second = daemon->post("/start");
  ASSERT_EQ(second.status, 201) << second.body << "\n" << daemon->log_text();
  const std::string second_id = second.json()["id"];
  bridge.clear_sent();
  bridge.send(pty, 300);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 300; }, 10s))
      << daemon->log_text();
  EXPECT_EQ(daemon->post("/fit").status, 200);
  EXPECT_TRUE(daemon->running()) << daemon->log_text();
  EXPECT_EQ(daemon->status()["storage"]["ok"], false);

  set_mode(state, 0700);
  storage = wait_storage(*daemon, true);
  ASSERT_EQ(storage["ok"], true) << storage.dump() << "\n" << daemon->log_text();
  ASSERT_EQ(daemon->post("/stop").status, 200);
  // Everything held in memory reached the disk, and the first session is recorded as stopped.
  EXPECT_EQ(parse_samples_csv(read_text(state / "sessions" / second_id / "samples.csv")),
            bridge.sent());
  const fs::path first_file = state / "sessions" / first_id / "session.json";
  ASSERT_TRUE(wait_until(
      [&] { return json::parse(read_text(first_file), nullptr, false)["state"] == "stopped"; },
      10s))
      << read_text(first_file);
  EXPECT_EQ(json::parse(read_text(first_file))["stop_reason"], "requested");
  expect_clean_exit(*daemon);
}

// Unlocked, it would write into the dir once it opened again, beside a daemon that took the
// lock meanwhile (and that one would recover its live session as a dead one's): refused.
TEST(UnprivilegedStateDir, ModeZeroAtStartIsRefusedSayingWhatToFix) {
  ASSERT_NE(::geteuid(), 0u) << "run as an unprivileged user: root ignores the mode bits";
  TempDir dir("magcal-mode0");
  const fs::path state = dir.path() / "state";
  fs::create_directory(state);
  set_mode(state, 0);
  const Refusal refusal = run_to_exit(state);
  set_mode(state, 0700);  // so TempDir can remove it
  EXPECT_EQ(refusal.exit_code, 1) << refusal.log;
  EXPECT_NE(refusal.log.find("refusing state dir " + state.string() + ": cannot open directory " +
                             state.string() + ": Permission denied"),
            std::string::npos)
      << refusal.log;
  EXPECT_NE(refusal.log.find("a directory this user (uid 65534) can open and write"),
            std::string::npos)
      << refusal.log;
  EXPECT_FALSE(fs::exists(state / "sessions"));
}

// A lock it may not open keeps no second daemon out: two of them would share one dir.
TEST(UnprivilegedStateDir, ALockItCannotOpenIsRefusedAndNothingIsWritten) {
  ASSERT_NE(::geteuid(), 0u) << "run as an unprivileged user: root ignores the mode bits";
  TempDir dir("magcal-lock0");
  const fs::path state = dir.path() / "state";
  fs::create_directory(state);
  const fs::path lock = state / "magcald.lock";
  write_text(lock, "");
  set_mode(lock, 0);
  for (int run = 0; run < 2; ++run) {
    const Refusal refusal = run_to_exit(state);
    EXPECT_EQ(refusal.exit_code, 1) << refusal.log;
    EXPECT_NE(refusal.log.find("cannot open " + lock.string() +
                               ": Permission denied, so it "
                               "cannot lock the dir against a second magcald; remove it"),
              std::string::npos)
        << refusal.log;
  }
  EXPECT_FALSE(fs::exists(state / "sessions"));
}

// Every path below `root`, relative to it, with its size (a file) or -1 (a directory).
std::map<std::string, std::intmax_t> tree_of(const fs::path& root) {
  std::map<std::string, std::intmax_t> tree;
  for (const auto& entry : fs::recursive_directory_iterator(root))
    tree[fs::relative(entry.path(), root).string()] =
        entry.is_directory() ? -1 : static_cast<std::intmax_t>(entry.file_size());
  return tree;
}

// A state dir holding one stopped session of 50 samples, as a daemon left it (lock included).
std::string state_with_a_session(const fs::path& state) {
  fs::create_directory(state);
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, state);
  const auto started = daemon->post("/start");
  EXPECT_EQ(started.status, 201) << started.body;
  Bridge bridge(9);
  bridge.send(pty, 50);
  EXPECT_TRUE(wait_until([&] { return session_samples(*daemon) == 50; }, 10s));
  EXPECT_EQ(daemon->post("/stop").status, 200);
  expect_clean_exit(*daemon);
  return started.json()["id"];
}

// With its lock there, flock on the read-only lock succeeds: unchecked, it would run with its
// sessions in memory only (lost at the next restart) beside the ones on disk.
TEST(UnprivilegedStateDir, AStateDirItCannotWriteIsRefusedThoughItsLockIsThere) {
  ASSERT_NE(::geteuid(), 0u) << "run as an unprivileged user: root ignores the mode bits";
  TempDir dir("magcal-unwritable");
  const fs::path state = dir.path() / "state";
  state_with_a_session(state);
  ASSERT_TRUE(fs::exists(state / "magcald.lock"));
  const auto before = tree_of(state);
  set_mode(state, 0555);
  const Refusal refusal = run_to_exit(state);
  set_mode(state, 0700);
  EXPECT_EQ(refusal.exit_code, 1) << refusal.log;
  EXPECT_NE(refusal.log.find("refusing state dir " + state.string() + ": " + state.string() +
                             " is not writable by uid 65534 (nobody) (cannot create a file in "
                             "it: Permission denied); sessions would be kept in memory only"),
            std::string::npos)
      << refusal.log;
  EXPECT_NE(refusal.log.find("a directory this user (uid 65534) can open and write: chmod u+rwx " +
                             state.string() + ", or name another with --state-dir"),
            std::string::npos)
      << refusal.log;
  EXPECT_EQ(tree_of(state), before) << "nothing created, nothing removed";
}

// An empty dir: there is no lock yet, so the advice is the dir's, not "remove the lock".
TEST(UnprivilegedStateDir, AnEmptyStateDirItCannotWriteIsRefusedNamingTheDirNotALock) {
  ASSERT_NE(::geteuid(), 0u) << "run as an unprivileged user: root ignores the mode bits";
  TempDir dir("magcal-unwritable-empty");
  const fs::path state = dir.path() / "state";
  fs::create_directory(state);
  set_mode(state, 0555);
  const Refusal refusal = run_to_exit(state);
  set_mode(state, 0700);
  EXPECT_EQ(refusal.exit_code, 1) << refusal.log;
  EXPECT_NE(
      refusal.log.find(state.string() + " is not writable by uid 65534 (nobody) (cannot " +
                       "create " + (state / "magcald.lock").string() + ": Permission denied)"),
      std::string::npos)
      << refusal.log;
  EXPECT_NE(refusal.log.find("chmod u+rwx " + state.string()), std::string::npos) << refusal.log;
  EXPECT_EQ(refusal.log.find("remove it"), std::string::npos) << refusal.log;
  EXPECT_TRUE(fs::is_empty(state));
}

// sessions/ it cannot open hides the sessions in it (not loaded, their ids given again); one
// it can list but not write takes no new session: both refused, the sessions kept as they are.
TEST(UnprivilegedStateDir, ASessionsDirItCannotOpenOrWriteIsRefusedAndItsSessionsKept) {
  ASSERT_NE(::geteuid(), 0u) << "run as an unprivileged user: root ignores the mode bits";
  const struct {
    mode_t mode;
    const char* cause;
  } cases[] = {{0, "cannot open it: Permission denied"},
               {0500, "cannot create a file in it: Permission denied"}};
  for (const auto& c : cases) {
    SCOPED_TRACE(c.mode);
    TempDir dir("magcal-unwritable-sessions");
    const fs::path state = dir.path() / "state";
    const fs::path sessions = state / "sessions";
    const std::string id = state_with_a_session(state);
    const auto before = tree_of(state);
    set_mode(sessions, c.mode);
    const Refusal refusal = run_to_exit(state);
    set_mode(sessions, 0700);
    EXPECT_EQ(refusal.exit_code, 1) << refusal.log;
    EXPECT_NE(refusal.log.find("refusing state dir " + state.string() + ": " + sessions.string() +
                               " is not writable by uid 65534 (nobody) (" + c.cause + ")"),
              std::string::npos)
        << refusal.log;
    EXPECT_NE(refusal.log.find("chmod u+rwx " + sessions.string()), std::string::npos)
        << refusal.log;
    EXPECT_EQ(tree_of(state), before) << "nothing created, nothing removed";
    EXPECT_TRUE(fs::exists(sessions / id / "samples.csv"));
  }
}

// A state file the daemon may not read is a permission problem, not damage: it stays where it
// is, untouched (not set aside, not rewritten), and is reported; once it is readable again the
// session is all back.
TEST(UnprivilegedStateDir, AnUnreadableSessionFileIsReportedAndLeftInPlaceNotSetAside) {
  ASSERT_NE(::geteuid(), 0u) << "run as an unprivileged user: root ignores the mode bits";
  for (const char* name : {"samples.csv", "session.json"}) {
    SCOPED_TRACE(name);
    TempDir dir("magcal-unreadable");
    const fs::path state = dir.path() / "state";
    fs::create_directory(state);
    std::string id;
    {
      PtyPair pty;
      auto daemon = daemon_on(pty.slave_path(), {}, state);
      const auto started = daemon->post("/start");
      ASSERT_EQ(started.status, 201) << started.body;
      id = started.json()["id"];
      Bridge bridge(7);
      bridge.send(pty, 150);
      ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 150; }, 10s));
      ASSERT_EQ(daemon->post("/stop").status, 200);
      expect_clean_exit(*daemon);
    }
    const fs::path session_dir = state / "sessions" / id;
    const fs::path file = session_dir / name;
    const std::string before = read_text(file);
    set_mode(file, 0);
    {
      PtyPair pty;
      auto daemon = daemon_on(pty.slave_path(), {}, state);
      const json storage = daemon->status()["storage"];
      EXPECT_EQ(storage["set_aside"], json::array()) << storage.dump();
      ASSERT_TRUE(storage["unreadable"].is_array()) << storage.dump();
      ASSERT_EQ(storage["unreadable"].size(), 1u) << storage.dump();
      const std::string why = storage["unreadable"][0];
      EXPECT_NE(why.find(file.string()), std::string::npos) << why;
      EXPECT_NE(why.find("Permission denied"), std::string::npos) << why;
      EXPECT_NE(daemon->log_text().find("Permission denied"), std::string::npos)
          << daemon->log_text();
      EXPECT_EQ(daemon->get("/sessions/" + id).status, 200);
      expect_clean_exit(*daemon);
    }
    for (const auto& entry : fs::directory_iterator(session_dir))
      EXPECT_EQ(entry.path().filename().string().find(".corrupt-"), std::string::npos)
          << entry.path();
    set_mode(file, 0600);
    EXPECT_EQ(read_text(file), before);
    PtyPair pty;
    auto daemon = daemon_on(pty.slave_path(), {}, state);
    const json session = daemon->get("/sessions/" + id).json();
    EXPECT_EQ(session["samples"], 150) << session.dump();
    EXPECT_EQ(session["state"], "stopped") << session.dump();
    EXPECT_EQ(daemon->status()["storage"]["unreadable"], json::array());
    expect_clean_exit(*daemon);
  }
}

// Two stopped, fitted sessions; then one of their files made unreadable before the restart.
TEST(UnprivilegedStateDir, AnUnreadableFileIsNamedWhereItsSamplesOrSessionAreAskedFor) {
  ASSERT_NE(::geteuid(), 0u) << "run as an unprivileged user: root ignores the mode bits";
  TempDir dir("magcal-unreadable-two");
  const fs::path state = dir.path() / "state";
  fs::create_directory(state);
  PtyPair pty;
  Bridge bridge(8);
  std::string older, newest;
  {
    auto daemon = daemon_on(pty.slave_path(), {}, state);
    older = daemon->post("/start", R"({"label": "older"})").json()["id"];
    bridge.send(pty, 120);
    ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 120; }, 10s));
    ASSERT_EQ(daemon->post("/stop").status, 200);
    ASSERT_EQ(daemon->post("/fit").status, 200);
    newest = daemon->post("/start").json()["id"];
    bridge.send(pty, 80);
    ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 80; }, 10s));
    ASSERT_EQ(daemon->post("/stop").status, 200);
    expect_clean_exit(*daemon);
  }
  const fs::path samples = state / "sessions" / newest / "samples.csv";
  const fs::path session_file = state / "sessions" / older / "session.json";
  const std::string session_before = read_text(session_file);
  set_mode(samples, 0);
  set_mode(session_file, 0);
  {
    auto daemon = daemon_on(pty.slave_path(), {}, state);
    // The fit names the file it cannot read, not "too few samples".
    const auto fit = daemon->post("/fit");
    EXPECT_EQ(fit.status, 409) << fit.body;
    EXPECT_NE(fit.body.find("SAMPLES_UNAVAILABLE"), std::string::npos) << fit.body;
    EXPECT_NE(fit.body.find(samples.string()), std::string::npos) << fit.body;
    EXPECT_NE(fit.body.find("Permission denied"), std::string::npos) << fit.body;
    EXPECT_EQ(daemon->status()["session"]["samples"], 80);
    // The older session: only what its other files say, nothing claimed of how it stopped.
    const json s = daemon->get("/sessions/" + older).json();
    EXPECT_EQ(s["samples"], 120) << s.dump();
    EXPECT_EQ(s["stop_reason"], nullptr) << s.dump();
    EXPECT_EQ(s["label"], "older") << s.dump();
    EXPECT_EQ(s["units"], "counts") << s.dump();
    EXPECT_EQ(daemon->log_text().find("was collecting"), std::string::npos) << daemon->log_text();
    expect_clean_exit(*daemon);
  }
  set_mode(session_file, 0600);
  EXPECT_EQ(read_text(session_file), session_before) << "an unreadable file is never written over";
  set_mode(samples, 0600);
  PtyPair pty2;
  auto daemon = daemon_on(pty2.slave_path(), {}, state);
  EXPECT_EQ(daemon->get("/sessions/" + older).json()["stop_reason"], "requested");
  EXPECT_EQ(daemon->post("/fit").status, 200);
  expect_clean_exit(*daemon);
}

}  // namespace
}  // namespace magcal::faults
