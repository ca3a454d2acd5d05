// Errors, the bearer-token check and the loopback test: the parts of the contract that need no
// socket.
#include <arpa/inet.h>

#include <algorithm>
#include <cctype>
#include <cstring>

#include "magcal/web/service.hpp"

namespace magcal::web {

nlohmann::json error_body(const std::string& code, const std::string& message) {
  return {{"error", {{"code", code}, {"message", message}}}};
}

Reply error_reply(int status, const std::string& code, const std::string& message) {
  Reply reply;
  reply.status = status;
  reply.body = error_body(code, message);
  return reply;
}

bool is_loopback_host(const std::string& host) {
  // Host names are case-insensitive (RFC 9110 §4.2.3): "LOCALHOST" is localhost.
  std::string name = host;
  std::transform(name.begin(), name.end(), name.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (name == "localhost" || name == "ip6-localhost") return true;
  in_addr v4{};
  if (::inet_pton(AF_INET, host.c_str(), &v4) == 1) {
    return (ntohl(v4.s_addr) >> 24) == 127;  // 127.0.0.0/8
  }
  std::string bare = host;
  if (bare.size() > 2 && bare.front() == '[' && bare.back() == ']') {
    bare = bare.substr(1, bare.size() - 2);
  }
  in6_addr v6{};
  if (::inet_pton(AF_INET6, bare.c_str(), &v6) == 1) {
    return std::memcmp(&v6, &in6addr_loopback, sizeof v6) == 0;
  }
  return false;  // any other name may resolve to anything
}

std::string_view authorization_scheme(std::string_view authorization) {
  return authorization.substr(0, authorization.find_first_of(" \t"));
}

bool is_bearer_scheme(std::string_view authorization) {
  constexpr std::string_view bearer = "bearer";
  const std::string_view scheme = authorization_scheme(authorization);
  return scheme.size() == bearer.size() &&
         std::equal(scheme.begin(), scheme.end(), bearer.begin(), [](char a, char b) {
           return std::tolower(static_cast<unsigned char>(a)) == b;
         });
}

bool bearer_token_matches(std::string_view authorization, std::string_view token) {
  constexpr std::string_view scheme = "bearer ";
  if (token.empty() || !is_bearer_scheme(authorization) || authorization.size() < scheme.size() ||
      authorization[scheme.size() - 1] != ' ') {
    return false;
  }
  std::string_view given = authorization.substr(scheme.size());
  while (!given.empty() && (given.front() == ' ' || given.front() == '\t')) given.remove_prefix(1);
  while (!given.empty() && (given.back() == ' ' || given.back() == '\t')) given.remove_suffix(1);
  // Every byte of the expected token is compared whatever the input, and the differences are
  // OR-ed together, so the time does not tell how much of a guess was right.
  unsigned difference = given.size() == token.size() ? 0U : 1U;
  for (std::size_t i = 0; i < token.size(); ++i) {
    const auto expected = static_cast<unsigned char>(token[i]);
    const auto got = i < given.size() ? static_cast<unsigned char>(given[i]) : 0U;
    difference |= expected ^ got;
  }
  return difference == 0;
}

}  // namespace magcal::web
