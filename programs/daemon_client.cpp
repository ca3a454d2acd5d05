#include "daemon_client.hpp"

#include <httplib.h>

#include <cstdio>

#include "magcal/cli/option_table.hpp"
#include "magcal/input/token_file.hpp"

namespace magcal::programs {

using nlohmann::json;

std::string read_token_file(const std::string& path) {
  const input::TokenFile file = input::read_token_file(path);
  if (!file.token) throw DaemonError("--token-file: " + file.error);
  if (file.warning) std::fprintf(stderr, "warning: --token-file: %s\n", file.warning->c_str());
  return *file.token;
}

DaemonClient::DaemonClient(const std::string& url, const std::optional<std::string>& token)
    : client_(std::make_unique<httplib::Client>(url)), url_(url) {
  if (!client_->is_valid()) throw DaemonError("--daemon '" + url + "' is not a URL");
  client_->set_connection_timeout(5);
  // A fit of a long session takes a while on a loaded rig computer.
  client_->set_read_timeout(60);
  if (token) client_->set_bearer_token_auth(token->c_str());
}

DaemonClient::~DaemonClient() = default;

std::pair<int, std::string> DaemonClient::request(const char* method, const std::string& path,
                                                  const json& body) {
  httplib::Result result =
      std::string(method) == "GET"
          ? client_->Get(path)
          : client_->Post(path, body.is_null() ? "" : body.dump(), "application/json");
  if (!result)
    throw DaemonError("cannot reach magcald at " + url_ + " (" + std::string(method) + " " + path +
                      ": " + httplib::to_string(result.error()) + ")");
  return {result->status, result->body};
}

json DaemonClient::request_json(const char* method, const std::string& path, const json& body,
                                int* status) {
  const auto [code, text] = request(method, path, body);
  if (status != nullptr) *status = code;
  json parsed = json::parse(text, nullptr, false);
  if (parsed.is_discarded())
    throw DaemonError(std::string(method) + " " + path + ": reply is not JSON");
  return parsed;
}

std::string error_text(const json& reply) {
  if (reply.contains("error") && reply["error"].is_object())
    return reply["error"].value("code", "?") + ": " + reply["error"].value("message", "");
  return reply.dump();
}

std::string token_argument(const std::string& path) {
  try {
    return read_token_file(path);
  } catch (const DaemonError& error) {
    throw cli::UsageError(error.what());
  }
}

}  // namespace magcal::programs
