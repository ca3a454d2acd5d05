// Splitting lines into fields and header names, quoting file text in messages.
#include "text_fields.hpp"

namespace magcal::input::detail {

namespace {

// A field written in double quotes (spreadsheet and pandas exports: "-0.0969686") without them.
std::string_view unquoted(std::string_view field) {
  if (field.size() >= 2 && field.front() == '"' && field.back() == '"')
    return field.substr(1, field.size() - 2);
  return field;
}

// The end of a field starting at `pos`: the next separator, or for a quoted field the end of
// its closing quote (so a quoted field may hold blanks and commas).
std::size_t field_end(std::string_view line, std::size_t pos) {
  if (line[pos] == '"') {
    const std::size_t close = line.find('"', pos + 1);
    if (close != std::string_view::npos) return close + 1;
  }
  std::size_t end = pos;
  while (end < line.size() && line[end] != ',' && !is_blank(line[end])) ++end;
  return end;
}

}  // namespace

std::string in_quotes(std::string_view text) {
  std::string out = "'";
  for (const char c : text) {
    const auto byte = static_cast<unsigned char>(c);
    if (byte < 0x20 || byte == 0x7f) {
      constexpr char kHex[] = "0123456789abcdef";
      out += "\\x";
      out += kHex[byte >> 4];
      out += kHex[byte & 0xf];
    } else {
      out += c;
    }
  }
  return out + "'";
}

std::string list_names(const std::vector<std::string>& names) {
  std::string out;
  for (std::size_t i = 0; i < names.size(); ++i) {
    if (i > 0) out += ", ";
    out += in_quotes(names[i]);
  }
  return out;
}

void split_fields(std::string_view line, std::vector<std::string_view>& fields) {
  fields.clear();
  line = trim(line);
  if (line.empty()) return;
  std::size_t pos = 0;
  while (true) {
    std::size_t end = field_end(line, pos);
    fields.push_back(unquoted(line.substr(pos, end - pos)));
    if (end == line.size()) return;
    // Consume the separator: blanks, then at most one comma, then blanks.
    while (end < line.size() && is_blank(line[end])) ++end;
    if (end < line.size() && line[end] == ',') {
      ++end;
      while (end < line.size() && is_blank(line[end])) ++end;
      if (end == line.size()) {  // a trailing comma leaves an empty last field
        fields.push_back(line.substr(end, 0));
        return;
      }
    }
    pos = end;
  }
}

std::vector<std::string> header_names(std::string_view line, char separator) {
  line = trim(line);
  if (separator != ';') {
    if (line.find(',') != std::string_view::npos) {
      separator = ',';
    } else if (line.find('\t') != std::string_view::npos) {
      separator = '\t';
    } else {
      std::vector<std::string_view> fields;
      split_fields(line, fields);
      return {fields.begin(), fields.end()};
    }
  }
  std::vector<std::string> names;
  std::size_t pos = 0;
  bool quoted = false;
  for (std::size_t i = 0; i <= line.size(); ++i) {
    if (i < line.size() && line[i] == '"') quoted = !quoted;
    if (i == line.size() || (line[i] == separator && !quoted)) {
      names.emplace_back(unquoted(trim(line.substr(pos, i - pos))));
      pos = i + 1;
    }
  }
  return names;
}

}  // namespace magcal::input::detail
