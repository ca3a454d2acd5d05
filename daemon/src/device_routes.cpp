#include "device_routes.hpp"

#include <cmath>

#include "api_errors.hpp"
#include "log.hpp"
#include "utc_time.hpp"

namespace magcal::daemon {

using nlohmann::json;
using protocol::AckStatus;
using web::Reply;

namespace {

Reply json_reply(int status, json body) {
  Reply reply;
  reply.status = status;
  reply.body = std::move(body);
  return reply;
}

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

DeviceRoutes::DeviceRoutes(DeviceReader& device, SessionStore& store)
    : device_(device), store_(store) {}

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
                       {"session_samples", change.session_samples},
                       {"from", change.from},
                       {"to", change.to}});
  out["gain_changes"] = std::move(changes);
  {
    std::lock_guard lock(mutex_);
    const auto found = self_tests_.find(session_id());
    out["self_tests"] = found == self_tests_.end() ? json::array() : found->second;
  }
  return json_reply(200, std::move(out));
}

Reply DeviceRoutes::configure(const json& body) {
  if (!body.is_object())
    return api_error(400, ApiError::bad_request,
                     R"(the body must be a JSON object, e.g. {"rate_hz": 160})");
  for (const auto& [key, value] : body.items()) {
    if (key != "rate_hz" && key != "range")
      return api_error(400, ApiError::bad_request, "unknown field '" + key + "'");
    if (!value.is_number_unsigned() || value.get<std::uint64_t>() > 255)
      return api_error(400, ApiError::bad_request, key + " must be a whole number");
  }
  if (body.empty()) return api_error(400, ApiError::bad_request, "give rate_hz, range or both");
  if (auto error = commands_unavailable()) return *error;
  // A session's samples must come from one configuration: change it between sessions.
  if (store_.state() == "collecting")
    return api_error(409, ApiError::collecting, "a session is collecting; POST /stop first");
  CommandResult result;
  if (auto error = ask(protocol::Command::identify, {}, result)) return *error;
  const auto id = protocol::parse_identity(*result.ack);
  if (!id || !id->chip) return api_error(503, ApiError::no_sensor, "no sensor answers the bridge");
  const std::uint8_t chip = protocol::chip_id(*id->chip);
  const std::string chip_name = protocol::to_string(*id->chip);
  if (body.contains("rate_hz") && !magcal_rate_supported(chip, body["rate_hz"].get<unsigned>()))
    return api_error(400, ApiError::unsupported_value,
                     "the " + chip_name + " has no rate of " + body["rate_hz"].dump() + " Hz (" +
                         protocol::supported_rates_text(*id->chip) + ")");
  if (body.contains("range") && !magcal_gain_supported(chip, body["range"].get<unsigned>()))
    return api_error(400, ApiError::unsupported_value,
                     "the " + chip_name + " has no range code " + body["range"].dump() + " (" +
                         protocol::supported_gain_codes_text(*id->chip) + ")");
  if (body.contains("rate_hz")) {
    if (auto error =
            ask(protocol::Command::set_rate, {body["rate_hz"].get<std::uint8_t>()}, result))
      return *error;
  }
  if (body.contains("range")) {
    if (auto error = ask(protocol::Command::set_range, {body["range"].get<std::uint8_t>()}, result))
      return *error;
  }
  log::info("device: configured " + body.dump());
  return device();
}

Reply DeviceRoutes::self_test() {
  if (auto error = commands_unavailable()) return *error;
  if (const auto id = device_.identity(); id && id->chip == protocol::Chip::qmc5883l)
    return api_error(501, ApiError::not_supported,
                     "the qmc5883l has no self-test (no bias straps)");
  CommandResult result;
  if (auto error = ask(protocol::Command::self_test, {}, result)) return *error;
  const auto reading = protocol::parse_self_test(*result.ack);
  if (!reading)
    return api_error(502, ApiError::bridge_error, "the bridge's self-test answer is malformed");
  const protocol::SelfTestJudgement judgement = protocol::judge_self_test(*reading);
  const std::string session = session_id();
  json out = {{"chip", "hmc5883l"},
              {"at", utc_iso8601(std::chrono::system_clock::now())},
              {"session_id", session.empty() ? json(nullptr) : json(session)},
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
            (judgement.reasons.empty() ? "" : ": " + judgement.reasons.front()));
  if (!session.empty()) {
    json all;
    {
      std::lock_guard lock(mutex_);
      json& list = self_tests_[session];
      if (!list.is_array()) list = json::array();
      list.push_back(out);
      all = list;
    }
    // Beside the session's samples and result: a rig records the health check with the
    // calibration.
    store_.store_document(session, StateDir::kSelfTestFile, {{"self_tests", std::move(all)}});
  }
  return json_reply(200, std::move(out));
}

}  // namespace magcal::daemon
