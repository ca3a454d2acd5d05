// daemon_base_url (daemon_rows.hpp): the --daemon URL checked and brought to http://HOST[:PORT].
#include <cctype>
#include <stdexcept>
#include <string>

#include "magcal/cli/daemon_rows.hpp"

namespace magcal::cli {

std::string daemon_base_url(const std::string& url) {
  const std::string form = "is not http://HOST:PORT (e.g. http://127.0.0.1:8750): ";
  std::string rest = url;
  if (const auto at = url.find("://"); at != std::string::npos) {
    std::string scheme = url.substr(0, at);
    for (char& c : scheme) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    if (scheme != "http")
      throw std::invalid_argument(form + "the scheme '" + url.substr(0, at) +
                                  "' is not http, the one magcald serves");
    rest = url.substr(at + 3);
  }
  const std::string authority = rest.substr(0, rest.find_first_of("/?#"));
  const std::string tail = rest.substr(authority.size());
  if (!tail.empty() && tail != "/")
    throw std::invalid_argument(form + "'" + tail +
                                "' is a path or query; magcald's routes are at its root");
  if (authority.empty()) throw std::invalid_argument(form + "no host");
  if (authority.find('@') != std::string::npos)
    throw std::invalid_argument(form + "a user name goes in --token-file, not the URL");
  // The port follows the first ':' after the host, which for an IPv6 literal ends at ']'.
  const std::size_t bracket = authority[0] == '[' ? authority.find(']') : 0;
  if (bracket == std::string::npos) throw std::invalid_argument(form + "no ']' after '['");
  const std::size_t colon = authority.find(':', bracket);
  if (authority[0] != '[' && colon != std::string::npos &&
      authority.find(':', colon + 1) != std::string::npos)
    throw std::invalid_argument(form + "an IPv6 address goes in brackets, [::1]:8750");
  if (colon != std::string::npos) {
    const std::string port = authority.substr(colon + 1);
    const bool digits = !port.empty() && port.size() <= 5 &&
                        port.find_first_not_of("0123456789") == std::string::npos;
    if (!digits || std::stoi(port) < 1 || std::stoi(port) > 65535)
      throw std::invalid_argument(form + "the port '" + port + "' is not 1 to 65535");
  }
  const std::string host = authority.substr(0, colon);
  if (host.empty() || host == "[]") throw std::invalid_argument(form + "no host");
  if (host[0] == '[' && host.back() != ']')
    throw std::invalid_argument(form + "'" + host + "' is not an [IPv6] literal");
  return "http://" + authority;
}

}  // namespace magcal::cli
