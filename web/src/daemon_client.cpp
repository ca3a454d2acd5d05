#include "magcal/web/daemon_client.hpp"

#include <httplib.h>

namespace magcal::web {

using nlohmann::json;

namespace {

constexpr int kConnectTimeoutS = 5;
constexpr int kReadTimeoutS = 60;

// What failed, in words: cpp-httplib's own to_string() gives the enum's name ("Connection").
std::string link_error_text(httplib::Error error) {
  using E = httplib::Error;
  switch (error) {
    case E::Connection:
      return "could not connect: nothing listens there, or the host cannot be reached";
    case E::ConnectionTimeout:
      return "no answer to the connection within " + std::to_string(kConnectTimeoutS) + " s";
    case E::Read:
      return "the connection broke or timed out (" + std::to_string(kReadTimeoutS) +
             " s) before the reply was read";
    case E::Write:
      return "the connection broke while the request was sent";
    case E::Canceled:
      return "the request was cancelled";
    default:
      return "the request failed (" + httplib::to_string(error) + ")";
  }
}

}  // namespace

DaemonClient::DaemonClient(const std::string& url, const std::optional<std::string>& token)
    : client_(std::make_unique<httplib::Client>(url)), url_(url) {
  if (!client_->is_valid()) throw DaemonError("--daemon '" + url + "' is not a URL");
  client_->set_connection_timeout(kConnectTimeoutS);
  // A fit of a long session takes a while on a loaded rig computer.
  client_->set_read_timeout(kReadTimeoutS);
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
                      ": " + link_error_text(result.error()) + ")");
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

}  // namespace magcal::web
