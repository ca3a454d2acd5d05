#include "daemon_harness.hpp"

#include "child_process.hpp"

#include <fcntl.h>
#include <pty.h>
#include <signal.h>
#include <sys/wait.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <regex>
#include <sstream>
#include <stdexcept>
#include <system_error>

#include <httplib.h>

namespace magcal::testing {

namespace fs = std::filesystem;

fs::path magcald_path() {
  return fs::path(MAGCALD_PATH);
}

namespace {

[[noreturn]] void throw_errno(const std::string& what) {
  throw std::system_error(errno, std::generic_category(), what);
}

std::string read_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

}  // namespace

PtyPair::PtyPair() {
  if (openpty(&master_fd_, &slave_fd_, nullptr, nullptr, nullptr) != 0) throw_errno("openpty");
  for (int fd : {master_fd_, slave_fd_}) {
    // Not inherited by the daemon: a child holding the master would keep the "cable" plugged in.
    fcntl(fd, F_SETFD, FD_CLOEXEC);
    struct termios tio {};
    if (tcgetattr(fd, &tio) != 0) throw_errno("tcgetattr");
    cfmakeraw(&tio);
    if (tcsetattr(fd, TCSANOW, &tio) != 0) throw_errno("tcsetattr");
  }
  char name[128] = {};
  if (ptsname_r(master_fd_, name, sizeof name) != 0) throw_errno("ptsname_r");
  slave_path_ = name;
}

PtyPair::~PtyPair() {
  close_master();
}

void PtyPair::write(const std::vector<std::uint8_t>& bytes) {
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(master_fd_, bytes.data() + done, bytes.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw_errno("write to pty master");
    }
    done += static_cast<std::size_t>(n);
  }
}

void PtyPair::write(const std::string& text) {
  write(std::vector<std::uint8_t>(text.begin(), text.end()));
}

void PtyPair::close_master() {
  if (slave_fd_ >= 0) ::close(slave_fd_);
  if (master_fd_ >= 0) ::close(master_fd_);
  slave_fd_ = master_fd_ = -1;
}

nlohmann::json HttpResult::json() const {
  return nlohmann::json::parse(body, nullptr, /*allow_exceptions=*/false);
}

namespace {

HttpResult to_result(const httplib::Result& response) {
  HttpResult result;
  if (!response) return result;
  result.status = response->status;
  result.body = response->body;
  result.content_type = response->get_header_value("Content-Type");
  for (const auto& [name, value] : response->headers) result.headers[name] = value;
  return result;
}

httplib::Headers auth_headers(const std::optional<std::string>& token) {
  httplib::Headers headers;
  if (token) headers.emplace("Authorization", "Bearer " + *token);
  return headers;
}

void configure(httplib::Client& client) {
  client.set_connection_timeout(std::chrono::seconds(5));
  client.set_read_timeout(std::chrono::seconds(60));  // a fit of many samples can take a while
  client.set_write_timeout(std::chrono::seconds(5));
}

}  // namespace

HttpResult http_get(int port, const std::string& path, const std::optional<std::string>& token) {
  httplib::Client client("127.0.0.1", port);
  configure(client);
  return to_result(client.Get(path.c_str(), auth_headers(token)));
}

HttpResult http_post(int port, const std::string& path, const std::string& body,
                     const std::optional<std::string>& token) {
  httplib::Client client("127.0.0.1", port);
  configure(client);
  return to_result(client.Post(path.c_str(), auth_headers(token), body, "application/json"));
}

DaemonProcess::DaemonProcess(DaemonConfig config) : config_(std::move(config)), work_("magcald") {
  state_dir_ = config_.state_dir.empty() ? work_.path() / "state" : config_.state_dir;
}

DaemonProcess::~DaemonProcess() {
  if (pid_ > 0) kill9();
}

fs::path DaemonProcess::log_path() const {
  return work_.path() / ("magcald-" + std::to_string(run_) + ".log");
}

std::string DaemonProcess::log_text() const {
  return read_file(log_path());
}

void DaemonProcess::start() {
  if (pid_ > 0) throw std::logic_error("DaemonProcess::start: already running");
  ++run_;
  port_ = 0;
  std::vector<std::string> argv_text = config_.command_prefix;
  argv_text.push_back(magcald_path().string());
  if (config_.add_state_dir)
    argv_text.insert(argv_text.end(), {"--state-dir", state_dir_.string()});
  if (config_.add_listen) argv_text.insert(argv_text.end(), {"--listen", "127.0.0.1:0"});
  argv_text.insert(argv_text.end(), config_.args.begin(), config_.args.end());
  std::vector<char*> argv;
  for (auto& arg : argv_text) argv.push_back(arg.data());
  argv.push_back(nullptr);
  const std::string log = log_path().string();
  std::vector<std::string> env = config_.env;

  require_main_thread("DaemonProcess::start");
  const pid_t parent = getpid();
  const pid_t child = fork();
  if (child < 0) throw_errno("fork");
  if (child == 0) {
    die_with_parent(parent);
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd >= 0) {
      dup2(fd, STDOUT_FILENO);
      dup2(fd, STDERR_FILENO);
    }
    // Only stdio reaches the daemon: no stray pty or socket of the test process.
    for (int other = 3; other < 1024; ++other) ::close(other);
    for (auto& entry : env) putenv(entry.data());
    execv(argv[0], argv.data());
    _exit(127);
  }
  pid_ = child;
}

bool DaemonProcess::wait_healthy(std::chrono::milliseconds timeout) {
  static const std::regex listening(R"(listening on http://[^ ]+:([0-9]+))");
  return wait_until(
             [&] {
               if (!running()) return true;  // ends the wait; checked below
               if (port_ == 0) {
                 std::smatch match;
                 const std::string text = log_text();
                 if (!std::regex_search(text, match, listening)) return false;
                 port_ = std::stoi(match[1].str());
               }
               return http_get(port_, "/health").status == 200;
             },
             timeout) &&
         pid_ > 0 && port_ != 0;
}

std::optional<int> DaemonProcess::wait_exit(std::chrono::milliseconds timeout) {
  if (pid_ <= 0) return std::nullopt;
  std::optional<int> status;
  wait_until(
      [&] {
        int wstatus = 0;
        const pid_t r = waitpid(pid_, &wstatus, WNOHANG);
        if (r == pid_) status = wstatus;
        return status.has_value();
      },
      timeout);
  if (status) pid_ = -1;
  return status;
}

void DaemonProcess::send_signal(int signal_number) {
  if (pid_ > 0) ::kill(pid_, signal_number);
}

void DaemonProcess::kill9() {
  if (pid_ <= 0) return;
  ::kill(pid_, SIGKILL);
  int wstatus = 0;
  waitpid(pid_, &wstatus, 0);
  pid_ = -1;
}

bool DaemonProcess::running() {
  if (pid_ <= 0) return false;
  int wstatus = 0;
  const pid_t r = waitpid(pid_, &wstatus, WNOHANG);
  if (r == pid_) {
    pid_ = -1;
    return false;
  }
  return true;
}

nlohmann::json DaemonProcess::status() const {
  const HttpResult r = get("/status");
  if (r.status != 200) return nullptr;
  return r.json();
}

std::size_t DaemonProcess::fd_count() const {
  std::size_t count = 0;
  for ([[maybe_unused]] const auto& entry :
       fs::directory_iterator("/proc/" + std::to_string(pid_) + "/fd"))
    ++count;
  return count;
}

std::size_t DaemonProcess::vm_rss_kb() const {
  std::istringstream in(read_file("/proc/" + std::to_string(pid_) + "/status"));
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("VmRSS:", 0) == 0) return std::stoul(line.substr(6));
  }
  return 0;
}

double DaemonProcess::cpu_seconds() const {
  // /proc/PID/stat: fields after the ")" of the command name; utime and stime are fields 14, 15.
  const std::string text = read_file("/proc/" + std::to_string(pid_) + "/stat");
  const auto close_paren = text.rfind(')');
  if (close_paren == std::string::npos) return 0;
  std::istringstream in(text.substr(close_paren + 2));
  std::string field;
  unsigned long long utime = 0, stime = 0;
  for (int index = 3; in >> field; ++index) {
    if (index == 14) utime = std::stoull(field);
    if (index == 15) {
      stime = std::stoull(field);
      break;
    }
  }
  return static_cast<double>(utime + stime) / static_cast<double>(sysconf(_SC_CLK_TCK));
}

std::uint64_t session_samples(const DaemonProcess& daemon) {
  const nlohmann::json status = daemon.status();
  if (!status.is_object() || !status["session"].is_object()) return 0;
  return status["session"]["samples"].get<std::uint64_t>();
}

bool connected(const DaemonProcess& daemon) {
  const nlohmann::json status = daemon.status();
  return status.is_object() && status["device"]["connected"] == true;
}

}  // namespace magcal::testing
