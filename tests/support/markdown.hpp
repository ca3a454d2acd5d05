// How tests read the project's Markdown docs (web/API.md, the READMEs) to hold them against the
// code's tables: the names a doc writes as code, and the rows of one of its tables.
#pragma once

#include <string>
#include <string_view>
#include <vector>

namespace magcal::testing {

// True when `doc` writes `name` as code, in backticks: `NAME`.
bool names_as_code(const std::string& doc, std::string_view name);

// The rows of the table whose header line is `header` (as written, "| status | code | when |"),
// each as its cells, spaces around them cut; empty when the doc has no such table.
std::vector<std::vector<std::string>> table_rows(const std::string& doc, const std::string& header);

}  // namespace magcal::testing
