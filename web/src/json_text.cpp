#include "magcal/web/json_text.hpp"

#include <set>
#include <vector>

namespace magcal::web {

ParsedJson parse_json_text(std::string_view text) {
  using Event = nlohmann::json::parse_event_t;
  std::vector<std::set<std::string>> open_objects;  // the keys seen in each enclosing object
  std::string repeated;
  const auto watch = [&](int, Event event, nlohmann::json& parsed) {
    if (event == Event::object_start) {
      open_objects.emplace_back();
    } else if (event == Event::object_end && !open_objects.empty()) {
      open_objects.pop_back();
    } else if (event == Event::key && repeated.empty() && !open_objects.empty() &&
               !open_objects.back().insert(parsed.get<std::string>()).second) {
      repeated = parsed.get<std::string>();
    }
    return true;
  };
  ParsedJson out{nlohmann::json::parse(text, watch, false), {}};
  if (out.value.is_discarded()) {
    out.error = "is not valid JSON";
  } else if (!repeated.empty()) {
    out.value = nlohmann::json(nlohmann::json::value_t::discarded);
    out.error = "gives the key '" + repeated + "' twice in one object";
  }
  return out;
}

}  // namespace magcal::web
