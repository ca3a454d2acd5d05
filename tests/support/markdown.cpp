#include "markdown.hpp"

#include <sstream>

namespace magcal::testing {

bool names_as_code(const std::string& doc, std::string_view name) {
  return doc.find("`" + std::string(name) + "`") != std::string::npos;
}

std::vector<std::vector<std::string>> table_rows(const std::string& doc,
                                                 const std::string& header) {
  std::vector<std::vector<std::string>> rows;
  const auto at = doc.find("\n" + header + "\n");
  if (at == std::string::npos) return rows;
  std::istringstream lines(doc.substr(at + header.size() + 2));
  std::string line;
  std::getline(lines, line);  // the |---| line
  while (std::getline(lines, line) && line.starts_with("|")) {
    std::vector<std::string> cells;
    std::size_t start = 1;
    for (std::size_t bar; (bar = line.find('|', start)) != std::string::npos; start = bar + 1) {
      std::string cell = line.substr(start, bar - start);
      cell.erase(0, cell.find_first_not_of(' '));
      cell.erase(cell.find_last_not_of(' ') + 1);
      cells.push_back(cell);
    }
    rows.push_back(cells);
  }
  return rows;
}

}  // namespace magcal::testing
