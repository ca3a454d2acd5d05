// HttpServer: routing, auth, body limits, errors, /events and the embedded page (web/API.md).
// Every request is answered from httplib's pre-routing handler, so httplib never reads a request
// body itself (0.11.4 would read chunked or length-less bodies without a limit, decompress gzip
// bodies and read a too-big body to its end before answering 413).
#include <algorithm>
#include <array>
#include <atomic>
#include <cctype>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <iterator>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <httplib.h>

#include "connection_server.hpp"
#include "magcal/web/http_errors.hpp"
#include "magcal/web/json_text.hpp"
#include "magcal/web/prometheus.hpp"
#include "magcal/web/routes.hpp"
#include "magcal/web/service.hpp"
#include "request_head.hpp"
#include "security_headers.hpp"
#include "static_assets.hpp"

namespace magcal::web {
namespace {

using httplib::Request;
using httplib::Response;
using HandlerResponse = httplib::Server::HandlerResponse;

// The page may load only what the daemon serves itself: a rig often has no network beyond it,
// and no request may leave the rig.
constexpr const char* kPagePolicy =
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
    "connect-src 'self'; font-src 'self'; object-src 'none'; base-uri 'none'; "
    "form-action 'self'; frame-ancestors 'none'";

constexpr std::size_t kMaxJsonDepth = 32;  // our bodies are flat; deeper is an attack

// For log lines: a decoded path may hold "%0A<0>..." — one request must make one log line at the
// priority we choose, so control characters are escaped and the length is capped.
std::string printable(std::string_view text) {
  std::string out;
  for (char c : text.substr(0, 300)) {
    const auto u = static_cast<unsigned char>(c);
    if (u < 0x20 || u == 0x7f) {
      char hex[5];
      std::snprintf(hex, sizeof hex, "\\x%02x", u);
      out += hex;
    } else {
      out += c;
    }
  }
  if (text.size() > 300) out += "...";
  return out;
}

httplib::Headers security_headers() {
  httplib::Headers headers;
  for (const auto& [name, value] : detail::kSecurityHeaders) headers.emplace(name, value);
  return headers;
}

std::string to_json_text(const nlohmann::json& value) {
  // Invalid UTF-8 from a label is replaced, never an exception on the way out.
  return value.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

void set_json(Response& res, int status, const nlohmann::json& body) {
  res.status = status;
  res.set_content(to_json_text(body), "application/json");
}

// An error reply of the layer's own; an empty message says the row's.
void set_error(Response& res, HttpError error, const std::string& message = {}) {
  const HttpErrorRow& row = http_error(error);
  set_json(res, row.status,
           error_body(std::string(row.code), message.empty() ? std::string(row.message) : message));
}

Reply error_reply(HttpError error, const std::string& message) {
  const HttpErrorRow& row = http_error(error);
  return magcal::web::error_reply(row.status, std::string(row.code), message);
}

using detail::BodyFraming;
using detail::equal_ignoring_case;
using detail::for_each_header_line;

// The framing of a request's body, read from its head as received: httplib drops a header line
// with an empty value, so "Content-Length:" would look absent to its parsed headers.
BodyFraming check_body(detail::Connection* conn, std::size_t max_body_bytes) {
  return detail::body_framing(conn != nullptr ? conn->stream.head() : std::string_view{},
                              max_body_bytes);
}

// Nesting depth of a JSON text, strings skipped (nlohmann's values are freed recursively).
std::size_t json_depth(std::string_view text) {
  std::size_t depth = 0;
  std::size_t deepest = 0;
  bool in_string = false;
  bool escaped = false;
  for (char c : text) {
    if (in_string) {
      if (escaped) {
        escaped = false;
      } else if (c == '\\') {
        escaped = true;
      } else if (c == '"') {
        in_string = false;
      }
    } else if (c == '"') {
      in_string = true;
    } else if (c == '[' || c == '{') {
      deepest = std::max(deepest, ++depth);
    } else if ((c == ']' || c == '}') && depth > 0) {
      --depth;
    }
  }
  return deepest;
}

enum class RouteId {
  none,
  start,
  stop,
  fit,
  verify,
  result,
  status,
  samples,
  sessions,
  session,
  session_result,
  session_samples,
  results,
  health,
  metrics,
  events,
  page,
  asset,
  device,
  device_config,
  selftest,
};

// The query parameters of the result routes: the export's format and its frame options.
constexpr std::string_view kExportParams[] = {"format", "driver", "external", "orient"};
constexpr std::string_view kSamplesParams[] = {"from"};
constexpr std::string_view kResultsParams[] = {"since"};

// Who may call a route: a token holder (when the server has a token), or anyone. Open routes
// hold no data, and the page must load to ask for the token.
enum class Access { token, open };

// Whether a route's reply is a download, made and written under the bulk limit (serve_bulk).
enum class Bulk {
  no,
  always,
  with_format,  // the export text when `format` is given; the result JSON is not one
};

// Every route: its method, its path as web/API.md writes it ("{id}" a session id, "<file>" a
// page file), the query parameters it takes (any other is refused (400), so a misspelt
// `?fromat=px4` is never answered with the JSON a user would paste into an autopilot; the page
// and its files take any: the page reads its own address, `?max_points=`), who may call it and
// whether its reply is a download.
struct RouteRow {
  RouteId id;
  std::string_view method;
  std::string_view path;
  std::span<const std::string_view> params;
  bool any_params = false;
  Access access = Access::token;
  Bulk bulk = Bulk::no;
};
// clang-format off: kept as a table, a route to a row
constexpr RouteRow kRoutes[] = {
    {RouteId::start, "POST", "/start", {}},
    {RouteId::stop, "POST", "/stop", {}},
    {RouteId::fit, "POST", "/fit", {}},
    {RouteId::verify, "POST", "/verify", {}},
    {RouteId::result, "GET", "/result", kExportParams, false, Access::token, Bulk::with_format},
    {RouteId::status, "GET", "/status", {}},
    {RouteId::samples, "GET", "/samples", kSamplesParams, false, Access::token, Bulk::always},
    {RouteId::sessions, "GET", "/sessions", {}},
    {RouteId::session, "GET", "/sessions/{id}", {}},
    {RouteId::session_result, "GET", "/sessions/{id}/result", kExportParams, false, Access::token,
     Bulk::with_format},
    {RouteId::session_samples,
     "GET",
     "/sessions/{id}/samples",
     {},
     false,
     Access::token,
     Bulk::always},
    {RouteId::results, "GET", "/results", kResultsParams},
    {RouteId::device, "GET", "/device", {}},
    {RouteId::device_config, "POST", "/device/config", {}},
    {RouteId::selftest, "POST", "/selftest", {}},
    {RouteId::health, "GET", "/health", {}, false, Access::open},
    {RouteId::metrics, "GET", "/metrics", {}},
    {RouteId::events, "GET", "/events", {}},
    {RouteId::page, "GET", "/", {}, true, Access::open},
    {RouteId::page, "GET", "/index.html", {}, true, Access::open},
    {RouteId::asset, "GET", "/static/<file>", {}, true, Access::open},
};
// clang-format on

const RouteRow& route_row(RouteId id) {
  for (const RouteRow& row : kRoutes)
    if (row.id == id) return row;
  throw std::logic_error("a route without a row in kRoutes");
}

// A path of kRoutes with no placeholder is matched as it is.
bool is_exact_path(std::string_view path) {
  return path.find_first_of("{<") == std::string_view::npos;
}

struct Route {
  RouteId id = RouteId::none;
  std::string argument;  // session id or asset name
};

bool valid_session_id(std::string_view id) {
  return !id.empty() && id.size() <= 128 && std::all_of(id.begin(), id.end(), [](char c) {
    const auto u = static_cast<unsigned char>(c);
    return std::isalnum(u) != 0 || c == '-' || c == '_' || c == '.' || c == ':';
  });
}

Route resolve(const std::string& path) {
  for (const RouteRow& row : kRoutes) {
    if (is_exact_path(row.path) && path == row.path) return {row.id, {}};
  }
  // The session routes, "/sessions/{id}<suffix>": the longest suffix that fits wins, so
  // "/sessions/X/result" is X's result rather than a session named "X/result".
  constexpr std::string_view placeholder = "{id}";
  const RouteRow* best = nullptr;
  std::string_view best_id;
  for (const RouteRow& row : kRoutes) {
    const std::size_t at = row.path.find(placeholder);
    if (at == std::string_view::npos) continue;
    const std::string_view prefix = row.path.substr(0, at);
    const std::string_view suffix = row.path.substr(at + placeholder.size());
    if (path.size() <= prefix.size() + suffix.size() || !path.starts_with(prefix) ||
        !path.ends_with(suffix))
      continue;
    if (best != nullptr && best->path.size() >= row.path.size()) continue;
    best = &row;
    best_id =
        std::string_view(path).substr(prefix.size(), path.size() - prefix.size() - suffix.size());
  }
  if (best != nullptr) {
    if (!valid_session_id(best_id)) return {};
    return {best->id, std::string(best_id)};
  }
  constexpr std::string_view assets = "/static/";
  if (path.starts_with(assets)) {
    const std::string name = path.substr(assets.size());
    if (name.empty() || name.find('/') != std::string::npos) return {};
    return {RouteId::asset, name};
  }
  return {};
}

// Why the request's query parameters are not the route's, or empty when they are.
std::string unknown_params(const RouteRow& row, const Request& req) {
  if (row.any_params) return {};
  for (const auto& [name, value] : req.params) {
    if (std::find(row.params.begin(), row.params.end(), name) != row.params.end()) continue;
    std::string taken;
    for (std::string_view param : row.params)
      taken += (taken.empty() ? "" : ", ") + std::string(param);
    const std::string route = std::string(row.method) + " " + std::string(row.path);
    return "unknown query parameter '" + printable(name) + "': " + route +
           (taken.empty() ? " takes none" : " takes " + taken);
  }
  return {};
}

// The parameters a result route hands the export (all of kExportParams but the format).
Service::ExportParams export_params_of(const Request& req) {
  Service::ExportParams params;
  for (std::string_view name : kExportParams) {
    const std::string key(name);
    if (key != "format" && req.has_param(key)) params[key] = req.get_param_value(key);
  }
  return params;
}

const detail::StaticAsset* find_asset(std::string_view name) {
  for (const auto& asset : detail::static_assets()) {
    if (name == asset.name) return &asset;
  }
  return nullptr;
}

// Host part of a Host header or of an Origin's authority: "[::1]:8750" -> "::1".
std::string host_of(std::string_view authority) {
  if (authority.starts_with("[")) {
    const auto end = authority.find(']');
    return std::string(authority.substr(1, end == std::string_view::npos ? end : end - 1));
  }
  return std::string(authority.substr(0, authority.find(':')));
}

// RFC 9110 §5.6.2 tchar: what a header name may hold. "Host : x" (space before the colon) is a
// different name to httplib, so a check of "Host" would never see it (RFC 9112 §5.1: refuse).
bool valid_header_name(std::string_view name) {
  return !name.empty() && std::all_of(name.begin(), name.end(), [](char c) {
    const auto u = static_cast<unsigned char>(c);
    return std::isalnum(u) != 0 ||
           std::string_view("!#$%&'*+-.^_`|~").find(c) != std::string_view::npos;
  });
}

// Host = uri-host [":" port] (RFC 9110 §7.2, RFC 3986 §3.2.2), read strictly: a bracketed IPv6
// literal, or a name or IPv4 address of letters, digits, '.' and '-'; a port of 1-5 digits.
// "127.0.0.1:1@evil.com" (userinfo), spaces, paths and percent-escapes are malformed.
bool valid_host_header(std::string_view host) {
  std::string_view port;
  if (host.starts_with("[")) {
    const auto end = host.find(']');
    if (end == std::string_view::npos || end == 1) return false;
    const std::string_view literal = host.substr(1, end - 1);
    if (!std::all_of(literal.begin(), literal.end(), [](char c) {
          return std::isxdigit(static_cast<unsigned char>(c)) != 0 || c == ':' || c == '.';
        })) {
      return false;
    }
    const std::string_view rest = host.substr(end + 1);
    if (!rest.empty()) {
      if (rest.front() != ':') return false;
      port = rest.substr(1);
      if (port.empty()) return false;
    }
  } else {
    const auto colon = host.find(':');
    const std::string_view name = host.substr(0, colon);
    if (name.empty() || !std::all_of(name.begin(), name.end(), [](char c) {
          return std::isalnum(static_cast<unsigned char>(c)) != 0 || c == '.' || c == '-';
        })) {
      return false;
    }
    if (colon != std::string_view::npos) {
      port = host.substr(colon + 1);
      if (port.empty()) return false;
    }
  }
  return port.size() <= 5 &&
         std::all_of(port.begin(), port.end(), [](char c) { return c >= '0' && c <= '9'; });
}

// What is wrong with the header lines of a request head that httplib 0.11.4 passes over
// without a word, or empty. It skips a line without a colon, and so a folded continuation line
// (obs-fold, which RFC 9112 §5.2 lets a server refuse with 400): a proxy in front that unfolds
// "Transfer-Encoding:\r\n chunked" would frame the body by chunks while we framed it by
// Content-Length, and the rest would run as a request of its own.
std::string malformed_header_lines(std::string_view head) {
  std::string why;
  for_each_header_line(head, [&why](std::string_view line) {
    if (!why.empty()) return;
    if (line.front() == ' ' || line.front() == '\t') {
      why = "a folded header line (obsolete line folding): '" + printable(line) + "'";
    } else if (line.find(':') == std::string_view::npos) {
      why = "a header line without a colon: '" + printable(line) + "'";
    }
  });
  return why;
}

// Why a request's header block is malformed, or empty when it is not; `head` is the block as
// received, before httplib parsed it.
std::string malformed_headers(std::string_view head, const Request& req) {
  if (std::string why = malformed_header_lines(head); !why.empty()) return why;
  for (const auto& [name, value] : req.headers) {
    if (!valid_header_name(name)) return "malformed header name '" + printable(name) + "'";
  }
  const std::size_t hosts = req.get_header_value_count("Host");
  if (hosts > 1) return "more than one Host header";
  if (hosts == 0) {
    // RFC 9112 §3.2: an HTTP/1.1 request without Host is refused; HTTP/1.0 had none.
    if (req.version == "HTTP/1.1") return "no Host header";
    return {};
  }
  const std::string host = req.get_header_value("Host");
  if (!valid_host_header(host)) return "malformed Host header '" + printable(host) + "'";
  return {};
}

// A query parameter holding a 0-based index: absent = 0; one plain decimal of at most 18 digits
// (so it fits any size_t we run on), else nullopt ("-1", "1e3", " 1", "0x10", two of them).
std::optional<std::size_t> sample_index(const Request& req, const char* name) {
  if (!req.has_param(name)) return std::size_t{0};
  if (req.get_param_value_count(name) != 1) return std::nullopt;
  const std::string text = req.get_param_value(name);
  if (text.empty() || text.size() > 18 ||
      !std::all_of(text.begin(), text.end(), [](char c) { return c >= '0' && c <= '9'; })) {
    return std::nullopt;
  }
  std::uint64_t value = 0;
  for (char c : text) value = value * 10 + static_cast<std::uint64_t>(c - '0');
  if (value > std::numeric_limits<std::size_t>::max()) return std::nullopt;
  return static_cast<std::size_t>(value);
}

// httplib 0.11.4 drops a header line with an empty value ("Origin:"), but the cross-site check
// must see that one was sent: those of the headers it reads are put back, empty, from the head.
void restore_empty_headers(std::string_view head, Request& req) {
  constexpr std::string_view checked[] = {"Origin", "Sec-Fetch-Site"};
  for_each_header_line(head, [&req, &checked](std::string_view line) {
    while (!line.empty() && (line.back() == ' ' || line.back() == '\t')) line.remove_suffix(1);
    const std::size_t colon = line.find(':');
    if (colon == std::string_view::npos) return;
    const std::string_view value = line.substr(colon + 1);
    if (!std::all_of(value.begin(), value.end(), [](char c) { return c == ' ' || c == '\t'; })) {
      return;
    }
    for (const std::string_view name : checked) {
      if (equal_ignoring_case(line.substr(0, colon), name)) req.headers.emplace(name, "");
    }
  });
}

// The errors by which the layer refuses a request for what it is (its framing, head, token,
// origin, pace) rather than answering it: each is logged (RefusalLog).
constexpr HttpError kRefusals[] = {
    HttpError::bad_request,       HttpError::unauthorized,
    HttpError::forbidden,         HttpError::request_timeout,
    HttpError::length_required,   HttpError::payload_too_large,
    HttpError::uri_too_long,      HttpError::unsupported_media_type,
    HttpError::headers_too_large, HttpError::busy,
};

// The code and message of a routed reply that is one of kRefusals, or nullopt.
std::optional<std::pair<std::string, std::string>> refusal_of(const Response& res) {
  const bool refusal_status =
      std::any_of(std::begin(kRefusals), std::end(kRefusals),
                  [&](HttpError e) { return http_error(e).status == res.status; });
  if (!refusal_status || detail::reply_is_streamed(res)) return std::nullopt;
  const nlohmann::json body = nlohmann::json::parse(res.body, nullptr, false);
  if (!body.is_object() || !body.contains("error") || !body["error"].is_object()) {
    return std::nullopt;
  }
  const nlohmann::json& error = body["error"];
  const auto text = [&error](const char* key) {
    return error.contains(key) && error[key].is_string() ? error[key].get<std::string>()
                                                         : std::string();
  };
  const std::string code = text("code");
  const std::string message = text("message");
  for (const HttpError e : kRefusals) {
    if (http_error(e).status == res.status && http_error(e).code == code) {
      return std::make_pair(code, message);
    }
  }
  return std::nullopt;
}

// Lines about refused requests and connections, per kind (status and code): the first at once,
// then, at most once a minute, how many more came and the latest; so a flood of them (a client
// retrying a wrong token, a slowloris) costs the journal a line a minute. A count is written
// when a refusal of its kind comes a minute or more after the last line of that kind.
class RefusalLog {
 public:
  using Clock = std::chrono::steady_clock;
  static constexpr std::chrono::seconds kWindow{60};

  // Returns the line to log for this refusal, or nullopt while it is only counted.
  std::optional<std::string> note(const std::string& kind, const std::string& peer,
                                  const std::string& reason) {
    const auto now = Clock::now();
    const std::string what = "from " + peer + ": " + reason;
    std::lock_guard lock(mutex_);
    auto [it, first] = kinds_.try_emplace(kind);
    Kind& k = it->second;
    if (first) {
      k.since = now;
      return "refused " + kind + " " + what;
    }
    ++k.unlogged;
    if (now - k.since < kWindow) return std::nullopt;
    const auto seconds = std::chrono::duration_cast<std::chrono::seconds>(now - k.since).count();
    std::string line = "refused " + kind + " " + std::to_string(k.unlogged) + " more time" +
                       (k.unlogged == 1 ? "" : "s") + " in the last " + std::to_string(seconds) +
                       " s, the latest " + what;
    k.unlogged = 0;
    k.since = now;
    return line;
  }

 private:
  struct Kind {
    Clock::time_point since;  // of the last line of this kind
    std::uint64_t unlogged = 0;
  };
  std::mutex mutex_;
  std::map<std::string, Kind> kinds_;  // a handful: one per status and code
};

// This reply is the connection's last: ConnectionServer closes after it, and its headers say so.
void close_after_reply(const Request& req, detail::Connection* conn) {
  if (conn != nullptr) conn->close_after_reply = true;
  detail::reply_closes_connection(req);
}

}  // namespace

struct HttpServer::Impl {
  Impl(Service& s, ServerOptions o)
      : service(s), options(std::move(o)), server(limits_from(options)) {
    const std::size_t workers = options.worker_threads;
    max_streams = options.max_event_streams != 0
                      ? std::min(options.max_event_streams, workers > 0 ? workers - 1 : 0)
                      : workers / 2;
    const std::size_t spare = max_streams + 2 < workers ? workers - max_streams - 2 : 1;
    max_bulk = options.max_bulk_replies != 0 ? std::min(options.max_bulk_replies, spare) : spare;
    configure();
  }

  static detail::ConnectionLimits limits_from(const ServerOptions& o) {
    detail::ConnectionLimits limits;
    limits.worker_threads = o.worker_threads;
    limits.max_connections = o.max_connections;
    limits.max_queued = std::max<std::size_t>(o.max_connections, 1);
    limits.max_header_bytes = o.max_header_bytes;
    limits.max_header_lines = o.max_header_lines;
    limits.max_body_bytes = o.max_body_bytes;
    limits.keep_alive_max_requests = std::max<std::size_t>(o.keep_alive_max_requests, 1);
    limits.header_timeout = o.read_timeout;
    limits.read_timeout = o.read_timeout;
    limits.write_timeout = o.write_timeout;
    limits.reply_timeout = 6 * o.write_timeout;
    limits.keep_alive_timeout = o.keep_alive_timeout;
    return limits;
  }

  void configure();
  HandlerResponse route(const Request& req, Response& res);
  // The steps of route(), in its order; each answers the request it stops.
  bool accept_well_formed(const Request& req, Response& res, detail::Connection* conn) const;
  bool admitted(const Route& found, const Request& req, Response& res) const;     // token, origin
  bool check_route(const Route& found, const Request& req, Response& res) const;  // 404/405/400
  std::optional<nlohmann::json> read_json_body(const Request& req, const BodyFraming& check,
                                               detail::Connection* conn, Response& res) const;
  void serve_api(RouteId id, const Route& route, const Request& req, Response& res,
                 const nlohmann::json& body);
  void serve_asset(const std::string& name, Response& res);
  void serve_events(Response& res);
  // A bulk reply (route `id`) under the bulk limit; 503 TOO_MANY_DOWNLOADS beyond it.
  void serve_bulk(RouteId id, const Route& route, const Request& req, Response& res);
  Reply bulk_reply(RouteId id, const Route& route, const Request& req);
  bool authorized(const Request& req, Response& res) const;
  bool origin_allowed(const Request& req, Response& res) const;
  void apply(const Reply& reply, Response& res) const;
  std::string http_metrics() const;
  // One line of ours: to ServerOptions::log, else stderr with journald's priority prefix.
  void log(int priority, const std::string& line) const {
    if (options.log)
      options.log(priority, line);
    else
      std::fprintf(stderr, "<%d>magcal-web: %s\n", priority, line.c_str());
  }
  // A refused request or connection: counted by status, logged through refusals (notice).
  void refused(int status, std::string_view code, const std::string& peer,
               const std::string& reason) {
    count(status);
    const std::string kind =
        (status != 0 ? std::to_string(status) + " " : std::string()) + std::string(code);
    if (auto line = refusals.note(kind, peer, printable(reason))) log(5, *line);
  }
  void count(int status) {
    if (status >= 100 && status < static_cast<int>(status_counts.size())) {
      ++status_counts[static_cast<std::size_t>(status)];
    }
  }

  Service& service;
  ServerOptions options;
  detail::ConnectionServer server;
  std::size_t max_streams = 0;
  std::atomic<std::size_t> active_streams{0};
  std::size_t max_bulk = 1;
  std::atomic<std::size_t> active_bulk{0};  // bulk replies being made or written
  std::array<std::atomic<std::uint64_t>, 600> status_counts{};
  RefusalLog refusals;
  int port = -1;

  // Guards the value of options.token (replaced by set_token on a reload); whether there is a
  // token never changes after construction.
  mutable std::mutex token_mutex;

  std::mutex state_mutex;
  std::condition_variable state_changed;  // serve() finished; event streams: stop
  enum class State { created, serving, done } state = State::created;
  bool stop_requested = false;
};

void HttpServer::Impl::configure() {
  server.set_default_headers(security_headers());
  // Timeouts, keep-alive limits and the worker pool are ConnectionServer's (httplib's own accept
  // loop, SocketStream and ThreadPool are never used). The payload limit stays as a backstop should
  // a route ever let httplib read a body.
  server.set_payload_max_length(options.max_body_bytes);
  // Only for the Keep-Alive reply header httplib writes ("timeout=5, max=100").
  server.set_keep_alive_max_count(std::max<std::size_t>(options.keep_alive_max_requests, 1));
  server.set_keep_alive_timeout(std::max<time_t>(
      1, std::chrono::duration_cast<std::chrono::seconds>(options.keep_alive_timeout).count()));

  server.set_setup_request([this](Request& req) {
    auto* conn = detail::ConnectionServer::current_connection();
    if (conn != nullptr) restore_empty_headers(conn->stream.head(), req);
    // A body we will not read must not be taken for the next request: close after the reply.
    if (check_body(conn, options.max_body_bytes).error) close_after_reply(req, conn);
    // httplib compares "close" and (for HTTP/1.0) "Keep-Alive" exactly, but would say
    // Keep-Alive in the reply; options are case-insensitive.
    if (conn != nullptr && detail::asks_to_close(conn->stream.head())) {
      close_after_reply(req, conn);
    }
    // The poll thread sent "100 Continue" before the body it waited for; httplib would send
    // it again, after the body.
    req.headers.erase("Expect");
    // Nothing is compressed. httplib 0.11.4 compresses whenever the request accepts it, with
    // brotli at quality 11 if the client offers "br" (every browser does): measured 2.9 s of
    // CPU for a 1.5 MB /samples, so the page refreshing a 10-minute session every 3 s kept a
    // core busy. A rig's link is fast and its CPU is for the sensor; /events must not be
    // buffered by a compressor either.
    req.headers.erase("Accept-Encoding");
  });
  server.set_pre_routing_handler(
      [this](const Request& req, Response& res) { return route(req, res); });
  server.set_error_handler(
      httplib::Server::HandlerWithResponse([](const Request& req, Response& res) {
        // A request httplib refused as malformed (400) ends its connection: the bytes after its
        // request line are not a request of their own (request smuggling behind a proxy).
        auto* conn = detail::ConnectionServer::current_connection();
        if (conn != nullptr && !conn->request_parsed) close_after_reply(req, conn);
        if (res.body.empty() && !detail::reply_is_streamed(res)) {
          // The status stays httplib's, should it be one no row has.
          const HttpErrorRow& row = default_error(res.status);
          set_json(res, res.status, error_body(std::string(row.code), std::string(row.message)));
        }
        return HandlerResponse::Handled;
      }));
  server.set_exception_handler([this](const Request& req, Response& res, std::exception_ptr ep) {
    std::string what = "unknown exception";
    try {
      std::rethrow_exception(ep);
    } catch (const std::exception& e) {
      what = e.what();
    } catch (...) {
    }
    // The text stays in the log: it may name files or internals (httplib 0.11.4 would put it
    // in an EXCEPTION_WHAT response header).
    log(3, printable(req.method) + " " + printable(req.path) + " failed: " + printable(what));
    res = Response();
    res.headers = security_headers();
    set_error(res, HttpError::internal);
  });
  server.set_logger([this](const Request& req, const Response& res) {
    auto* conn = detail::ConnectionServer::current_connection();
    // The stream answered this request itself; httplib's reply to the read that failed never
    // reached the client, and the refusal observer counts and logs the stream's.
    if (conn != nullptr && conn->stream.rejected()) return;
    if (const auto refusal = refusal_of(res)) {
      // From the socket: httplib fills req.remote_addr only for a request it could parse.
      refused(res.status, refusal->first, conn != nullptr ? conn->stream.peer() : "unknown",
              refusal->second);
    } else {
      count(res.status);
    }
    if (options.access_log) {
      log(7, printable(req.remote_addr) + " " + printable(req.method) + " " + printable(req.path) +
                 " " + std::to_string(res.status));
    }
  });
  server.set_refusal_observer([this](const detail::ConnectionServer::Refusal& r) {
    refused(r.status, r.code, r.peer, r.reason);
  });
  server.set_error_log(
      [this](int priority, const std::string& line) { log(priority, printable(line)); });
}

bool HttpServer::Impl::authorized(const Request& req, Response& res) const {
  if (!options.token) return true;
  const std::string header = req.get_header_value("Authorization");
  if (header.empty()) {
    set_error(res, HttpError::unauthorized, "this server needs Authorization: Bearer <token>");
    res.set_header("WWW-Authenticate", "Bearer realm=\"magcal\"");
    return false;
  }
  std::string token;
  {
    std::lock_guard lock(token_mutex);
    token = *options.token;
  }
  if (!is_bearer_scheme(header)) {
    // Named so that Basic (or a token without its scheme) is told apart from a wrong token.
    const std::string_view scheme = authorization_scheme(header).substr(0, 32);
    set_error(res, HttpError::unauthorized,
              "Authorization scheme '" + printable(scheme) +
                  "' is not Bearer: this server needs Authorization: Bearer <token>");
    res.set_header("WWW-Authenticate", "Bearer realm=\"magcal\"");
    return false;
  }
  if (!bearer_token_matches(header, token)) {
    set_error(res, HttpError::unauthorized, "wrong bearer token");
    res.set_header("WWW-Authenticate", "Bearer realm=\"magcal\", error=\"invalid_token\"");
    return false;
  }
  return true;
}

// A browser page from elsewhere must not drive the daemon (CSRF), and without a token a foreign
// Host name means DNS rebinding: such requests get 403.
bool HttpServer::Impl::origin_allowed(const Request& req, Response& res) const {
  const std::string host = req.get_header_value("Host");
  if (!options.token && !host.empty() && !is_loopback_host(host_of(host))) {
    set_error(res, HttpError::forbidden, "Host '" + host_of(host) + "' is not this server's");
    return false;
  }
  // Fetch metadata (sent by browsers even where they send no Origin, e.g. for <img src>): only
  // the page itself ("same-origin") or the user ("none": typed, bookmarked) may use the API.
  // "same-site" is refused too: another port of this host is the same site. A header sent twice
  // is two values, and a check of the first alone would pass a forged one after it: all must pass.
  const auto [sites, sites_end] = req.headers.equal_range("Sec-Fetch-Site");
  for (auto it = sites; it != sites_end; ++it) {
    if (it->second != "same-origin" && it->second != "none") {
      set_error(res, HttpError::forbidden, "cross-site requests are refused");
      return false;
    }
  }
  // We serve plain HTTP only, so our own pages' Origin is "http://" + the Host they asked for.
  // An empty Origin names no origin, so it is not ours; repeated ones must each be ours.
  constexpr std::string_view own_scheme = "http://";
  const auto [origins, origins_end] = req.headers.equal_range("Origin");
  for (auto it = origins; it != origins_end; ++it) {
    const std::string& origin = it->second;
    const bool same_scheme = origin.size() > own_scheme.size() &&
                             equal_ignoring_case(origin.substr(0, own_scheme.size()), own_scheme);
    const std::string authority = same_scheme ? origin.substr(own_scheme.size()) : std::string();
    if (authority.empty() || !equal_ignoring_case(authority, host)) {
      set_error(res, HttpError::forbidden, "cross-origin requests are refused");
      return false;
    }
  }
  return true;
}

void HttpServer::Impl::apply(const Reply& reply, Response& res) const {
  const int status = reply.status >= 100 && reply.status <= 599 ? reply.status : 500;
  res.status = status;
  for (const auto& [name, value] : reply.headers) res.set_header(name, value);
  if (reply.stream) {
    // A download's time is its size over the client's link, so no whole-reply bound: it would
    // cap the session a slow link can fetch (30 s at 4 MB/s is 120 MB of a 284 MB maximum). A
    // client that stops taking bytes is reset after download_stall_timeout, and one reading
    // slowly holds a download slot, which /status, /health and /metrics never wait for.
    if (auto* conn = detail::ConnectionServer::current_connection()) {
      conn->stream.allow_unbounded_reply(options.download_stall_timeout);
    }
    // Chunked: the length is not known until the last piece is made.
    res.set_chunked_content_provider(reply.content_type.empty() ? "text/plain" : reply.content_type,
                                     [stream = reply.stream](std::size_t, httplib::DataSink& sink) {
                                       std::string piece;
                                       if (!stream(piece))
                                         return false;  // cut short: the client sees no final chunk
                                       if (piece.empty()) {
                                         sink.done();
                                         return true;
                                       }
                                       return sink.write(piece.data(), piece.size());
                                     });
  } else if (reply.text) {
    res.set_content(*reply.text, reply.content_type.empty() ? "text/plain" : reply.content_type);
  } else {
    res.set_content(to_json_text(reply.body), "application/json");
  }
}

// Each step answers (and returns false, or nullopt) when the request goes no further.
HandlerResponse HttpServer::Impl::route(const Request& req, Response& res) {
  auto* conn = detail::ConnectionServer::current_connection();
  // httplib would add "Accept-Ranges: bytes" to a HEAD reply; Range is never honoured.
  if (req.method == "HEAD") res.set_header("Accept-Ranges", "none");
  if (!accept_well_formed(req, res, conn)) return HandlerResponse::Handled;
  const Route found = resolve(req.path);
  const BodyFraming body_check = check_body(conn, options.max_body_bytes);
  if (body_check.error) {
    set_error(res, *body_check.error, body_check.message);
    return HandlerResponse::Handled;
  }
  if (!admitted(found, req, res) || !check_route(found, req, res)) {
    // A body refused unread must not be taken for the next request.
    if (body_check.length > 0) close_after_reply(req, conn);
    return HandlerResponse::Handled;
  }
  const std::optional<nlohmann::json> body = read_json_body(req, body_check, conn, res);
  if (body) serve_api(found.id, found, req, res, *body);
  return HandlerResponse::Handled;
}

bool HttpServer::Impl::accept_well_formed(const Request& req, Response& res,
                                          detail::Connection* conn) const {
  const std::string_view head = conn != nullptr ? conn->stream.head() : std::string_view{};
  if (const std::string why = malformed_headers(head, req); !why.empty()) {
    // The framing of what follows is in doubt too: answer and close.
    close_after_reply(req, conn);
    set_error(res, HttpError::bad_request, why);
    return false;
  }
  // A parameter given twice (?since=1&since=2) has no one meaning: a reply that took the first
  // would answer a question nobody asked.
  for (auto it = req.params.begin(); it != req.params.end();
       it = req.params.upper_bound(it->first)) {
    if (req.params.count(it->first) > 1) {
      set_error(res, HttpError::bad_request,
                "query parameter '" + printable(it->first) + "' is given more than once");
      return false;
    }
  }
  return true;
}

bool HttpServer::Impl::admitted(const Route& found, const Request& req, Response& res) const {
  // An unknown path needs the token too: without it, nobody learns which paths exist.
  if (found.id != RouteId::none && route_row(found.id).access == Access::open) return true;
  return origin_allowed(req, res) && authorized(req, res);
}

bool HttpServer::Impl::check_route(const Route& found, const Request& req, Response& res) const {
  if (found.id == RouteId::none) {
    set_error(res, HttpError::not_found, "no such path: " + req.path);
    return false;
  }
  const RouteRow& row = route_row(found.id);
  const std::string allowed(row.method);
  if (req.method != allowed) {
    set_error(res, HttpError::method_not_allowed,
              req.method + " is not allowed on " + req.path + "; use " + allowed);
    res.set_header("Allow", allowed);
    return false;
  }
  if (const std::string why = unknown_params(row, req); !why.empty()) {
    set_error(res, HttpError::bad_request, why);
    return false;
  }
  return true;
}

std::optional<nlohmann::json> HttpServer::Impl::read_json_body(const Request& req,
                                                               const BodyFraming& check,
                                                               detail::Connection* conn,
                                                               Response& res) const {
  if (check.length == 0) return nlohmann::json();  // null when empty
  std::string text;
  if (conn == nullptr || !conn->stream.read_body(check.length, text)) {
    close_after_reply(req, conn);
    set_error(res, HttpError::request_timeout, "request body not received in time");
    return std::nullopt;
  }
  if (json_depth(text) > kMaxJsonDepth) {
    set_error(res, HttpError::bad_json, "request body nests too deeply");
    return std::nullopt;
  }
  ParsedJson parsed = parse_json_text(text);
  if (!parsed.error.empty()) {
    set_error(res, HttpError::bad_json, "request body " + parsed.error);
    return std::nullopt;
  }
  if (!parsed.value.is_object()) {
    set_error(res, HttpError::bad_body, "request body must be a JSON object");
    return std::nullopt;
  }
  return std::move(parsed.value);
}

void HttpServer::Impl::serve_api(RouteId id, const Route& route, const Request& req, Response& res,
                                 const nlohmann::json& body) {
  const Bulk bulk = id == RouteId::none ? Bulk::no : route_row(id).bulk;
  if (bulk == Bulk::always || (bulk == Bulk::with_format && req.has_param("format"))) {
    serve_bulk(id, route, req, res);
    return;
  }
  std::optional<std::string> format;
  if (req.has_param("format")) format = req.get_param_value("format");
  const Service::ExportParams export_params = export_params_of(req);
  switch (id) {
    case RouteId::start:
      apply(service.start_session(body), res);
      return;
    case RouteId::stop:
      apply(service.stop_session(), res);
      return;
    case RouteId::fit:
      apply(service.fit(body), res);
      return;
    case RouteId::verify:
      apply(service.verify(body), res);
      return;
    case RouteId::device:
      apply(service.device(), res);
      return;
    case RouteId::device_config:
      apply(service.device_config(body), res);
      return;
    case RouteId::selftest:
      apply(service.selftest(), res);
      return;
    case RouteId::result:
      apply(service.result_with({}, format, export_params), res);
      return;
    case RouteId::status:
      set_json(res, 200, service.status());
      return;
    case RouteId::samples:
    case RouteId::session_samples:
      break;  // a bulk reply, above
    case RouteId::sessions:
      apply(service.sessions(), res);
      return;
    case RouteId::session:
      apply(service.session(route.argument), res);
      return;
    case RouteId::session_result:
      apply(service.result_with(route.argument, format, export_params), res);
      return;
    case RouteId::results:
      apply(service.results(req.has_param("since")
                                ? std::optional<std::string>(req.get_param_value("since"))
                                : std::nullopt),
            res);
      return;
    case RouteId::health:
      set_json(res, 200, {{"ok", true}});
      return;
    case RouteId::metrics:
      res.status = 200;
      res.set_content(service.metrics() + http_metrics(), "text/plain; version=0.0.4");
      return;
    case RouteId::events:
      serve_events(res);
      return;
    case RouteId::page:
      serve_asset("index.html", res);
      return;
    case RouteId::asset:
      serve_asset(route.argument, res);
      return;
    case RouteId::none:
      break;
  }
  set_error(res, HttpError::not_found, "no such path: " + req.path);
}

Reply HttpServer::Impl::bulk_reply(RouteId id, const Route& route, const Request& req) {
  if (id == RouteId::samples) {
    const auto from = sample_index(req, "from");
    if (!from) {
      return error_reply(HttpError::bad_request,
                         "from must be a sample index: an integer from 0 to 999999999999999999");
    }
    return service.samples(*from);
  }
  if (id == RouteId::session_samples) return service.session_samples(route.argument);
  return service.result_with(id == RouteId::session_result ? route.argument : std::string(),
                             req.get_param_value("format"), export_params_of(req));
}

namespace {

// One download slot of HttpServer's bounded count, given back exactly once.
class BulkSlot {
 public:
  explicit BulkSlot(std::atomic<std::size_t>& active) : active_(active) {}
  ~BulkSlot() { release(); }
  BulkSlot(const BulkSlot&) = delete;
  BulkSlot& operator=(const BulkSlot&) = delete;
  void release() {
    if (!released_.exchange(true)) --active_;
  }

 private:
  std::atomic<std::size_t>& active_;
  std::atomic<bool> released_{false};
};

}  // namespace

void HttpServer::Impl::serve_bulk(RouteId id, const Route& route, const Request& req,
                                  Response& res) {
  // Taken before the service makes anything, so a refused download costs nothing either.
  std::size_t bulk = active_bulk.load();
  do {
    if (bulk >= max_bulk) {
      set_error(res, HttpError::too_many_downloads,
                "at most " + std::to_string(max_bulk) + " downloads at a time");
      res.set_header("Retry-After", "2");
      return;
    }
  } while (!active_bulk.compare_exchange_weak(bulk, bulk + 1));
  // Given back once: when the body's last piece is made, before httplib writes the final chunk
  // (waiting for httplib to destroy the content provider let a client that had the whole reply
  // find its own slot still taken, and its next download refused); else when the last holder
  // lets go: here for a reply with no body to write, or with the provider of one cut short.
  const auto slot = std::make_shared<BulkSlot>(active_bulk);
  Reply reply = bulk_reply(id, route, req);
  if (reply.status == 200 && !reply.stream && reply.text) {
    // Written piece-wise too, so the slot is held until the client has it.
    reply.stream = [text = std::move(*reply.text)](std::string& piece) mutable {
      piece.swap(text);
      text.clear();
      return true;
    };
    reply.text.reset();
  }
  if (reply.stream) {
    reply.stream = [slot, stream = std::move(reply.stream)](std::string& piece) {
      const bool more = stream(piece);
      if (!more || piece.empty()) slot->release();
      return more;
    };
  }
  apply(reply, res);
}

void HttpServer::Impl::serve_asset(const std::string& name, Response& res) {
  const detail::StaticAsset* asset = find_asset(name);
  if (asset == nullptr) {
    set_error(res, HttpError::not_found, "no such page file: " + name);
    return;
  }
  res.status = 200;
  res.set_content(reinterpret_cast<const char*>(asset->data), asset->size, asset->content_type);
  res.set_header("Content-Security-Policy", kPagePolicy);
  res.set_header("X-Frame-Options", "DENY");
}

void HttpServer::Impl::serve_events(Response& res) {
  // Each stream holds a worker for its life: keep some workers for /status and the rest.
  std::size_t streams = active_streams.load();
  do {
    if (streams >= max_streams) {
      set_error(res, HttpError::too_many_streams,
                "at most " + std::to_string(max_streams) + " /events streams at a time");
      res.set_header("Retry-After", "2");
      return;
    }
  } while (!active_streams.compare_exchange_weak(streams, streams + 1));

  res.status = 200;
  res.set_header("X-Accel-Buffering", "no");
  if (auto* conn = detail::ConnectionServer::current_connection()) {
    // A stream lasts; a page reads it as it comes, so one taking nothing for write_timeout is gone.
    conn->stream.allow_unbounded_reply(options.write_timeout);
  }
  const auto interval = std::max(options.events_interval, std::chrono::milliseconds(10));
  res.set_chunked_content_provider(
      "text/event-stream",
      [this, interval](std::size_t, httplib::DataSink& sink) {
        if (server.stopping()) {
          sink.done();
          return true;
        }
        std::string event;
        try {
          event = "event: status\ndata: " + to_json_text(service.status()) + "\n\n";
        } catch (const std::exception& e) {
          log(3, "/events status failed: " + printable(e.what()));
          return false;  // ends the stream
        }
        if (!sink.write(event.data(), event.size())) return false;  // the client went away
        std::unique_lock lock(state_mutex);
        state_changed.wait_for(lock, interval, [this] { return server.stopping(); });
        if (server.stopping()) sink.done();
        return true;
      },
      [this](bool) { --active_streams; });
}

std::string HttpServer::Impl::http_metrics() const {
  PrometheusText out;
  out.family("http_requests_total", "counter", "HTTP replies sent, by status code.");
  for (std::size_t code = 100; code < status_counts.size(); ++code) {
    const std::uint64_t n = status_counts[code].load();
    if (n != 0) out.sample("http_requests_total", "code=\"" + std::to_string(code) + "\"", n);
  }
  const auto& c = const_cast<detail::ConnectionServer&>(server).counters();
  out.metric("http_connections_open", "gauge", "Open HTTP connections.", c.open.load());
  out.metric("http_connections_accepted_total", "counter", "HTTP connections accepted.",
             c.accepted.load());
  out.family("http_connections_refused_total", "counter", "Connections refused, by reason.");
  out.sample("http_connections_refused_total", "reason=\"too_many\"", c.refused_too_many.load());
  out.sample("http_connections_refused_total", "reason=\"busy\"", c.refused_busy.load());
  out.family("http_header_rejects_total", "counter", "Requests refused while reading headers.");
  out.sample("http_header_rejects_total", "reason=\"too_large\"", c.header_too_large.load());
  out.sample("http_header_rejects_total", "reason=\"timeout\"", c.header_timeout.load());
  out.sample("http_header_rejects_total", "reason=\"bare_lf\"", c.header_bare_lf.load());
  out.sample("http_header_rejects_total", "reason=\"control_byte\"", c.header_control.load());
  out.metric("http_body_timeouts_total", "counter",
             "Requests whose body did not arrive within read_timeout (408).",
             c.body_timeout.load());
  out.metric("http_idle_closed_total", "counter", "Keep-alive connections closed when idle.",
             c.idle_closed.load());
  out.metric("http_accept_pauses_total", "counter",
             "Accepts paused for lack of file descriptors or kernel memory.",
             c.accept_pauses.load());
  out.metric("http_accept_paused", "gauge", "1 while accepting is paused so.",
             c.accept_paused.load() ? 1 : 0);
  out.metric("http_event_streams", "gauge", "Open /events streams.", active_streams.load());
  out.metric("http_bulk_replies", "gauge",
             "Downloads (/samples, /sessions/{id}/samples, exports) being made or written.",
             active_bulk.load());
  return out.str();
}

std::vector<RouteInfo> route_table() {
  std::vector<RouteInfo> routes;
  for (const RouteRow& row : kRoutes) {
    RouteInfo info{std::string(row.method), std::string(row.path), {}, row.any_params};
    for (std::string_view param : row.params) info.params.emplace_back(param);
    routes.push_back(std::move(info));
  }
  return routes;
}

// ---------------------------------------------------------------- HttpServer

namespace {
ServerOptions checked(ServerOptions options) {
  if (options.token && options.token->empty()) {
    throw std::invalid_argument("the bearer token is empty; give a non-empty token or none");
  }
  if (!options.token && !is_loopback_host(options.host)) {
    throw std::invalid_argument(
        "refusing to listen on '" + options.host +
        "' without a token: a listener beyond loopback needs a bearer token" +
        (options.token_ways.empty() ? std::string() : "; give one with " + options.token_ways));
  }
  if (options.port < 0 || options.port > 65535) {
    throw std::invalid_argument("port " + std::to_string(options.port) + " is out of range");
  }
  if (options.worker_threads == 0) throw std::invalid_argument("worker_threads must be >= 1");
  if (options.max_connections == 0) throw std::invalid_argument("max_connections must be >= 1");
  if (options.read_timeout.count() <= 0 || options.write_timeout.count() <= 0 ||
      options.download_stall_timeout.count() <= 0) {
    throw std::invalid_argument("read, write and download stall timeouts must be positive");
  }
  return options;
}
}  // namespace

HttpServer::HttpServer(Service& service, ServerOptions options)
    : impl_(std::make_unique<Impl>(service, checked(std::move(options)))) {}

HttpServer::~HttpServer() {
  stop();
}

int HttpServer::bind() {
  impl_->port = impl_->server.bind_listener(impl_->options.host, impl_->options.port);
  return impl_->port;
}

void HttpServer::set_token(std::string token) {
  if (!impl_->options.token) throw std::logic_error("set_token on a server made without a token");
  if (token.empty()) throw std::invalid_argument("the bearer token is empty");
  std::lock_guard lock(impl_->token_mutex);
  impl_->options.token = std::move(token);
}

int HttpServer::port() const {
  return impl_->port;
}

std::uint64_t HttpServer::accept_pauses() const {
  return impl_->server.counters().accept_pauses.load();
}

void HttpServer::serve() {
  {
    std::lock_guard lock(impl_->state_mutex);
    if (impl_->stop_requested) return;
    if (impl_->state != Impl::State::created) throw std::logic_error("serve() called twice");
    if (impl_->port < 0) throw std::logic_error("serve() before bind()");
    impl_->state = Impl::State::serving;
  }
  try {
    impl_->server.run();
  } catch (...) {
    std::lock_guard lock(impl_->state_mutex);
    impl_->state = Impl::State::done;
    impl_->state_changed.notify_all();
    throw;
  }
  std::lock_guard lock(impl_->state_mutex);
  impl_->state = Impl::State::done;
  impl_->state_changed.notify_all();
}

void HttpServer::stop() {
  {
    std::lock_guard lock(impl_->state_mutex);
    impl_->stop_requested = true;
  }
  impl_->server.request_stop();
  {
    // Taken after the stop flag is set, so no stream is between its check and its wait.
    std::lock_guard lock(impl_->state_mutex);
  }
  impl_->state_changed.notify_all();                         // wakes /events streams
  if (detail::ConnectionServer::on_worker_thread()) return;  // serve() joins this very thread
  std::unique_lock lock(impl_->state_mutex);
  impl_->state_changed.wait(lock, [this] { return impl_->state != Impl::State::serving; });
}

}  // namespace magcal::web
