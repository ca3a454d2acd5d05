#include "magcal/web/json_text.hpp"

#include <set>
#include <string>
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
  ParsedJson out;
  try {
    out.value = nlohmann::json::parse(text, watch);
  } catch (const nlohmann::json::out_of_range& error) {
    // Valid JSON, but a number no double holds (1e400): nlohmann says "number overflow
    // parsing '1e400'", and the number is what the client needs to see.
    const std::string what = error.what();
    const auto open = what.find('\'');
    const auto close = what.rfind('\'');
    const std::string number =
        open != std::string::npos && close > open ? what.substr(open + 1, close - open - 1) : "";
    out.value = nlohmann::json(nlohmann::json::value_t::discarded);
    out.error = "holds the number " + number + ", out of range (a double holds at most 1.8e308)";
    return out;
  } catch (const nlohmann::json::exception&) {
    out.value = nlohmann::json(nlohmann::json::value_t::discarded);
  }
  if (out.value.is_discarded()) {
    out.error = "is not valid JSON";
  } else if (!repeated.empty()) {
    out.value = nlohmann::json(nlohmann::json::value_t::discarded);
    out.error = "gives the key '" + repeated + "' twice in one object";
  }
  return out;
}

}  // namespace magcal::web
