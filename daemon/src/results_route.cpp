// GET /results?since=SEQ|TIME: the fits and verifications a collector has not seen yet, each
// with its own result_seq from one counter. A collector keeps the reply's next_since and asks
// again with it; nothing is lost between two polls, since result_seq only grows (a restart
// resumes from the largest one on disk).
#include <cctype>
#include <chrono>
#include <string>

#include "api_errors.hpp"
#include "daemon_service.hpp"

namespace magcal::daemon {

namespace {

// Results per reply: a collector far behind pages through them ("more": true).
constexpr std::size_t kResultsPerReply = 100;

// "2026-12-15T06:00:00Z", exactly the form fitted_at is written in (so text order is time order).
bool is_utc_time(const std::string& text) {
  static constexpr std::string_view pattern = "dddd-dd-ddTdd:dd:ddZ";
  if (text.size() != pattern.size()) return false;
  for (std::size_t i = 0; i < text.size(); ++i) {
    const bool digit = std::isdigit(static_cast<unsigned char>(text[i])) != 0;
    if (pattern[i] == 'd' ? !digit : text[i] != pattern[i]) return false;
  }
  // A time that exists: "2026-02-31" or "25:00" would compare as text with the stored times
  // and quietly select something.
  const auto field = [&text](std::size_t at, std::size_t length) {
    return static_cast<unsigned>(std::stoul(text.substr(at, length)));
  };
  const std::chrono::year_month_day date{std::chrono::year(static_cast<int>(field(0, 4))),
                                         std::chrono::month(field(5, 2)),
                                         std::chrono::day(field(8, 2))};
  return date.ok() && field(11, 2) <= 23 && field(14, 2) <= 59 && field(17, 2) <= 59;
}

}  // namespace

web::Reply DaemonService::results(const std::optional<std::string>& since) {
  std::uint64_t since_seq = 0;
  std::optional<std::string> since_time;
  if (since) {
    const bool digits = !since->empty() && since->size() <= 19 &&
                        since->find_first_not_of("0123456789") == std::string::npos;
    if (digits) {
      since_seq = std::stoull(*since);
    } else if (is_utc_time(*since)) {
      since_time = *since;
    } else {
      return api_error(400, ApiError::bad_request,
                       "since must be a result_seq (an integer >= 0) or a UTC time like "
                       "2026-12-15T06:00:00Z");
    }
  }
  std::uint64_t latest_seq = 0;
  // One more than a reply holds, to know whether there are more.
  auto entries = store_.results_since(since_seq, since_time, kResultsPerReply + 1, latest_seq);
  const bool more = entries.size() > kResultsPerReply;
  if (more) entries.resize(kResultsPerReply);
  nlohmann::json list = nlohmann::json::array();
  for (auto& entry : entries) {
    const nlohmann::json& result = entry.result;
    nlohmann::json pass = nullptr;
    if (result.contains("acceptance") && result["acceptance"].is_object())
      pass = result["acceptance"].value("pass", nlohmann::json());
    if (entry.verification) {
      nlohmann::json source = result.value("calibration_source", nlohmann::json());
      list.push_back({{"kind", "verification"},
                      {"session_id", entry.session_id},
                      {"result_seq", entry.result_seq},
                      {"verified_at", entry.made_at},
                      {"acceptance_pass", pass},
                      {"calibration_source", std::move(source)},
                      {"verification", std::move(entry.result)}});
      continue;
    }
    nlohmann::json verdict = nullptr;
    if (result.contains("quality") && result["quality"].is_object())
      verdict = result["quality"].value("verdict", nlohmann::json());
    list.push_back({{"kind", "fit"},
                    {"session_id", entry.session_id},
                    {"result_seq", entry.result_seq},
                    {"fitted_at", entry.made_at},
                    {"verdict", verdict},
                    {"acceptance_pass", pass},
                    {"result", std::move(entry.result)}});
  }
  // Without more to page through, the newest seq at the time of the look: a result stored
  // after it has a larger seq, so the next poll sees it. (Below `since` when the state dir
  // was emptied: the collector then follows the new count.)
  const std::uint64_t next = more ? list.back()["result_seq"].get<std::uint64_t>() : latest_seq;
  web::Reply reply;
  reply.body = {{"results", std::move(list)}, {"next_since", next}, {"more", more}};
  return reply;
}

}  // namespace magcal::daemon
