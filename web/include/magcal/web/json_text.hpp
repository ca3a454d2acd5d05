// A JSON text as the daemon's API reads it, shared with the clients that check a body before
// sending it (magcal run --fit-body): nlohmann alone keeps the last of a key given twice.
#pragma once

#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

namespace magcal::web {

// A parsed text, or why it is not one (value discarded then).
struct ParsedJson {
  nlohmann::json value;
  std::string error;  // "" when parsed
};

// Parses `text`; a key given twice in one object is refused: which of its values was meant
// cannot be known (the config file and --accept refuse a repeated key too).
ParsedJson parse_json_text(std::string_view text);

}  // namespace magcal::web
