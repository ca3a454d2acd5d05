// How tests read the project's Markdown docs (web/API.md, the READMEs) to hold them against the
// code's tables: the names a doc writes as code, the rows of one of its tables, a "## ..."
// section, its ```json sketches, the keys they name and the values they list for a key.
#pragma once

#include <set>
#include <string>
#include <string_view>
#include <vector>

namespace magcal::testing {

// True when `doc` writes `name` as code, in backticks: `NAME`.
bool names_as_code(const std::string& doc, std::string_view name);

// The rows of the table whose header line is `header` (as written, "| status | code | when |"),
// each as its cells, spaces around them cut; empty when the doc has no such table.
std::vector<std::vector<std::string>> table_rows(const std::string& doc, const std::string& header);

// The text of the section under `heading` (a whole "## ..." line), up to the next "## ".
std::string section(const std::string& doc, const std::string& heading);
// The first ```json block of `text`.
std::string json_sketch(const std::string& text);
// Dotted key paths of a JSON sketch: "device", "device.path", ... (a key is a quoted string
// followed by ':', its object's braces give it its path).
std::set<std::string> sketch_keys(const std::string& sketch);
// The quoted values a sketch lists for the first `"key":`, up to the end of its line, split at
// '|': {"collecting", "stopped"} for `"state": "collecting|stopped"`, and the strings of
// `"stop_reason": null | "requested" | ...` (null, not quoted, is left out).
std::set<std::string> sketch_alternatives(const std::string& sketch, const std::string& key);

}  // namespace magcal::testing
