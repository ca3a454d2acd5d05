// What a service manager and an operator do to magcald, on the real binary with real ptys and
// real HTTP: a port held by another process, a pty reopened after a stop, a listen address in
// use, the signals a user may send, SIGHUP reloading the token and log level, and the token
// file's checks and the token as a systemd credential (as an unprivileged user, since CI runs as
// root and root reads anything).
#include <arpa/inet.h>
#include <fcntl.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>

#include "daemon_harness.hpp"
#include "process_run.hpp"
#include "sim_bridge.hpp"

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using namespace std::string_view_literals;
using namespace magcal::testing;  // the harness of tests/support
using nlohmann::json;

namespace {

std::string device_error(const DaemonProcess& daemon) {
  const json status = daemon.status();
  if (!status.is_object() || !status["device"]["error"].is_string()) return {};
  return status["device"]["error"].get<std::string>();
}

// Exit status of opening `path` read-write as uid/gid 65534 (setpriv, no groups): 0 = opened.
int open_as_nobody(const std::string& path) {
  const pid_t child = fork();
  if (child == 0) {
    const int null = ::open("/dev/null", O_WRONLY);
    if (null >= 0) dup2(null, STDERR_FILENO);
    execl("/usr/bin/setpriv", "setpriv", "--reuid=65534", "--regid=65534", "--clear-groups",
          "/bin/sh", "-c", "exec 3<>\"$0\"", path.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  int status = 0;
  waitpid(child, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

std::size_t occurrences(const std::string& text, const std::string& what) {
  std::size_t count = 0;
  for (auto at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++count;
  return count;
}

// A directory nobody can work in: the state dir and the token file, owned by 65534.
struct NobodyDir {
  TempDir dir{"magcald-nobody"};
  fs::path state = dir.path() / "state";
  NobodyDir() {
    fs::permissions(dir.path(), fs::perms(0755));
    fs::create_directory(state);
    EXPECT_EQ(::chown(state.c_str(), kNobody, kNobody), 0);
  }
  fs::path token_file(const std::string& text, mode_t mode) {
    const fs::path path = dir.path() / "token";
    fs::remove(path);
    std::ofstream(path) << text;
    EXPECT_EQ(::chown(path.c_str(), kNobody, kNobody), 0);
    EXPECT_EQ(::chmod(path.c_str(), mode), 0);
    return path;
  }
};

}  // namespace

TEST(Lifecycle, APortHeldByAnotherProcessIsWaitedForAndOpenedWhenFree) {
  PtyPair pty;
  DaemonConfig first_config;
  first_config.args = {"--device", pty.slave_path(), "--format", "binary"};
  DaemonProcess first(first_config);
  first.start();
  ASSERT_TRUE(first.wait_healthy()) << first.log_text();
  ASSERT_TRUE(wait_until([&] { return connected(first); }, 10s)) << first.log_text();

  DaemonConfig second_config;
  second_config.args = {"--device", pty.slave_path(),  "--format",
                        "binary",   "--reconnect-max", "0.2"};
  DaemonProcess second(second_config);
  second.start();
  ASSERT_TRUE(second.wait_healthy()) << "a busy port must not end the daemon (systemd would "
                                        "restart it in a loop)\n"
                                     << second.log_text();
  // Without CAP_SYS_ADMIN (a DynamicUser, or the user namespace of CI's arm64 stage) the first
  // daemon's TIOCEXCL refuses the open ("in exclusive use by another process"); root passes it
  // and meets the lock ("in use by another process").
  EXPECT_TRUE(wait_until(
      [&] { return device_error(second).find("use by another process") != std::string::npos; },
      10s))
      << device_error(second);
  EXPECT_FALSE(connected(second));

  first.send_signal(SIGTERM);
  const auto first_exit = first.wait_exit(10s);
  ASSERT_TRUE(first_exit);
  EXPECT_EQ(exit_code(*first_exit), 0);
  EXPECT_TRUE(wait_until([&] { return connected(second); }, 10s)) << second.log_text();
  Bridge bridge;
  bridge.send(pty, 50);
  EXPECT_TRUE(wait_until([&] { return second.status()["counters"]["frames_ok"] == 50; }, 10s))
      << second.status().dump();
}

TEST(Lifecycle, APtyIsOpenableByOthersAfterTheDaemonStops) {
  // The pty master stays open (the bridge stays plugged in): the tty outlives the daemon, and
  // with it any TIOCEXCL the daemon left set.
  PtyPair pty;
  ASSERT_EQ(::chmod(pty.slave_path().c_str(), 0666), 0);
  ASSERT_EQ(open_as_nobody(pty.slave_path()), 0) << "the test cannot open the pty at all";
  DaemonConfig config;
  config.args = {"--device", pty.slave_path(), "--format", "binary"};
  DaemonProcess daemon(config);
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  ASSERT_TRUE(wait_until([&] { return connected(daemon); }, 10s)) << daemon.log_text();
  // Positive control: while the daemon has it, the port is exclusive.
  EXPECT_NE(open_as_nobody(pty.slave_path()), 0) << "TIOCEXCL is not in effect";

  daemon.send_signal(SIGTERM);
  const auto status = daemon.wait_exit(10s);
  ASSERT_TRUE(status);
  EXPECT_EQ(exit_code(*status), 0);
  EXPECT_EQ(open_as_nobody(pty.slave_path()), 0) << "the daemon left the tty exclusive (EBUSY)";
}

TEST(Lifecycle, AnAddressInUseIsReportedOnceAndExitsOne) {
  const int holder = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  ASSERT_GE(holder, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(::bind(holder, reinterpret_cast<sockaddr*>(&address), sizeof address), 0);
  ASSERT_EQ(::listen(holder, 1), 0);
  socklen_t length = sizeof address;
  ASSERT_EQ(::getsockname(holder, reinterpret_cast<sockaddr*>(&address), &length), 0);
  const std::string listen = "127.0.0.1:" + std::to_string(ntohs(address.sin_port));

  DaemonConfig config;
  config.add_listen = false;
  config.args = {"--device", "sim", "--listen", listen};
  DaemonProcess daemon(config);
  daemon.start();
  const auto status = daemon.wait_exit(10s);
  ::close(holder);
  ASSERT_TRUE(status) << daemon.log_text();
  EXPECT_EQ(exit_code(*status), 1);
  const std::string log = daemon.log_text();
  EXPECT_EQ(occurrences(log, "cannot listen on " + listen), 1U) << log;
  EXPECT_NE(log.find("in use"), std::string::npos) << log;
}

TEST(Lifecycle, SignalsAUserMaySendLeaveTheDaemonServingAndTheSessionIntact) {
  PtyPair pty;
  DaemonConfig config;
  config.args = {"--device", pty.slave_path(), "--format", "binary"};
  DaemonProcess daemon(config);
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  ASSERT_TRUE(wait_until([&] { return connected(daemon); }, 10s));
  const auto started = daemon.post("/start", R"({"label":"signals"})");
  ASSERT_EQ(started.status, 201) << started.body;
  const std::string id = started.json()["id"];
  Bridge bridge;
  std::uint64_t sent = 0;
  for (const int signal_number : {SIGHUP, SIGUSR1, SIGUSR2, SIGALRM, SIGPIPE}) {
    bridge.send(pty, 20);
    sent += 20;
    ASSERT_TRUE(wait_until([&] { return session_samples(daemon) == sent; }, 10s))
        << sigabbrev_np(signal_number) << ": " << daemon.status().dump();
    daemon.send_signal(signal_number);
    // The daemon handles the signal on its event loop; it is still the same process, serving,
    // with the same session collecting, and it still takes samples after it.
    bridge.send(pty, 20);
    sent += 20;
    ASSERT_TRUE(wait_until([&] { return session_samples(daemon) == sent; }, 10s))
        << "after SIG" << sigabbrev_np(signal_number) << ": " << daemon.log_text();
    ASSERT_TRUE(daemon.running()) << sigabbrev_np(signal_number);
    const json status = daemon.status();
    EXPECT_EQ(status["session"]["id"], id);
    EXPECT_EQ(status["session"]["state"], "collecting");
  }
  daemon.send_signal(SIGTERM);
  const auto status = daemon.wait_exit(10s);
  ASSERT_TRUE(status);
  EXPECT_EQ(exit_code(*status), 0) << daemon.log_text();
}

TEST(Lifecycle, SighupReloadsTheTokenAndTheLogLevelAndABadTokenFileKeepsTheOld) {
  NobodyDir nobody;
  const fs::path token = nobody.token_file("alpha-token\n", 0600);
  const fs::path conf = nobody.dir.path() / "magcald.conf";
  std::ofstream(conf) << "log-level = info\ntoken-file = " << token.string() << "\n";
  DaemonConfig config;
  config.state_dir = nobody.state;
  config.command_prefix = kAsNobody;
  config.args = {"--device", "sim", "--config", conf.string()};
  DaemonProcess daemon(config);
  daemon.set_token("alpha-token");
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  EXPECT_EQ(http_get(daemon.port(), "/status", std::string("alpha-token")).status, 200);

  // A new token and a quieter log level.
  nobody.token_file("beta-token\n", 0600);
  std::ofstream(conf) << "log-level = warning\ntoken-file = " << token.string() << "\n";
  daemon.send_signal(SIGHUP);
  EXPECT_TRUE(wait_until(
      [&] { return http_get(daemon.port(), "/status", std::string("beta-token")).status == 200; },
      10s))
      << daemon.log_text();
  EXPECT_EQ(http_get(daemon.port(), "/status", std::string("alpha-token")).status, 401);
  // SIGUSR1 is noted at notice level, which the reloaded level (warning) no longer prints; a
  // reload back to info marks the point by which SIGUSR1 has been handled (signals are handled
  // in order on the event loop).
  const std::size_t before = occurrences(daemon.log_text(), "SIGUSR1");
  daemon.send_signal(SIGUSR1);
  std::ofstream(conf) << "log-level = info\ntoken-file = " << token.string() << "\n";
  daemon.send_signal(SIGHUP);
  EXPECT_TRUE(wait_until(
      [&] { return daemon.log_text().find("reloaded: log level info") != std::string::npos; }, 10s))
      << daemon.log_text();
  EXPECT_EQ(occurrences(daemon.log_text(), "SIGUSR1"), before) << daemon.log_text();

  // A token file others may write is refused on reload too: the old token stays.
  nobody.token_file("gamma-token\n", 0620);
  daemon.send_signal(SIGHUP);
  EXPECT_TRUE(wait_until(
      [&] { return daemon.log_text().find("writable by group or others") != std::string::npos; },
      10s))
      << daemon.log_text();
  EXPECT_EQ(http_get(daemon.port(), "/status", std::string("beta-token")).status, 200);
  EXPECT_EQ(http_get(daemon.port(), "/status", std::string("gamma-token")).status, 401);
  ASSERT_TRUE(daemon.running());
}

namespace {
// The acceptance check `name` of a /fit reply, or null.
json check_named(const json& fit, const std::string& name) {
  for (const json& check : fit["acceptance"]["checks"])
    if (check["name"] == name) return check;
  return nullptr;
}
}  // namespace

TEST(Lifecycle, SighupAppliesTheLimitsAndTheHookAndNamesEveryChangedKeyThatTakesARestart) {
  TempDir dir("magcald-reload");
  const fs::path conf = dir.path() / "magcald.conf", hook = dir.path() / "hook.sh",
                 seen = dir.path() / "seen";
  // Renamed into place, so `seen` is whole once it exists.
  std::ofstream(hook) << "#!/bin/sh\ncp \"$1\" " << seen.string() << ".part && mv " << seen.string()
                      << ".part " << seen.string() << "\n";
  fs::permissions(hook, fs::perms::owner_all);
  std::ofstream(conf) << "stale-after = 2\n[acceptance]\nb_stddev_max = 0.5\n";
  DaemonConfig config;
  config.args = {"--device", "sim:rate=500,seed=5", "--config", conf.string()};
  DaemonProcess daemon(config);
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  ASSERT_EQ(daemon.post("/start", R"({"max_samples": 1000})").status, 201);
  ASSERT_TRUE(wait_until([&] { return daemon.status().value("state", "") == "stopped"; }, 60s));
  const auto before = daemon.post("/fit");
  ASSERT_EQ(before.status, 200) << before.body;
  EXPECT_EQ(check_named(before.json(), "b_stddev_max")["limit"], 0.5) << before.body;

  // A stricter limit and a hook, which apply at once; a chip, a unit and a stale time, which
  // take a restart.
  std::ofstream(conf) << "chip = qmc5883l\nunits = gauss\nstale-after = 5\non-result = "
                      << hook.string() << "\non-result-timeout = 3\n[acceptance]\n"
                      << "b_stddev_max = 0.001\n";
  daemon.send_signal(SIGHUP);
  ASSERT_TRUE(
      wait_until([&] { return daemon.log_text().find("reloaded: ") != std::string::npos; }, 10s))
      << daemon.log_text();
  const std::string log = daemon.log_text();
  EXPECT_NE(log.find("reloaded: log level info; applied on-result, on-result-timeout, "
                     "[acceptance]"),
            std::string::npos)
      << log;
  EXPECT_EQ(occurrences(log, "take a restart"), 1u) << log;
  EXPECT_NE(log.find("reload: chip, units, stale-after changed and take a restart"),
            std::string::npos)
      << log;
  const auto after = daemon.post("/fit");
  ASSERT_EQ(after.status, 200) << after.body;
  EXPECT_EQ(check_named(after.json(), "b_stddev_max")["limit"], 0.001) << after.body;
  EXPECT_EQ(after.json()["units"], "uT");  // units wait for the restart
  EXPECT_TRUE(wait_until([&] { return fs::exists(seen); }, 30s)) << daemon.log_text();
  EXPECT_EQ(json::parse(std::ifstream(seen))["result_seq"], 2);

  // A reload with nothing new applies nothing, and still names what waits for a restart.
  daemon.send_signal(SIGHUP);
  ASSERT_TRUE(wait_until([&] { return occurrences(daemon.log_text(), "reloaded: ") == 2; }, 10s))
      << daemon.log_text();
  EXPECT_NE(daemon.log_text().find("reloaded: log level info; no other change"), std::string::npos)
      << daemon.log_text();
  EXPECT_EQ(occurrences(daemon.log_text(), "stale-after changed and take a restart"), 2u);
  ASSERT_TRUE(daemon.running());
}

TEST(Lifecycle, ATokenFileIsTrimmedRefusedWhenOthersMayWriteItAndWarnedWhenTheyMayRead) {
  NobodyDir nobody;
  struct Case {
    std::string_view text;  // NULs included
    mode_t mode;
    bool starts;
    const char* log;  // what the log must say
  };
  const Case cases[] = {
      {"  \tspaced-token \r\n", 0600, true, nullptr},
      {"spaced-token\n", 0620, false, "writable by group or others"},
      {"spaced-token\n", 0602, false, "writable by group or others"},
      // The advice ends with what works for a service user: 0600 alone would lead to the refusal
      // of a file that user cannot open (the case below).
      {"spaced-token\n", 0640, true, "token-credential in magcald.conf"},
      {"   \n", 0600, false, "no token"},
      {"two words\n", 0600, false, "space or control character"},
      // Bytes an editor shows as nothing, or as a letter a client may send another way.
      {"\xEF\xBB\xBFspaced-token\n", 0600, false,
       " starts with a UTF-8 byte-order mark (0xEF 0xBB 0xBF), which an editor does not show"},
      {"  spaced-t\xC3\xB6ken\n", 0600, false, ": byte 11 of the first line is 0xC3, not ASCII"},
      // Notepad's "Unicode": every ASCII letter followed by a NUL.
      {"\xFF\xFEs\0p\0a\0c\0e\0d\0\n\0"sv, 0600, false,
       " starts with a UTF-16 little-endian byte-order mark (0xFF 0xFE)"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE("token file '" + std::string(c.text) + "' mode " + std::to_string(c.mode));
    const fs::path token = nobody.token_file(std::string(c.text), c.mode);
    DaemonConfig config;
    config.state_dir = nobody.state;
    config.command_prefix = kAsNobody;
    config.args = {"--device", "sim", "--token-file", token.string()};
    DaemonProcess daemon(config);
    daemon.set_token("spaced-token");
    daemon.start();
    if (c.starts) {
      ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
      EXPECT_EQ(http_get(daemon.port(), "/status", std::string("spaced-token")).status, 200);
      EXPECT_EQ(http_get(daemon.port(), "/status", std::string("spaced-tokenx")).status, 401);
      daemon.send_signal(SIGTERM);
      ASSERT_TRUE(daemon.wait_exit(10s));
    } else {
      const auto status = daemon.wait_exit(10s);
      ASSERT_TRUE(status) << daemon.log_text();
      EXPECT_EQ(exit_code(*status), 2);
    }
    if (c.log != nullptr)
      EXPECT_NE(daemon.log_text().find(c.log), std::string::npos) << daemon.log_text();
    else
      EXPECT_EQ(daemon.log_text().find("token file"), std::string::npos) << daemon.log_text();
  }
}

// A secret made the usual way (root's, mode 0600) is one a service user cannot open; the packaged
// unit's DynamicUser= is such a user. The refusal names what works: a systemd credential.
TEST(Lifecycle, ARootOnlyTokenFileIsRefusedWithTheCredentialAsTheWayOut) {
  NobodyDir nobody;
  const fs::path token = nobody.token_file("root-token\n", 0600);
  ASSERT_EQ(::chown(token.c_str(), 0, 0), 0);
  DaemonConfig config;
  config.state_dir = nobody.state;
  config.command_prefix = kAsNobody;
  config.args = {"--device", "sim", "--token-file", token.string()};
  DaemonProcess daemon(config);
  daemon.start();
  const auto status = daemon.wait_exit(10s);
  ASSERT_TRUE(status) << daemon.log_text();
  EXPECT_EQ(exit_code(*status), 2);
  const std::string log = daemon.log_text();
  EXPECT_NE(log.find("Permission denied"), std::string::npos) << log;
  EXPECT_NE(log.find("uid 65534"), std::string::npos) << log;
  EXPECT_NE(log.find("LoadCredential="), std::string::npos) << log;
  EXPECT_NE(log.find("token-credential"), std::string::npos) << log;
}

// The credential as systemd passes it: a read-only copy in $CREDENTIALS_DIRECTORY that only the
// service's user may read. Its group bits (an ACL's mask, when systemd grants access by ACL) draw
// no warning; a credential systemd did not pass, or no credentials directory, refuses the start
// naming the unit setting that passes it.
TEST(Lifecycle, ATokenCredentialIsReadFromTheCredentialsDirectoryAndItsAbsenceNamesTheUnitSetting) {
  NobodyDir nobody;
  const fs::path credentials = nobody.dir.path() / "credentials";
  fs::create_directory(credentials);
  std::ofstream(credentials / "magcal-token") << "credential-token\n";
  ASSERT_EQ(::chown((credentials / "magcal-token").c_str(), kNobody, kNobody), 0);
  ASSERT_EQ(::chmod((credentials / "magcal-token").c_str(), 0440), 0);
  const std::string in_credentials = "CREDENTIALS_DIRECTORY=" + credentials.string();
  {
    DaemonConfig config;
    config.state_dir = nobody.state;
    config.command_prefix = kAsNobody;
    config.env = {in_credentials};
    config.args = {"--device", "sim", "--token-credential", "magcal-token"};
    DaemonProcess daemon(config);
    daemon.set_token("credential-token");
    daemon.start();
    ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
    EXPECT_EQ(http_get(daemon.port(), "/status", std::string("credential-token")).status, 200);
    EXPECT_EQ(http_get(daemon.port(), "/status").status, 401);
    EXPECT_EQ(daemon.log_text().find("token credential"), std::string::npos) << daemon.log_text();
    daemon.send_signal(SIGTERM);
    ASSERT_TRUE(daemon.wait_exit(10s));
  }
  struct Case {
    std::vector<std::string> env;
    std::vector<std::string> args;
    const char* log;
  };
  const Case cases[] = {
      {{in_credentials}, {"--token-credential", "other-token"}, "LoadCredential=other-token"},
      {{}, {"--token-credential", "magcal-token"}, "$CREDENTIALS_DIRECTORY is not set"},
      {{in_credentials}, {"--token-credential", "../token"}, "not a credential name"},
      {{in_credentials},
       {"--token-credential", "magcal-token", "--token-file",
        (credentials / "magcal-token").string()},
       "set one of them"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.log);
    DaemonConfig config;
    config.state_dir = nobody.state;
    config.command_prefix = kAsNobody;
    config.env = c.env;
    config.args = {"--device", "sim"};
    config.args.insert(config.args.end(), c.args.begin(), c.args.end());
    DaemonProcess daemon(config);
    daemon.start();
    const auto status = daemon.wait_exit(10s);
    ASSERT_TRUE(status) << daemon.log_text();
    EXPECT_EQ(exit_code(*status), 2);
    EXPECT_NE(daemon.log_text().find(c.log), std::string::npos) << daemon.log_text();
  }
}
