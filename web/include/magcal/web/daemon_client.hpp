// The HTTP client of magcald that `magcal run` and `magcal verify --daemon` share (cpp-httplib's
// client, kept in web/ with the server so no other directory includes httplib). Errors of the
// link are exceptions; HTTP statuses are the caller's.
#pragma once

#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>

#include <nlohmann/json.hpp>

namespace httplib {
class Client;
}

namespace magcal::web {

// magcald cannot be reached, or its reply is not what the API promises (exit 2 in the tools).
class DaemonError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class DaemonClient {
 public:
  // `url` like http://127.0.0.1:8750. Throws DaemonError for one that is not a URL.
  DaemonClient(const std::string& url, const std::optional<std::string>& token);
  ~DaemonClient();
  DaemonClient(const DaemonClient&) = delete;
  DaemonClient& operator=(const DaemonClient&) = delete;

  // The status and body of GET (body null) or POST `path`.
  std::pair<int, std::string> request(const char* method, const std::string& path,
                                      const nlohmann::json& body = nullptr);
  // The same, with the body parsed as JSON (DaemonError when it is not).
  nlohmann::json request_json(const char* method, const std::string& path,
                              const nlohmann::json& body = nullptr, int* status = nullptr);

 private:
  std::unique_ptr<httplib::Client> client_;
  std::string url_;
};

// "CODE: message" of an error envelope, else the reply as it is.
std::string error_text(const nlohmann::json& reply);

}  // namespace magcal::web
