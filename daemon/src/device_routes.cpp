#include "device_routes.hpp"

#include <algorithm>
#include <cmath>

#include "api_errors.hpp"
#include "body_numbers.hpp"
#include "device_identity.hpp"
#include "log.hpp"
#include "storage.hpp"
#include "utc_time.hpp"

namespace magcal::daemon {

using nlohmann::json;
using protocol::AckStatus;
using web::Reply;

namespace {

std::string hex_bytes(const std::array<std::uint8_t, 3>& bytes) {
  static constexpr char kDigits[] = "0123456789abcdef";
  std::string out;
  for (std::uint8_t b : bytes) {
    out += kDigits[b >> 4];
    out += kDigits[b & 0x0F];
  }
  return out;
}

json axes(const std::array<std::int16_t, 3>& v) {
  return {{"x", v[0]}, {"y", v[1]}, {"z", v[2]}};
}

// A NAK as an HTTP reply: what the bridge refused, with its reason.
Reply nak_reply(const protocol::Ack& ack) {
  const std::string reason = protocol::to_string(ack.status);
  const std::string what = "the bridge refused " + protocol::command_name(ack.command) + ": ";
  switch (ack.status) {
    case AckStatus::not_supported:
      return api_error(501, ApiError::not_supported, what + reason);
    case AckStatus::unsupported_value:
      return api_error(400, ApiError::unsupported_value, what + reason);
    case AckStatus::no_sensor:
      return api_error(503, ApiError::no_sensor, what + "no sensor answers the bridge");
    default:
      return api_error(502, ApiError::bridge_error, what + reason);
  }
}

// What the chip can be set to, for a client's controls: the rates and range codes that
// protocol's tables (command.h) accept, so no second list of them exists.
json supported_json(protocol::Chip chip) {
  json rates = protocol::supported_rates_hz(chip);
  json ranges = json::array();
  for (const unsigned code : protocol::supported_gain_codes(chip)) {
    const auto range = protocol::range_gauss(chip, code);
    ranges.push_back({{"range", code}, {"range_ga", range ? json(*range) : json(nullptr)}});
  }
  return {{"rates_hz", std::move(rates)}, {"ranges", std::move(ranges)}};
}

}  // namespace

DeviceRoutes::DeviceRoutes(DeviceReader& device, SessionStore& store,
                           std::filesystem::path state_dir, WallClock now)
    : device_(device), store_(store), state_dir_(std::move(state_dir)), now_(std::move(now)) {
  {
    // At start, so a damaged file is set aside and logged now, not at some later request.
    std::lock_guard lock(mutex_);
    if (read_pending_locked()) write_pending_locked();
    if (const std::string latest = session_id(); !latest.empty()) session_tests_locked(latest);
  }
  store_.set_after_sync([this] { after_sync(); });
}

DeviceRoutes::~DeviceRoutes() {
  store_.set_after_sync({});
}

void DeviceRoutes::read_file_locked(SelfTests& tests, const std::filesystem::path& file) {
  if (tests.file_read) return;
  const storage::StateFileText read = storage::read_state_file(file);
  // In /status storage.unreadable while it cannot be read, as a file load left in place.
  const auto noted = unreadable_.find(file);
  if (noted != unreadable_.end() && (!read.error || *read.error != noted->second)) {
    store_.forget_unreadable(noted->second);
    unreadable_.erase(noted);
  }
  if (read.error) {
    log::warning("state dir: " + *read.error + "; self-tests are kept in memory and " +
                 file.filename().string() + " is not written until it can be read");
    store_.note_unreadable(*read.error);
    unreadable_[file] = *read.error;
    return;
  }
  tests.file_read = true;
  if (!read.text && !read.not_a_file) return;  // absent: nothing kept yet
  std::optional<json> list = read.text ? parse_self_tests(*read.text) : std::nullopt;
  json merged = json::array();
  std::size_t skipped = 0;
  for (std::size_t i = 0; list && i < list->size(); ++i) {
    if (const auto problem = self_test_problem((*list)[i])) {
      log::warning("state dir: " + file.string() + ": self-test " + std::to_string(i + 1) + " of " +
                   std::to_string(list->size()) + " skipped: " + *problem);
      ++skipped;
      continue;
    }
    merged.push_back((*list)[i]);
  }
  const bool valid = list.has_value();
  if (!valid || skipped > 0) {
    // StateDir::load set a file damaged by then aside; one damaged since, or with an entry
    // that is no self-test, is not written over either, kept for a person.
    log::warning("state dir: " + file.string() + " is damaged; set aside as " +
                 store_.set_aside(file) +
                 (valid ? ", its other self-tests are loaded" : ", its self-tests are not loaded"));
  }
  for (json& test : tests.list) merged.push_back(std::move(test));
  tests.list = std::move(merged);
}

DeviceRoutes::SelfTests& DeviceRoutes::session_tests_locked(const std::string& session_id) {
  SelfTests& tests = self_tests_[session_id];
  read_file_locked(tests, state_dir_.session_file(session_id, StateDir::kSelfTestFile).full());
  return tests;
}

bool DeviceRoutes::store_session_tests_locked(const std::string& session_id) {
  SelfTests& tests = session_tests_locked(session_id);
  if (!tests.file_read) return false;
  // Beside the session's samples and result: a rig records the health check with the
  // calibration.
  return store_.store_document(session_id, StateDir::kSelfTestFile, {{"self_tests", tests.list}});
}

bool DeviceRoutes::read_pending_locked() {
  if (pending_.file_read) return false;
  const std::size_t before = pending_.list.size();
  read_file_locked(pending_, state_dir_.root() / StateDir::kPendingSelfTestFile);
  // The file's entries come first: written by an earlier run of magcald.
  return pending_.file_read && settle_loaded_pending_locked(pending_.list.size() - before);
}

void DeviceRoutes::write_pending_locked() {
  read_pending_locked();
  if (!pending_.file_read) return;
  trim_pending_locked();
  // With the tests taken by a session whose selftest.json is not on disk yet.
  json list = pending_.list;
  for (const auto& [id, taken] : taken_unsaved_)
    for (const json& test : taken.tests) list.push_back(test);
  if (auto error = storage::write_file_atomic({state_dir_.root(), StateDir::kPendingSelfTestFile},
                                              json{{"self_tests", list}}.dump(2) + "\n"))
    log::warning("storage: the pending self-tests are kept in memory only: " + *error);
}

namespace {

// Why a pending self-test is not taken (its `not_taken`): the unit may not be the one tested.
constexpr const char* kRestarted =
    "magcald restarted after it: the unit on the bridge may be another now";
constexpr const char* kDisconnected =
    "the device disconnected after it: the unit on the bridge may be another now";
constexpr const char* kSensorLost =
    "the bridge lost its sensor after it: the unit on the bridge may be another now";

const std::string& silent_reason() {
  static const std::string why = "the bridge went silent after it (nothing for over " +
                                 std::to_string(DeviceReader::kSilentAfter.count()) +
                                 " ms): the unit on the bridge may be another now";
  return why;
}

bool marked(const json& test) {
  return test.contains("not_taken");
}

}  // namespace

bool DeviceRoutes::settle_loaded_pending_locked(std::size_t loaded) {
  json kept = json::array();
  bool changed = false;
  std::size_t index = 0;
  for (json& test : pending_.list) {
    const json taken_by = test.value("session_id", json());
    if (index++ >= loaded) {
      kept.push_back(std::move(test));
    } else if (taken_by.is_string() && !taken_by.get<std::string>().empty()) {
      // Taken before the restart: on disk with its session, or only here.
      const std::string id = taken_by.get<std::string>();
      const SelfTests* session = store_.session_json(id) ? &session_tests_locked(id) : nullptr;
      if (session != nullptr && session->file_read &&
          std::find(session->list.begin(), session->list.end(), test) != session->list.end()) {
        changed = true;
        continue;
      }
      test["session_id"] = nullptr;
      test["not_taken"] = "magcald stopped before session " + id +
                          "'s selftest.json held it, and the unit on the bridge may be another "
                          "now";
      changed = true;
      kept.push_back(std::move(test));
    } else {
      if (!marked(test)) {
        test["not_taken"] = kRestarted;
        changed = true;
      }
      kept.push_back(std::move(test));
    }
  }
  pending_.list = std::move(kept);
  return changed;
}

bool DeviceRoutes::expire_pending_locked() {
  const std::optional<UnitEpoch> now_epoch = device_.unit_epoch();
  // In whole milliseconds, as `at` is written: the bound then holds to the millisecond.
  const auto now = std::chrono::floor<std::chrono::milliseconds>(now_());
  bool changed = false;
  for (json& test : pending_.list) {
    if (marked(test)) continue;
    std::string why;
    if (!now_epoch || !pending_epoch_ || now_epoch->connection != pending_epoch_->connection) {
      why = kDisconnected;
    } else if (now_epoch->sensor_losses != pending_epoch_->sensor_losses) {
      why = kSensorLost;
    } else if (now_epoch->silences != pending_epoch_->silences) {
      why = silent_reason();
    } else {
      // A time ahead of now (the clock was set back) cannot be told from an old one either.
      const auto at = parse_utc_iso8601(test.value("at", std::string()));
      if (!at || now - *at > kPendingSelfTestMaxAge || *at - now > std::chrono::minutes(1))
        why = "run more than " + std::to_string(kPendingSelfTestMaxAge.count()) +
              " minutes before: a session takes a self-test run at most " +
              std::to_string(kPendingSelfTestMaxAge.count()) +
              " minutes before its start; run it again";
    }
    if (why.empty()) continue;
    log::info("self-test: the pending self-test run at " + test.value("at", std::string("?")) +
              " is not taken: " + why);
    test["not_taken"] = why;
    changed = true;
  }
  return changed;
}

void DeviceRoutes::trim_pending_locked() {
  if (pending_.list.size() <= kMaxPendingSelfTests) return;
  const std::size_t dropped = pending_.list.size() - kMaxPendingSelfTests;
  pending_.list.erase(pending_.list.begin(),
                      pending_.list.begin() + static_cast<std::ptrdiff_t>(dropped));
  log::info("self-test: " + std::to_string(dropped) + " older pending self-test" +
            (dropped == 1 ? "" : "s") + " dropped: the newest " +
            std::to_string(kMaxPendingSelfTests) + " are kept");
}

void DeviceRoutes::after_sync() {
  std::lock_guard lock(mutex_);
  if (taken_unsaved_.empty()) return;
  bool saved = false;
  for (auto it = taken_unsaved_.begin(); it != taken_unsaved_.end();) {
    if (!it->second.handed) it->second.handed = store_session_tests_locked(it->first);
    if (it->second.handed && !store_.document_unsaved(it->first, StateDir::kSelfTestFile)) {
      it = taken_unsaved_.erase(it);
      saved = true;
    } else {
      ++it;
    }
  }
  if (saved) write_pending_locked();
}

void DeviceRoutes::session_started(const json& session) {
  if (!session.is_object() || !session.contains("id") || !session["id"].is_string()) return;
  const std::string id = session["id"].get<std::string>();
  const json bridge = session.value("bridge", json());
  {
    std::lock_guard lock(mutex_);
    const bool expired = expire_pending_locked();
    json rest = json::array();
    Taken taken;
    SelfTests& tests = session_tests_locked(id);
    for (json& test : pending_.list) {
      // A test of another bridge waits for a session of that one.
      if (marked(test) || test.value("bridge", json()) != bridge) {
        rest.push_back(std::move(test));
        continue;
      }
      test["session_id"] = id;
      tests.list.push_back(test);
      taken.tests.push_back(std::move(test));
    }
    pending_.list = std::move(rest);
    const std::size_t count = taken.tests.size();
    if (count > 0) {
      log::info("self-test: session " + id + " takes " + std::to_string(count) +
                " pending self-test" + (count == 1 ? "" : "s"));
      // On disk with the session (its session.json first) before it leaves the pending file,
      // so a crash between the two writes keeps it twice rather than not at all.
      taken.handed = store_session_tests_locked(id);
      if (!taken.handed || store_.document_unsaved(id, StateDir::kSelfTestFile))
        taken_unsaved_[id] = std::move(taken);
    }
    if (count > 0 || expired) write_pending_locked();
  }
  // Its session.json, then its selftest.json; after_sync drops the tests from the pending file.
  store_.sync();
}

std::optional<std::string> DeviceRoutes::commands_unavailable_reason() const {
  const protocol::Format format =
      protocol::parse_format(device_.status().format).value_or(protocol::Format::automatic);
  if (format == protocol::Format::ascii || format == protocol::Format::motioncal)
    return std::string("the device sends ") + protocol::to_string(format) +
           " text: it has no commands (binary bridges only)";
  if (device_.commands_unanswered() && !device_.identity())
    return std::string("the bridge did not answer identify: its firmware has no commands");
  return std::nullopt;
}

std::optional<Reply> DeviceRoutes::commands_unavailable() const {
  if (auto reason = commands_unavailable_reason())
    return api_error(501, ApiError::not_supported, *reason);
  return std::nullopt;
}

std::optional<Reply> DeviceRoutes::ask(protocol::Command command, std::vector<std::uint8_t> args,
                                       CommandResult& result) {
  auto future = device_.send_command(command, std::move(args), kCommandTimeout);
  // The reader always completes it (answer, timeout, disconnect, stop); the margin covers a busy
  // I/O thread, and a future never completed is a timeout too.
  if (future.wait_for(kCommandTimeout + std::chrono::seconds(2)) != std::future_status::ready)
    return api_error(504, ApiError::bridge_timeout, "the bridge did not answer in time");
  result = future.get();
  const std::string name = protocol::command_name(static_cast<std::uint8_t>(command));
  switch (result.outcome) {
    case CommandResult::Outcome::disconnected:
      return api_error(503, ApiError::device_unavailable, "the device is not connected");
    case CommandResult::Outcome::stopping:
      return api_error(
          503, ApiError::device_unavailable,
          "magcald is stopping: the device is closed and " + name + " was not answered");
    case CommandResult::Outcome::timeout:
      return api_error(504, ApiError::bridge_timeout,
                       "the bridge did not answer " + name + " within " +
                           std::to_string(kCommandTimeout.count()) + " ms");
    case CommandResult::Outcome::answered:
      break;
  }
  if (!result.ack->ok()) return nak_reply(*result.ack);
  return std::nullopt;
}

json DeviceRoutes::device_json(const protocol::BridgeIdentity& id) const {
  json out = {
      {"firmware", std::to_string(id.firmware_major) + "." + std::to_string(id.firmware_minor)},
      {"chip", id.chip ? json(protocol::to_string(*id.chip)) : json("none")},
      {"chip_id", hex_bytes(id.chip_id_bytes)},
      {"rate_hz", id.rate_hz},
      {"range", id.gain_code},
      {"streaming", id.streaming}};
  if (id.chip) {
    const auto range = protocol::range_gauss(*id.chip, id.gain_code);
    out["range_ga"] = range ? json(*range) : json(nullptr);
    const auto lsb = protocol::lsb_per_gauss(*id.chip, static_cast<std::uint8_t>(id.gain_code));
    out["lsb_per_gauss"] = lsb ? json(*lsb) : json(nullptr);
    // A simulator paced at a rate no chip has (tests run at 500 Hz for speed): said as such, so
    // a rate outside `supported` is never passed off as the chip's.
    if (simulator_rate_hz_) {
      const double rate = simulator_rate_hz_();
      const bool chips =
          rate == std::floor(rate) && rate >= 0 && rate <= 255 &&
          magcal_rate_supported(protocol::chip_id(*id.chip), static_cast<unsigned>(rate)) != 0;
      if (!chips) {
        out["rate_hz"] = rate;
        out["simulated_rate"] = true;
      }
    }
  }
  return out;
}

json DeviceRoutes::status_json(bool commands_unavailable) const {
  if (commands_unavailable) return nullptr;
  const auto id = device_.identity();
  return id ? device_json(*id) : json(nullptr);
}

std::string DeviceRoutes::session_id() const {
  const json session = store_.status_json()["session"];
  return session.is_object() ? session.value("id", std::string()) : std::string();
}

Reply DeviceRoutes::device() {
  if (auto error = commands_unavailable()) return *error;
  CommandResult result;
  if (auto error = ask(protocol::Command::identify, {}, result)) return *error;
  const auto id = protocol::parse_identity(*result.ack);
  if (!id)
    return api_error(502, ApiError::bridge_error, "the bridge's identify answer is malformed");
  json out = device_json(*id);
  out["round_trip_ms"] = std::round(result.round_trip_ms * 100) / 100;
  out["supported"] = id->chip ? supported_json(*id->chip) : json(nullptr);
  json changes = json::array();
  for (const GainChange& change : device_.gain_changes())
    changes.push_back({{"at", change.at_utc},
                       {"session_samples",
                        change.session_samples ? json(*change.session_samples) : json(nullptr)},
                       {"from", change.from},
                       {"to", change.to}});
  out["gain_changes"] = std::move(changes);
  {
    std::lock_guard lock(mutex_);
    if (expire_pending_locked()) write_pending_locked();
    const std::string session = session_id();
    out["self_tests"] = session.empty() ? json::array() : session_tests_locked(session).list;
    out["pending_self_tests"] = pending_.list;
  }
  return json_reply(200, std::move(out));
}

Reply DeviceRoutes::configure(const json& body) {
  if (!body.is_object())
    return api_error(400, ApiError::bad_request,
                     R"(the body must be a JSON object, e.g. {"rate_hz": 160})");
  // Each value as the command's one argument byte: a whole number (is_whole_number), in
  // 0..255. Whether the chip has it is asked of protocol's tables after identify.
  std::map<std::string, std::uint8_t> values;
  for (const auto& [key, value] : body.items()) {
    if (key != "rate_hz" && key != "range")
      return api_error(400, ApiError::bad_request, "unknown field '" + key + "'");
    if (!value.is_number())
      return api_error(400, ApiError::bad_request, key + " must be a number, not " + value.dump());
    if (!is_whole_number(value))
      return api_error(400, ApiError::bad_request,
                       key + " must be a whole number, not " + value.dump());
    const double number = value.get<double>();
    if (number < 0 || number > 255)
      return api_error(400, ApiError::bad_request,
                       key + " " + value.dump() + " is out of range 0..255 (one byte)");
    values[key] = static_cast<std::uint8_t>(number);
  }
  if (values.empty()) return api_error(400, ApiError::bad_request, "give rate_hz, range or both");
  if (auto error = commands_unavailable()) return *error;
  // A session's samples must come from one configuration: change it between sessions.
  if (store_.state() == SessionState::collecting)
    return api_error(409, ApiError::collecting, "a session is collecting; POST /stop first");
  CommandResult result;
  if (auto error = ask(protocol::Command::identify, {}, result)) return *error;
  const auto id = protocol::parse_identity(*result.ack);
  if (!id || !id->chip) return api_error(503, ApiError::no_sensor, "no sensor answers the bridge");
  const std::uint8_t chip = protocol::chip_id(*id->chip);
  const std::string chip_name = protocol::to_string(*id->chip);
  const auto rate = values.find("rate_hz");
  const auto range = values.find("range");
  if (rate != values.end() && !magcal_rate_supported(chip, rate->second))
    return api_error(400, ApiError::unsupported_value,
                     "the " + chip_name + " has no rate of " + std::to_string(rate->second) +
                         " Hz (" + protocol::supported_rates_text(*id->chip) + ")");
  if (range != values.end() && !magcal_gain_supported(chip, range->second))
    return api_error(400, ApiError::unsupported_value,
                     "the " + chip_name + " has no range code " + std::to_string(range->second) +
                         " (" + protocol::supported_gain_codes_text(*id->chip) + ")");
  if (rate != values.end()) {
    if (auto error = ask(protocol::Command::set_rate, {rate->second}, result)) return *error;
  }
  if (range != values.end()) {
    if (auto error = ask(protocol::Command::set_range, {range->second}, result)) return *error;
  }
  log::info("device: configured " + body.dump());
  return device();
}

json DeviceRoutes::self_test_status_json() const {
  std::lock_guard lock(mutex_);
  return {{"running", self_tests_running_.load() > 0}, {"latest", latest_self_test_}};
}

Reply DeviceRoutes::self_test() {
  // Counted from the request: one waiting behind other commands is running for its client.
  ++self_tests_running_;
  struct Done {
    std::atomic<int>& running;
    ~Done() { --running; }
  } done{self_tests_running_};
  if (auto error = commands_unavailable()) return *error;
  if (const auto id = device_.identity(); id && id->chip == protocol::Chip::qmc5883l)
    return api_error(501, ApiError::not_supported,
                     "the qmc5883l has no self-test (no bias straps)");
  // The unit answering: a test is of it only while this epoch lasts.
  const std::optional<UnitEpoch> epoch = device_.unit_epoch();
  CommandResult result;
  if (auto error = ask(protocol::Command::self_test, {}, result)) return *error;
  const auto reading = protocol::parse_self_test(*result.ack);
  if (!reading)
    return api_error(502, ApiError::bridge_error, "the bridge's self-test answer is malformed");
  const protocol::SelfTestJudgement judgement = protocol::judge_self_test(*reading);
  // Filed under the session only while it collects: one run between sessions tests the unit
  // about to be calibrated, not the one before it.
  const json status = store_.status_json();
  const std::string session = status.value("state", std::string()) == "collecting"
                                  ? status["session"].value("id", std::string())
                                  : std::string();
  json out = {{"chip", "hmc5883l"},
              {"at", utc_iso8601_ms(now_())},
              {"session_id", session.empty() ? json(nullptr) : json(session)},
              {"bridge", device_identity_json(identify_device(device_.status().path, "/", "/"))},
              {"gain_code", reading->gain_code},
              {"positive_bias", axes(reading->positive)},
              {"negative_bias", axes(reading->negative)},
              {"limits",
               {{"low", judgement.low},
                {"high", judgement.high},
                {"units", "counts"},
                {"source",
                 "HMC5883L datasheet, Self Test Operation: 243..575 at gain 5, scaled "
                 "with the gain"}}},
              {"pass", judgement.pass},
              {"reasons", judgement.reasons},
              {"round_trip_ms", std::round(result.round_trip_ms * 100) / 100}};
  log::info(std::string("self-test ") + (judgement.pass ? "passed" : "FAILED") +
            (judgement.reasons.empty() ? "" : ": " + judgement.reasons.front()) +
            (session.empty() ? ", pending for the next session" : ", session " + session));
  std::lock_guard lock(mutex_);
  if (session.empty()) {
    expire_pending_locked();  // the tests of a unit before this one
    pending_epoch_ = epoch;
    pending_.list.push_back(out);
    expire_pending_locked();  // this one too when the unit went away during it
    trim_pending_locked();
    out = pending_.list.back();
    write_pending_locked();
  } else {
    session_tests_locked(session).list.push_back(out);
    store_session_tests_locked(session);
  }
  latest_self_test_ = {{"at", out["at"]}, {"pass", out["pass"]}, {"session_id", out["session_id"]}};
  return json_reply(200, std::move(out));
}

}  // namespace magcal::daemon
