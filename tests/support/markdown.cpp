#include "markdown.hpp"

#include <sstream>
#include <vector>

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

std::string section(const std::string& doc, const std::string& heading) {
  const auto start = doc.find("\n" + heading + "\n");
  if (start == std::string::npos) return {};
  const auto body = start + heading.size() + 2;
  const auto end = doc.find("\n## ", body);
  return doc.substr(body, end == std::string::npos ? std::string::npos : end - body);
}

std::string json_sketch(const std::string& text) {
  const auto open = text.find("```json\n");
  if (open == std::string::npos) return {};
  const auto close = text.find("```", open + 8);
  return text.substr(open + 8, close - open - 8);
}

std::set<std::string> sketch_keys(const std::string& sketch) {
  std::set<std::string> keys;
  std::vector<std::string> prefixes;
  std::string last_key;
  for (std::size_t i = 0; i < sketch.size(); ++i) {
    const char c = sketch[i];
    if (c == '"') {
      const auto end = sketch.find('"', i + 1);
      if (end == std::string::npos) break;
      const std::string word = sketch.substr(i + 1, end - i - 1);
      std::size_t next = end + 1;
      while (next < sketch.size() && (sketch[next] == ' ' || sketch[next] == '\n')) ++next;
      if (next < sketch.size() && sketch[next] == ':') {
        keys.insert((prefixes.empty() ? "" : prefixes.back()) + word);
        last_key = word;
      }
      i = end;
    } else if (c == '{') {
      prefixes.push_back(prefixes.empty() ? "" : prefixes.back() + last_key + ".");
    } else if (c == '}' && !prefixes.empty()) {
      prefixes.pop_back();
    }
  }
  return keys;
}

std::set<std::string> sketch_alternatives(const std::string& sketch, const std::string& key) {
  std::set<std::string> values;
  const auto at = sketch.find("\"" + key + "\":");
  if (at == std::string::npos) return values;
  const auto from = at + key.size() + 3;
  const std::string line = sketch.substr(from, sketch.find('\n', from) - from);
  for (std::size_t open = line.find('"'); open != std::string::npos;
       open = line.find('"', open + 1)) {
    const auto close = line.find('"', open + 1);
    if (close == std::string::npos) break;
    const std::string quoted = line.substr(open + 1, close - open - 1);
    std::size_t begin = 0;
    for (std::size_t bar; (bar = quoted.find('|', begin)) != std::string::npos; begin = bar + 1)
      values.insert(quoted.substr(begin, bar - begin));
    values.insert(quoted.substr(begin));
    open = close;
  }
  return values;
}

}  // namespace magcal::testing
