// The state dir stops taking writes in the middle of a collection. We run as root, so chmod
// would not stop a write; what does, even for root:
//   ENOSPC  the state dir is a 256 KiB tmpfs that the test fills with a file mid-collection,
//   EROFS   the state dir's tmpfs is remounted read-only (between sessions: the kernel refuses
//           a read-only remount while a file is open for writing, EBUSY).
// The mounts are made in a private mount namespace of this test process (unshare(CLONE_NEWNS)),
// so they are invisible outside and vanish with the process even if the test dies. This needs
// CAP_SYS_ADMIN (root, as CI runs); without it the test fails saying so.
// Expected: /status storage.ok = false with the kernel's error, a log line, collection goes on
// in memory, no crash; when space returns the daemon writes everything it held (no hole).
#include <fcntl.h>
#include <sched.h>
#include <sys/mount.h>
#include <sys/stat.h>

#include <atomic>
#include <cstring>
#include <memory>
#include <optional>
#include <thread>

#include "fault_support.hpp"

namespace magcal::faults {
namespace {

// Enters a private mount namespace; "" on success, else why not.
std::string enter_private_mount_namespace() {
  if (::unshare(CLONE_NEWNS) != 0)
    return std::string("unshare(CLONE_NEWNS): ") + std::strerror(errno);
  if (::mount(nullptr, "/", nullptr, MS_REC | MS_PRIVATE, nullptr) != 0)
    return std::string("mount --make-rprivate /: ") + std::strerror(errno);
  return {};
}

// A tmpfs of `size` mounted on `where` for the object's lifetime.
class TinyTmpfs {
 public:
  TinyTmpfs(const fs::path& where, const std::string& size) : where_(where) {
    const std::string options = "size=" + size + ",mode=0755";
    if (::mount("tmpfs", where.c_str(), "tmpfs", MS_NOSUID | MS_NODEV, options.c_str()) != 0)
      error_ = std::string("mount -t tmpfs: ") + std::strerror(errno);
  }
  ~TinyTmpfs() {
    if (error_.empty()) ::umount2(where_.c_str(), MNT_DETACH);
  }
  TinyTmpfs(const TinyTmpfs&) = delete;
  TinyTmpfs& operator=(const TinyTmpfs&) = delete;
  const std::string& error() const { return error_; }
  // Remounts read-only or read-write; "" on success.
  std::string remount(bool read_only) {
    const unsigned long flags = MS_REMOUNT | MS_NOSUID | MS_NODEV | (read_only ? MS_RDONLY : 0);
    if (::mount("tmpfs", where_.c_str(), "tmpfs", flags, nullptr) != 0) return std::strerror(errno);
    return {};
  }

 private:
  fs::path where_;
  std::string error_;
};

// Writes a file until the file system is full; returns the bytes written.
std::size_t fill(const fs::path& file) {
  const int fd = ::open(file.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return 0;
  const std::vector<char> block(4096, 'f');
  std::size_t written = 0;
  while (true) {
    const ssize_t n = ::write(fd, block.data(), block.size());
    if (n <= 0) break;
    written += static_cast<std::size_t>(n);
  }
  ::close(fd);
  return written;
}

// Each test's state dir (below a temp dir of its own; a tmpfs when the test mounts one), a pty
// playing the bridge and the daemon on them.
class StorageFaults : public ::testing::Test {
 protected:
  // A tmpfs of `size` ("256k") on the state dir, in a private mount namespace.
  void mount_tmpfs(const std::string& size) {
    const std::string no_namespace = enter_private_mount_namespace();
    ASSERT_EQ(no_namespace, "") << "this test needs CAP_SYS_ADMIN to mount a tmpfs";
    fs::create_directory(state);
    tmpfs.emplace(state, size);
    ASSERT_EQ(tmpfs->error(), "");
  }
  // The daemon on the pty and the state dir, `env` added to its environment.
  void start_daemon(const std::vector<std::string>& env = {}) {
    daemon = daemon_on(pty.slave_path(), {}, state, env);
  }
  // POST /start: the new session's id.
  void start_session(std::string& id) {
    const auto started = daemon->post("/start");
    ASSERT_EQ(started.status, 201) << started.body;
    id = started.json()["id"];
  }
  // A session of 500 samples from a bridge of `seed`, stopped and fitted: a calibration.
  void fitted_session(std::uint64_t seed, std::string& id) {
    ASSERT_NO_FATAL_FAILURE(start_session(id));
    Bridge bridge(seed);
    bridge.send(pty, 500);
    ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 500; }, 5s));
    ASSERT_EQ(daemon->post("/stop").status, 200);
    ASSERT_EQ(daemon->post("/fit").status, 200);
  }
  fs::path session_path(const std::string& id) const { return state / "sessions" / id; }

  TempDir dir{"magcal-storage"};
  const fs::path state = dir.path() / "state";
  std::optional<TinyTmpfs> tmpfs;
  PtyPair pty;
  std::unique_ptr<DaemonProcess> daemon;
};

TEST_F(StorageFaults, FullDiskMidCollectionIsReportedAndEverythingIsWrittenWhenSpaceReturns) {
  ASSERT_NO_FATAL_FAILURE(mount_tmpfs("256k"));
  start_daemon();
  std::string id;
  ASSERT_NO_FATAL_FAILURE(start_session(id));
  const fs::path samples_file = session_path(id) / "samples.csv";
  Bridge bridge(61);
  Streamer streamer(bridge, pty.master_fd(), 200);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) >= 200; }, 5s));
  EXPECT_EQ(daemon->status()["storage"]["ok"], true);

  // The disk fills up.
  const std::size_t filler_bytes = fill(state / "filler");
  json storage;
  const auto filled = Clock::now();
  ASSERT_TRUE(wait_until(
      [&] {
        storage = daemon->status()["storage"];
        return storage["ok"] == false;
      },
      10s))
      << "a full disk was not reported: " << storage.dump();
  const double seconds_to_report = std::chrono::duration<double>(Clock::now() - filled).count();
  EXPECT_NE(storage["error"].get<std::string>().find("No space left on device"), std::string::npos)
      << storage.dump();
  EXPECT_TRUE(wait_until(
      [&] { return daemon->log_text().find("collection goes on in memory") != std::string::npos; },
      2s))
      << daemon->log_text();

  // Collection goes on in memory (200 more samples: a second of the stream, however long that
  // takes on a loaded machine); the API keeps working, a fit too.
  const std::uint64_t samples_when_full = session_samples(*daemon);
  std::uint64_t samples_later = samples_when_full;
  EXPECT_TRUE(wait_until(
      [&] {
        samples_later = session_samples(*daemon);
        return samples_later >= samples_when_full + 200;
      },
      30s))
      << "collection stalled on a full disk: " << samples_later - samples_when_full
      << " samples since";
  EXPECT_EQ(daemon->status()["storage"]["ok"], false);
  EXPECT_EQ(daemon->post("/fit").status, 200);
  EXPECT_NE(daemon->get("/metrics").body.find("magcal_storage_ok 0"), std::string::npos);
  const std::size_t file_size_while_full = fs::file_size(samples_file);

  // Space returns: the daemon writes everything it held and says so.
  fs::remove(state / "filler");
  const auto freed = Clock::now();
  ASSERT_TRUE(wait_until(
      [&] {
        storage = daemon->status()["storage"];
        return storage["ok"] == true;
      },
      10s))
      << "storage did not recover: " << storage.dump() << "\n"
      << daemon->log_text();
  const double seconds_to_recover = std::chrono::duration<double>(Clock::now() - freed).count();
  streamer.stop();
  std::uint64_t total = 0;
  ASSERT_TRUE(wait_until(
      [&] {
        total = session_samples(*daemon);
        return total == bridge.sent_count();
      },
      5s));
  const auto stopped = daemon->post("/stop");
  ASSERT_EQ(stopped.status, 200);
  EXPECT_NE(daemon->log_text().find("again"), std::string::npos) << daemon->log_text();
  const auto on_disk = parse_samples_csv(read_text(samples_file));
  std::cout << "[ figures  ] ENOSPC: filler " << filler_bytes << " B; reported after "
            << seconds_to_report << " s; samples.csv " << file_size_while_full << " B while full; "
            << samples_later - samples_when_full
            << " samples collected in memory meanwhile; recovered " << seconds_to_recover
            << " s after space returned; " << on_disk.size() << " of " << total
            << " samples on disk after stop\n";
  EXPECT_EQ(on_disk, bridge.sent()) << "samples.csv has a hole or extra lines";
  const json saved = json::parse(read_text(session_path(id) / "session.json"));
  EXPECT_EQ(saved["samples"], total);
  EXPECT_TRUE(daemon->running());
}

// A full disk keeps a session's last samples out of its samples.csv, and the next session
// starts before space returns. Its samples (download, verify) are refused as before, 409, but
// saying that the rest are not written yet and why, not as a cut file; once the disk takes
// them they are written and served whole.
TEST_F(StorageFaults, AnOlderSessionsSamplesKeptOutByAFullDiskAreSaidToBeUnwrittenNotCut) {
  ASSERT_NO_FATAL_FAILURE(mount_tmpfs("256k"));
  start_daemon();
  std::string first;
  ASSERT_NO_FATAL_FAILURE(start_session(first));
  const fs::path samples_file = session_path(first) / "samples.csv";
  Bridge bridge(67);
  bridge.send(pty, 300);
  ASSERT_TRUE(wait_until(
      [&] { return parse_whole_sample_lines(read_text(samples_file)).size() == 300; }, 5s));

  fill(state / "filler");
  bridge.send(pty, 200);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 500; }, 5s));
  ASSERT_TRUE(wait_until([&] { return daemon->status()["storage"]["ok"] == false; }, 10s))
      << daemon->status()["storage"].dump();
  ASSERT_EQ(daemon->post("/stop").status, 200);
  ASSERT_EQ(daemon->post("/fit").status, 200);
  std::string second;
  ASSERT_NO_FATAL_FAILURE(start_session(second));  // the disk is still full

  const std::string verify = json{{"calibration", first}, {"session", first}}.dump();
  for (const auto& reply :
       {daemon->get("/sessions/" + first + "/samples"), daemon->post("/verify", verify)}) {
    EXPECT_EQ(reply.status, 409) << reply.body;
    const json body = reply.json();
    ASSERT_TRUE(body.is_object()) << reply.body;
    EXPECT_EQ(body["error"]["code"], "SAMPLES_UNAVAILABLE");
    const std::string message = body["error"]["message"];
    // The rows on disk: the 300 before the disk filled, and what fitted in its last page.
    const std::string holds = samples_file.string() + " holds ";
    const std::size_t at = message.find(holds);
    ASSERT_NE(at, std::string::npos) << message;
    const std::size_t on_disk = std::stoul(message.substr(at + holds.size()));
    EXPECT_GE(on_disk, 300u) << message;
    EXPECT_LT(on_disk, 500u) << message;
    EXPECT_NE(message.find(" of the 500 samples the session recorded: the other " +
                           std::to_string(500 - on_disk) +
                           " are not written yet (cannot write samples: No space left on "
                           "device; magcald writes them once the disk takes them); see "
                           "/status storage"),
              std::string::npos)
        << message;
    EXPECT_EQ(message.find("cut or edited"), std::string::npos) << message;
  }

  // Space returns: the older session's samples are written, and served whole.
  fs::remove(state / "filler");
  ASSERT_TRUE(wait_until([&] { return daemon->status()["storage"]["ok"] == true; }, 10s))
      << daemon->status()["storage"].dump() << "\n"
      << daemon->log_text();
  const auto whole = daemon->get("/sessions/" + first + "/samples");
  ASSERT_EQ(whole.status, 200) << whole.body.substr(0, 300);
  EXPECT_EQ(parse_samples_csv(whole.body), bridge.sent());
  EXPECT_EQ(daemon->post("/verify", verify).status, 200);
  EXPECT_TRUE(daemon->running());
}

// The full disk lasts until magcald gives up on the session's samples.csv (after 64 MiB unwritten;
// MAGCAL_UNWRITTEN_LIMIT_BYTES lowers that to a few hundred samples). The older session's
// samples are refused saying the rest were never written and why, not as a cut file, and
// space coming back does not change that. Nor does a restart: session.json recorded what
// reached the file and why, so the refusal after it is word for word the one before.
TEST_F(StorageFaults, SamplesMagcaldGaveUpOnAreSaidNeverWrittenAlsoAfterARestart) {
  ASSERT_NO_FATAL_FAILURE(mount_tmpfs("256k"));
  start_daemon({"MAGCAL_UNWRITTEN_LIMIT_BYTES=1000"});
  std::string first;
  ASSERT_NO_FATAL_FAILURE(start_session(first));
  const fs::path samples_file = session_path(first) / "samples.csv";
  Bridge bridge(97);
  bridge.send(pty, 300);
  ASSERT_TRUE(wait_until(
      [&] { return parse_whole_sample_lines(read_text(samples_file)).size() == 300; }, 5s));

  // More than the file's last page takes, and more than the limit beyond it.
  fill(state / "filler");
  bridge.send(pty, 1000);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 1300; }, 10s));
  ASSERT_TRUE(wait_until(
      [&] {
        return daemon->log_text().find("giving up on the samples file of session " + first) !=
               std::string::npos;
      },
      10s))
      << daemon->log_text();
  ASSERT_EQ(daemon->post("/stop").status, 200);
  ASSERT_EQ(daemon->post("/fit").status, 200);
  std::string second;
  ASSERT_NO_FATAL_FAILURE(start_session(second));  // the disk is still full

  const std::string verify = json{{"calibration", first}, {"session", first}}.dump();
  // The messages of GET /sessions/FIRST/samples and POST /verify of it, both refused.
  const auto refusals = [&] {
    std::vector<std::string> messages;
    for (const auto& reply :
         {daemon->get("/sessions/" + first + "/samples"), daemon->post("/verify", verify)}) {
      EXPECT_EQ(reply.status, 409) << reply.body;
      const json body = json::parse(reply.body, nullptr, false);
      EXPECT_EQ(body.is_object() ? body["error"].value("code", "") : "", "SAMPLES_UNAVAILABLE")
          << reply.body;
      messages.push_back(body.is_object() ? body["error"].value("message", "") : reply.body);
    }
    return messages;
  };
  const std::vector<std::string> while_full = refusals();
  const std::string holds = samples_file.string() + " holds ";
  const std::size_t at = while_full[0].find(holds);
  ASSERT_NE(at, std::string::npos) << while_full[0];
  // The 300 before the disk filled, and what fitted in its last page.
  const std::size_t on_disk = std::stoul(while_full[0].substr(at + holds.size()));
  EXPECT_GE(on_disk, 300u) << while_full[0];
  EXPECT_LT(on_disk, 1300u) << while_full[0];
  // The file as the writer left it: the first samples sent, then a line the full page cut.
  const auto whole_lines = [&] { return parse_whole_sample_lines(read_text(samples_file)); };
  const std::vector<Reading> kept = whole_lines();
  EXPECT_EQ(kept.size(), on_disk);
  EXPECT_TRUE(is_prefix(kept, bridge.sent()));
  for (const std::string& message : while_full) {
    EXPECT_NE(message.find(holds + std::to_string(on_disk) +
                           " of the 1300 samples the session recorded: the other " +
                           std::to_string(1300 - on_disk) +
                           " were never written (magcald gave up on the file after: cannot "
                           "write samples: No space left on device); see /status storage"),
              std::string::npos)
        << message;
    EXPECT_EQ(message.find("cut or edited"), std::string::npos) << message;
  }

  // Space returns: the record reaches session.json; the given-up file stays as it was.
  fs::remove(state / "filler");
  const fs::path session_file = session_path(first) / "session.json";
  json saved;
  ASSERT_TRUE(wait_until(
      [&] {
        saved = json::parse(read_text(session_file), nullptr, false);
        return saved.is_object() && saved.contains("unwritten_samples");
      },
      10s))
      << read_text(session_file) << "\n"
      << daemon->log_text();
  EXPECT_EQ(saved["samples"], 1300);
  EXPECT_EQ(saved["unwritten_samples"],
            (json{{"samples_on_disk", on_disk},
                  {"why", "cannot write samples: No space left on device"}}));
  EXPECT_EQ(refusals(), while_full);
  EXPECT_FALSE(daemon->get("/sessions/" + first).json().contains("unwritten_samples"));

  // A restart: the same refusals, from session.json alone.
  ASSERT_EQ(daemon->post("/stop").status, 200);
  daemon->send_signal(SIGTERM);
  ASSERT_TRUE(daemon->wait_exit(5s).has_value());
  daemon->start();
  ASSERT_TRUE(daemon->wait_healthy());
  EXPECT_EQ(daemon->get("/sessions/" + first).json()["samples"], 1300);
  EXPECT_EQ(refusals(), while_full);
  EXPECT_EQ(whole_lines(), kept);  // the old session's file is loaded, not cut or rewritten
  std::cout << "[ figures  ] gave up on a full disk: " << on_disk
            << " of 1300 samples in samples.csv; the refusal after a restart is the same\n";
  EXPECT_TRUE(daemon->running());
}

TEST_F(StorageFaults, ReadOnlyStateDirIsReportedAndCollectionIsWrittenOnceWritable) {
  ASSERT_NO_FATAL_FAILURE(mount_tmpfs("4m"));
  start_daemon();
  ASSERT_EQ(daemon->status()["storage"]["ok"], true);

  // Read-only under the running daemon (it holds no file open for writing while idle).
  ASSERT_EQ(tmpfs->remount(/*read_only=*/true), "");
  std::string id;
  ASSERT_NO_FATAL_FAILURE(start_session(id));
  Bridge bridge(71);
  bridge.send(pty, 300);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 300; }, 5s));
  json storage;
  ASSERT_TRUE(wait_until(
      [&] {
        storage = daemon->status()["storage"];
        return storage["ok"] == false;
      },
      5s))
      << storage.dump();
  EXPECT_NE(storage["error"].get<std::string>().find("Read-only file system"), std::string::npos)
      << storage.dump();
  EXPECT_NE(daemon->log_text().find("collection goes on in memory"), std::string::npos);
  EXPECT_EQ(daemon->post("/fit").status, 200);  // fits what is in memory
  bridge.send(pty, 200);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 500; }, 5s));
  EXPECT_FALSE(fs::exists(session_path(id)));

  // Writable again: the session's files appear with every sample collected meanwhile.
  ASSERT_EQ(tmpfs->remount(/*read_only=*/false), "");
  const auto writable = Clock::now();
  ASSERT_TRUE(wait_until(
      [&] {
        storage = daemon->status()["storage"];
        return storage["ok"] == true;
      },
      5s))
      << storage.dump();
  const double seconds_to_recover = std::chrono::duration<double>(Clock::now() - writable).count();
  bridge.send(pty, 100);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 600; }, 5s));
  ASSERT_EQ(daemon->post("/stop").status, 200);
  const auto on_disk = parse_samples_csv(read_text(session_path(id) / "samples.csv"));
  // The fit made while read-only is written once the disk takes writes again.
  const fs::path result_file = session_path(id) / "result.json";
  const fs::path latest_file = state / "latest_result.json";
  const bool result_written =
      wait_until([&] { return fs::exists(result_file) && fs::exists(latest_file); }, 5s);
  std::cout << "[ figures  ] EROFS: reported, recovered " << seconds_to_recover
            << " s after the remount rw; " << on_disk.size()
            << " of 600 samples on disk after stop; result.json of the fit made while "
               "read-only "
            << (result_written ? "written later" : "never written") << "\n";
  EXPECT_EQ(on_disk, bridge.sent());
  ASSERT_TRUE(result_written) << daemon->log_text();
  const json served = daemon->get("/result").json();
  EXPECT_EQ(json::parse(read_text(result_file))["result"], served);
  EXPECT_EQ(json::parse(read_text(latest_file))["result"], served);
  EXPECT_EQ(json::parse(read_text(session_path(id) / "session.json"))["has_result"], true);
  EXPECT_TRUE(daemon->running());

  // And it survives a restart.
  daemon->send_signal(SIGTERM);
  ASSERT_TRUE(daemon->wait_exit(5s).has_value());
  daemon->start();
  ASSERT_TRUE(daemon->wait_healthy());
  EXPECT_EQ(daemon->get("/result").json(), served);
}

// Read-only before the start, the lock there: the lock opens read-only and flock takes it, so
// only a real write shows that nothing collected would reach the disk. Refused, as root too.
TEST_F(StorageFaults, AStateDirReadOnlyAtStartIsRefusedThoughItsLockIsThere) {
  ASSERT_NO_FATAL_FAILURE(mount_tmpfs("4m"));
  start_daemon();
  expect_clean_exit(*daemon);
  ASSERT_TRUE(fs::exists(state / "magcald.lock"));
  ASSERT_EQ(tmpfs->remount(/*read_only=*/true), "");
  daemon->start();
  const auto status = daemon->wait_exit(10s);
  ASSERT_TRUE(status && WIFEXITED(*status)) << daemon->log_text();
  EXPECT_EQ(WEXITSTATUS(*status), 1) << daemon->log_text();
  EXPECT_NE(daemon->log_text().find("refusing state dir " + state.string() + ": " + state.string() +
                                    " is on a read-only file system (cannot create a file in it: "
                                    "Read-only file system); sessions would be kept in memory "
                                    "only and lost at the next restart. Remount it read-write"),
            std::string::npos)
      << daemon->log_text();
  ASSERT_EQ(tmpfs->remount(/*read_only=*/false), "");
  EXPECT_FALSE(fs::exists(state / "magcald.probe"));
}

// A verification made while the state dir is read-only is answered, reported like any failed
// write, and written by a later sync pass once the dir takes writes, as a fit made then is.
TEST_F(StorageFaults, AVerificationMadeWhileReadOnlyIsWrittenOnceWritable) {
  ASSERT_NO_FATAL_FAILURE(mount_tmpfs("4m"));
  start_daemon();
  std::string id;
  ASSERT_NO_FATAL_FAILURE(fitted_session(73, id));
  const fs::path file = session_path(id) / "verification.json";

  ASSERT_EQ(tmpfs->remount(/*read_only=*/true), "");
  const auto verified = daemon->post("/verify", R"({"calibration": "latest"})");
  ASSERT_EQ(verified.status, 200) << verified.body;
  const json storage = daemon->status()["storage"];
  EXPECT_EQ(storage["ok"], false) << storage.dump();
  EXPECT_NE(storage["error"].get<std::string>().find("Read-only file system"), std::string::npos)
      << storage.dump();
  EXPECT_FALSE(fs::exists(file));

  ASSERT_EQ(tmpfs->remount(/*read_only=*/false), "");
  ASSERT_TRUE(wait_until([&] { return fs::exists(file); }, 5s))
      << "the verification was never written\n"
      << daemon->log_text();
  const json saved = json::parse(read_text(file));
  EXPECT_EQ(saved["result_seq"], 2);
  EXPECT_EQ(saved["verification"], verified.json());
  EXPECT_TRUE(wait_until([&] { return daemon->status()["storage"]["ok"] == true; }, 5s));
  EXPECT_NE(daemon->log_text().find("saved the verification of session " + id +
                                    ", written late after 1 failed write"),
            std::string::npos)
      << daemon->log_text();

  // And it is the session's verification after a restart.
  daemon->send_signal(SIGTERM);
  ASSERT_TRUE(daemon->wait_exit(5s).has_value());
  daemon->start();
  ASSERT_TRUE(daemon->wait_healthy());
  const json results = daemon->get("/results?since=1").json();
  ASSERT_EQ(results["results"].size(), 1u) << results.dump();
  EXPECT_EQ(results["results"][0]["verification"], verified.json());
}

// Storage failing for another session only (a directory stands at its session.json.tmp): a
// verification written at the first try is logged as written at once, not as late.
TEST_F(StorageFaults, AVerificationWrittenAtOnceWhileAnotherWriteFailsIsNotLoggedAsLate) {
  start_daemon();
  std::string fitted, second;
  ASSERT_NO_FATAL_FAILURE(fitted_session(95, fitted));
  ASSERT_NO_FATAL_FAILURE(start_session(second));
  const fs::path blocker = session_path(second) / "session.json.tmp";
  ASSERT_TRUE(fs::create_directory(blocker));
  ASSERT_EQ(daemon->post("/stop").status, 200);  // its session.json cannot be written
  ASSERT_EQ(daemon->status()["storage"]["ok"], false) << daemon->status()["storage"].dump();

  const auto verified =
      daemon->post("/verify", json{{"calibration", fitted}, {"session", fitted}}.dump());
  ASSERT_EQ(verified.status, 200) << verified.body;
  EXPECT_TRUE(fs::exists(session_path(fitted) / "verification.json"));
  const std::string log = daemon->log_text();
  EXPECT_NE(log.find("saved the verification of session " + fitted + ", written at once"),
            std::string::npos)
      << log;
  EXPECT_EQ(log.find("written late"), std::string::npos) << log;
  fs::remove(blocker);
  EXPECT_TRUE(wait_until([&] { return daemon->status()["storage"]["ok"] == true; }, 5s));
}

// A sync pass stuck in a samples fdatasync holds the writer's lock: MAGCAL_SYNC_GATE names a FIFO
// the daemon waits on before each fdatasync, standing in for a disk whose sync hangs, for as long
// as this test holds it. POST /verify must still be answered, its file written, while that pass
// is stuck; and nothing is lost once it goes on.
TEST_F(StorageFaults, AVerifyIsAnsweredWhileASyncPassIsStuckInAWrite) {
  const fs::path gate = dir.path() / "sync-gate";
  start_daemon({"MAGCAL_SYNC_GATE=" + gate.string()});
  // A fitted session to verify, then a collecting one whose samples sync gets stuck.
  std::string fitted, collecting;
  ASSERT_NO_FATAL_FAILURE(fitted_session(91, fitted));
  ASSERT_NO_FATAL_FAILURE(start_session(collecting));
  const fs::path samples_file = session_path(collecting) / "samples.csv";
  Bridge bridge(92);
  bridge.send(pty, 600);
  ASSERT_TRUE(wait_until(
      [&] { return parse_whole_sample_lines(read_text(samples_file)).size() == 600; }, 5s));

  // The gate closes: the next samples sync waits in its open() for a writer. Opening it here
  // succeeds only once the daemon is there; holding it open keeps the daemon's read() waiting.
  ASSERT_EQ(::mkfifo(gate.c_str(), 0600), 0) << std::strerror(errno);
  const auto open_writer = [&] { return ::open(gate.c_str(), O_WRONLY | O_NONBLOCK | O_CLOEXEC); };
  bridge.send(pty, 200);
  int holder = -1;
  ASSERT_TRUE(wait_until([&] { return (holder = open_writer()) >= 0; }, 10s))
      << "no samples sync reached the gate\n"
      << daemon->log_text();

  // The pass is stuck with the writer's lock; the verify must not wait for it.
  std::atomic<bool> answered{false};
  HttpResult verified;
  std::thread verify([&] {
    verified = daemon->post("/verify", json{{"calibration", fitted}, {"session", fitted}}.dump());
    answered = true;
  });
  const bool answered_while_stuck = wait_until([&] { return answered.load(); }, 30s);
  const int probe = open_writer();  // succeeds while the daemon still reads the gate
  const bool still_stuck = probe >= 0;
  if (probe >= 0) ::close(probe);
  // Let the pass go on whatever happened: the gate opens for good, the daemon reads EOF.
  fs::remove(gate);
  ::close(holder);
  verify.join();
  ASSERT_TRUE(answered_while_stuck) << "POST /verify waited for the stuck sync pass";
  EXPECT_TRUE(still_stuck);
  ASSERT_EQ(verified.status, 200) << verified.body;
  const json saved = json::parse(read_text(session_path(fitted) / "verification.json"));
  EXPECT_EQ(saved["verification"], verified.json());
  EXPECT_EQ(saved["result_seq"], 2);

  // The stuck sync went on, and every sample reached the file.
  bridge.send(pty, 100);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 900; }, 10s));
  ASSERT_EQ(daemon->post("/stop").status, 200);
  EXPECT_TRUE(wait_until([&] { return daemon->status()["storage"]["ok"] == true; }, 5s))
      << daemon->status()["storage"].dump();
  EXPECT_EQ(parse_samples_csv(read_text(samples_file)), bridge.sent())
      << "samples.csv has a hole or extra lines";
  EXPECT_TRUE(daemon->running());
}

// rm -rf of the collecting session's directory: the daemon's open samples.csv loses its name,
// writes to it still succeed, and without a check everything in it would be gone at the next
// restart. Expected: reported in /status storage.rewritten and the log, naming the session; the
// directory, session.json and samples.csv written again from memory; every sample after a
// restart.
TEST_F(StorageFaults, SessionDirDeletedMidCollectionIsRewrittenAndSurvivesARestart) {
  start_daemon();
  std::string id;
  ASSERT_NO_FATAL_FAILURE(start_session(id));
  const fs::path session_dir = session_path(id);
  Bridge bridge(83);
  bridge.send(pty, 300);
  // On disk (not only in memory) before the directory goes.
  ASSERT_TRUE(wait_until(
      [&] {
        return parse_whole_sample_lines(read_text(session_dir / "samples.csv")).size() == 300;
      },
      5s));
  // Deleted in one step, as `mv DIR aside && rm -rf aside`. `rm -rf DIR` unlinks one entry at a
  // time: a file the daemon writes there meanwhile (session.json after a live fit, or the
  // rewrite of a samples.csv it already found gone) fails it with "Directory not empty", and
  // running it again deletes that rewrite: two deletions, two rewrites. The daemon writes by
  // DIR's path, so only a write already under way can land in `aside`: removed until it is gone.
  const fs::path aside = dir.path() / "session-deleted";
  fs::rename(session_dir, aside);
  std::error_code removed;
  ASSERT_TRUE(wait_until(
      [&] {
        fs::remove_all(aside, removed);
        return !removed;
      },
      10s))
      << removed.message();
  bridge.send(pty, 200);
  json storage;
  ASSERT_TRUE(wait_until(
      [&] {
        storage = daemon->status()["storage"];
        return !storage["rewritten"].empty();
      },
      10s))
      << "the deleted session dir was not noticed: " << storage.dump() << "\n"
      << daemon->log_text();
  const std::string report = storage["rewritten"][0];
  EXPECT_NE(report.find(id), std::string::npos) << report;
  EXPECT_NE(report.find("deleted"), std::string::npos) << report;
  EXPECT_NE(daemon->log_text().find("of session " + id + " was deleted"), std::string::npos)
      << daemon->log_text();
  EXPECT_TRUE(wait_until([&] { return daemon->status()["storage"]["ok"] == true; }, 5s));
  EXPECT_NE(daemon->get("/metrics").body.find("magcal_samples_files_rewritten_total 1"),
            std::string::npos);
  bridge.send(pty, 100);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 600; }, 5s));
  ASSERT_EQ(daemon->post("/stop").status, 200);
  const auto on_disk = parse_samples_csv(read_text(session_dir / "samples.csv"));
  std::cout << "[ figures  ] rm -rf of the session dir after 300 samples: " << on_disk.size()
            << " of 600 samples in samples.csv after stop; " << report << "\n";
  EXPECT_EQ(on_disk, bridge.sent()) << "samples.csv has a hole or extra lines";
  // One deletion, one rewrite: the rewritten file is not taken for a deleted one.
  storage = daemon->status()["storage"];
  EXPECT_EQ(storage["rewritten"].size(), 1u) << storage.dump();

  daemon->send_signal(SIGTERM);
  ASSERT_TRUE(daemon->wait_exit(5s).has_value());
  daemon->start();
  ASSERT_TRUE(daemon->wait_healthy());
  const json session = daemon->get("/sessions/" + id).json();
  EXPECT_EQ(session["samples"], 600) << session.dump();
  EXPECT_EQ(parse_samples_csv(daemon->get("/samples").body), bridge.sent());
}

// Not a mount: the state dir's path is a regular file, so nothing under it can be made
// (ENOTDIR), even for root, and no lock can be held: refused, exit 1, saying what to fix.
TEST_F(StorageFaults, AStateDirThatIsARegularFileIsRefused) {
  write_text(state, "a file where the state dir should be\n");
  DaemonConfig config;
  config.args = {"--device", pty.slave_path()};
  config.state_dir = state;
  DaemonProcess refused(config);
  refused.start();
  const auto status = refused.wait_exit(10s);
  ASSERT_TRUE(status && WIFEXITED(*status)) << refused.log_text();
  EXPECT_EQ(WEXITSTATUS(*status), 1) << refused.log_text();
  EXPECT_NE(refused.log_text().find("refusing state dir " + state.string() + ": "),
            std::string::npos)
      << refused.log_text();
  EXPECT_NE(refused.log_text().find("without its lock a second magcald could write into it"),
            std::string::npos)
      << refused.log_text();
  EXPECT_EQ(read_text(state), "a file where the state dir should be\n");
}

// mkdir on a dangling link says "File exists": the refusal names the link and its target.
TEST_F(StorageFaults, AStateDirThatIsADanglingLinkIsNamedWithItsTarget) {
  const fs::path target = dir.path() / "nonexistent";
  fs::create_symlink(target, state);
  DaemonConfig config;
  config.args = {"--device", pty.slave_path()};
  config.state_dir = state;
  DaemonProcess refused(config);
  refused.start();
  const auto status = refused.wait_exit(10s);
  ASSERT_TRUE(status && WIFEXITED(*status)) << refused.log_text();
  EXPECT_EQ(WEXITSTATUS(*status), 1) << refused.log_text();
  const std::string expected = "refusing state dir " + state.string() +
                               ": cannot create directory " + state.string() + ": " +
                               state.string() + " is a symbolic link to " + target.string() +
                               ", which does not exist";
  EXPECT_NE(refused.log_text().find(expected), std::string::npos) << refused.log_text();
  EXPECT_FALSE(fs::exists(target)) << "the link is reported, not followed and created";
}

}  // namespace
}  // namespace magcal::faults
