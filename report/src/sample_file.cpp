// The sample-file reader of `magcal fit`: one sample per line, the rules are in report.hpp.
#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include "magcal/report/report.hpp"

namespace magcal::report {
namespace {

bool is_blank(char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v';
}

std::string_view trim(std::string_view text) {
  while (!text.empty() && is_blank(text.front())) text.remove_prefix(1);
  while (!text.empty() && is_blank(text.back())) text.remove_suffix(1);
  return text;
}

// Splits a line into fields. A separator is a run of blanks holding at most one comma, so
// "1, 2, 3", "1 2 3" and "1,2,3" all have three fields while "1,,3" has an empty second one.
void split_fields(std::string_view line, std::vector<std::string_view>& fields) {
  fields.clear();
  line = trim(line);
  if (line.empty()) return;
  std::size_t pos = 0;
  while (true) {
    std::size_t end = pos;
    while (end < line.size() && line[end] != ',' && !is_blank(line[end])) ++end;
    fields.push_back(line.substr(pos, end - pos));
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

enum class NumberKind {
  finite,        // a number we can use
  non_finite,    // NaN or Inf spelled out
  out_of_range,  // a number too large for a double, e.g. 1e999
  not_a_number,  // anything else (including empty)
};

NumberKind parse_number(std::string_view text, double& value) {
  if (text.empty()) return NumberKind::not_a_number;
  // from_chars rejects a leading '+', which some loggers write.
  if (text.front() == '+' && text.size() > 1 && text[1] != '-') text.remove_prefix(1);
  const char* first = text.data();
  const char* last = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(first, last, value);
  if (ec == std::errc::result_out_of_range && ptr == last) return NumberKind::out_of_range;
  if (ec != std::errc() || ptr != last) return NumberKind::not_a_number;
  if (!std::isfinite(value)) return NumberKind::non_finite;
  return NumberKind::finite;
}

bool is_number_token(std::string_view text) {
  double ignored = 0;
  const NumberKind kind = parse_number(text, ignored);
  return kind != NumberKind::not_a_number;
}

std::string list_names(const std::vector<std::string>& names) {
  std::string out;
  for (std::size_t i = 0; i < names.size(); ++i) {
    if (i > 0) out += ", ";
    out += "'" + names[i] + "'";
  }
  return out;
}

bool is_index_spec(const std::string& spec) {
  return !spec.empty() &&
         std::all_of(spec.begin(), spec.end(), [](char c) { return c >= '0' && c <= '9'; });
}

// The reader's state: what has been seen so far.
enum class ReaderState {
  expecting_first_line,  // no non-comment line seen yet: the next one may be the header
  expecting_data,        // header (if any) handled, columns known or chosen by the next line
};

class SampleFileReader {
 public:
  explicit SampleFileReader(const SampleFileOptions& options) : options_(options) {
    if (!options_.columns.empty() && options_.columns.size() != 3) {
      throw SampleFileError(0, "--columns needs exactly three columns, got " +
                                   std::to_string(options_.columns.size()));
    }
    for (const std::string& spec : options_.columns) {
      if (is_index_spec(spec)) {
        if (spec.size() > 9 || std::stoul(spec) == 0) {
          throw SampleFileError(0, "column index '" + spec + "' is not a 1-based column number");
        }
      } else {
        needs_header_ = true;
      }
    }
    if (!options_.columns.empty() && !needs_header_) resolve_indices();
  }

  void feed(std::string_view line, std::size_t line_number) {
    const std::string_view trimmed = trim(line);
    if (trimmed.empty() || trimmed.front() == '#') return;
    split_fields(trimmed, fields_);
    if (state_ == ReaderState::expecting_first_line) {
      state_ = ReaderState::expecting_data;
      const bool any_number = std::any_of(fields_.begin(), fields_.end(), is_number_token);
      if (!any_number) {
        take_header(line_number);
        return;
      }
      if (needs_header_) {
        throw SampleFileError(line_number,
                              "line " + std::to_string(line_number) +
                                  ": --columns names columns but the file has no header line "
                                  "(this line holds numbers)");
      }
    }
    if (!columns_known_ && !choose_default_columns(line_number)) {
      ++file_.skipped_lines;  // only reached with skip_bad
      return;
    }
    std::string problem;
    Eigen::Vector3d sample;
    if (!parse_sample(sample, problem)) {
      if (options_.skip_bad) {
        ++file_.skipped_lines;
        return;
      }
      throw SampleFileError(line_number, "line " + std::to_string(line_number) + ": " + problem);
    }
    file_.samples.push_back(sample);
  }

  void reserve(std::size_t lines) { file_.samples.reserve(lines); }

  SampleFile finish() {
    if (needs_header_ && !file_.header) {
      throw SampleFileError(0, "--columns names columns but the file has no header line");
    }
    return std::move(file_);
  }

 private:
  void resolve_indices() {
    for (std::size_t i = 0; i < 3; ++i) file_.columns[i] = std::stoul(options_.columns[i]) - 1;
    columns_known_ = true;
  }

  void take_header(std::size_t line_number) {
    std::vector<std::string> names;
    names.reserve(fields_.size());
    for (std::string_view field : fields_) names.emplace_back(field);
    file_.header = names;
    if (options_.columns.empty() || !needs_header_) return;
    for (std::size_t i = 0; i < 3; ++i) {
      const std::string& spec = options_.columns[i];
      if (is_index_spec(spec)) {
        file_.columns[i] = std::stoul(spec) - 1;
        continue;
      }
      const auto found = std::find(names.begin(), names.end(), spec);
      if (found == names.end()) {
        throw SampleFileError(line_number, "no column named '" + spec + "'; the header (line " +
                                               std::to_string(line_number) +
                                               ") has: " + list_names(names));
      }
      file_.columns[i] = static_cast<std::size_t>(found - names.begin());
    }
    columns_known_ = true;
  }

  // No --columns: the first three fields of the first data line that are numbers. Returns
  // false (with skip_bad; throws otherwise) when the line has fewer than three; the next line
  // then decides.
  bool choose_default_columns(std::size_t line_number) {
    std::size_t found = 0;
    std::array<std::size_t, 3> chosen{};
    for (std::size_t i = 0; i < fields_.size() && found < 3; ++i) {
      if (is_number_token(fields_[i])) chosen[found++] = i;
    }
    if (found < 3) {
      if (options_.skip_bad) return false;
      std::string problem =
          fields_.size() < 3
              ? "too few fields (" + std::to_string(fields_.size()) + "), a sample needs 3"
              : "only " + std::to_string(found) + " of its fields are numbers, a sample needs 3";
      for (std::string_view field : fields_) {
        if (!is_number_token(field)) {
          problem += "; '" + std::string(field) + "' is not a number";
          break;
        }
      }
      throw SampleFileError(line_number, "line " + std::to_string(line_number) + ": " + problem);
    }
    file_.columns = chosen;
    columns_known_ = true;
    return true;
  }

  bool parse_sample(Eigen::Vector3d& sample, std::string& problem) const {
    for (std::size_t axis = 0; axis < 3; ++axis) {
      const std::size_t column = file_.columns[axis];
      if (column >= fields_.size()) {
        problem = fields_.size() < 3
                      ? "too few fields (" + std::to_string(fields_.size()) + "), a sample needs 3"
                      : "column " + std::to_string(column + 1) + " is beyond the line's " +
                            std::to_string(fields_.size()) + " fields";
        return false;
      }
      const std::string_view text = fields_[column];
      double value = 0;
      const NumberKind kind = text.empty() ? NumberKind::not_a_number : parse_number(text, value);
      if (kind == NumberKind::finite) {
        sample[static_cast<Eigen::Index>(axis)] = value;
        continue;
      }
      // The error path only: build the message.
      const std::string where = "field " + std::to_string(column + 1);
      const std::string quoted = " '" + std::string(text) + "'";
      switch (kind) {
        case NumberKind::non_finite:
          problem = where + quoted + " is not a finite number";
          break;
        case NumberKind::out_of_range:
          problem = where + quoted + " is out of range";
          break;
        case NumberKind::not_a_number:
        case NumberKind::finite:
          problem = text.empty() ? where + " is empty" : where + quoted + " is not a number";
          break;
      }
      return false;
    }
    return true;
  }

  const SampleFileOptions& options_;
  SampleFile file_;
  ReaderState state_ = ReaderState::expecting_first_line;
  bool needs_header_ = false;   // some column is given by name
  bool columns_known_ = false;  // file_.columns holds the columns to read
  std::vector<std::string_view> fields_;
};

}  // namespace

SampleFile read_sample_file(std::istream& in, const SampleFileOptions& options) {
  // Read everything first, then split lines in memory: per-line std::getline was the reader's
  // main cost on a 1e5-line file.
  std::string text;
  char chunk[1 << 16];
  while (in.read(chunk, sizeof chunk) || in.gcount() > 0) {
    text.append(chunk, static_cast<std::size_t>(in.gcount()));
  }
  if (in.bad()) throw SampleFileError(0, "read error");

  SampleFileReader reader(options);
  reader.reserve(static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n')) + 1);
  std::string_view all(text);
  // A UTF-8 byte order mark (spreadsheet CSV exports write one) would glue onto the first name.
  if (all.substr(0, 3) == "\xEF\xBB\xBF") all.remove_prefix(3);
  std::size_t line_number = 0;
  std::size_t start = 0;
  while (start < all.size()) {
    std::size_t end = all.find('\n', start);
    if (end == std::string_view::npos) end = all.size();
    ++line_number;
    reader.feed(all.substr(start, end - start), line_number);
    start = end + 1;
  }
  return reader.finish();
}

std::vector<std::string> parse_column_list(const std::string& text) {
  std::vector<std::string> columns;
  std::size_t start = 0;
  while (true) {
    const std::size_t comma = text.find(',', start);
    const std::string entry(trim(std::string_view(text).substr(
        start, comma == std::string::npos ? std::string::npos : comma - start)));
    if (entry.empty()) throw std::invalid_argument("--columns '" + text + "' has an empty entry");
    columns.push_back(entry);
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  if (columns.size() != 3) {
    throw std::invalid_argument("--columns '" + text + "' needs exactly three columns, got " +
                                std::to_string(columns.size()));
  }
  return columns;
}

}  // namespace magcal::report
