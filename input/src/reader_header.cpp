// What the lines before the data say of the file: the header (its columns, its width against
// the first data line, its unit, its repeats in joined files) and the "# chip:" comment.
#include <algorithm>
#include <string>

#include "column_names.hpp"
#include "magcal/enum_names.hpp"
#include "numbers.hpp"
#include "sample_reader.hpp"
#include "text_fields.hpp"

namespace magcal::input::detail {

namespace {

constexpr char kHeaderMismatchAdvice[] =
    ": its names cannot be matched to the fields; choose the columns by number with --columns";

}  // namespace

void SampleFileReader::take_chip_comment(std::string_view comment, std::size_t line_number) {
  if (!comment.starts_with(kChipCommentPrefix)) return;
  std::string_view name = trim(comment.substr(kChipCommentPrefix.size()));
  ChipSource source = ChipSource::device;
  if (const auto open = name.rfind(" ("); open != std::string_view::npos && name.ends_with(')')) {
    if (const auto said = parse_chip_source(name.substr(open + 2, name.size() - open - 3))) {
      source = *said;
      name = trim(name.substr(0, open));
    }
  }
  const std::string line = "line " + std::to_string(line_number);
  if (chip_line_ != 0 && !same_name_any_case(name, file_.chip)) {
    throw SampleFileError(line_number, line + " names the chip " + in_quotes(name) + ", line " +
                                           std::to_string(chip_line_) + " " +
                                           in_quotes(file_.chip) +
                                           ": one file's samples are of one chip (files of "
                                           "two sensors joined?)");
  }
  if (chip_line_ == 0 && first_data_line_ != 0) {
    file_.warnings.push_back(line + " names the chip " + in_quotes(name) +
                             " after data lines (from line " + std::to_string(first_data_line_) +
                             "), taken as that chip's too");
  }
  if (chip_line_ == 0) chip_line_ = line_number;
  file_.chip = std::string(name);
  file_.chip_source = std::max(file_.chip_source, source);  // identified only if all say so
}

void SampleFileReader::take_header(std::size_t line_number, std::string_view text) {
  const std::vector<std::string> names = header_names(text, semicolon_separated_ ? ';' : ',');
  file_.header = names;
  header_line_ = line_number;
  warnings_before_header_ = file_.warnings.size();
  if (options_.columns.empty()) {
    if (const auto columns = named_columns(names)) {
      file_.columns = *columns;
      columns_known_ = true;
      header_chose_columns_ = true;
      return;
    }
    // The default columns are chosen on the first data line; warn_if_other_sensor then.
    return;
  }
  if (!needs_header_) {
    warn_if_other_sensor();
    return;
  }
  for (std::size_t i = 0; i < 3; ++i) {
    const std::string& spec = options_.columns[i];
    if (is_index_spec(spec)) {
      file_.columns[i] = std::stoul(spec) - 1;
      continue;
    }
    // A problem is said on the first data line (or at the end): a line of names before it
    // would show this one to be a title, read past.
    const std::string where = "the header (line " + std::to_string(line_number) + ")";
    const std::vector<std::size_t> found = columns_named(names, spec);
    if (found.empty()) {
      header_columns_problem_ =
          "no column named " + in_quotes(spec) + "; " + where + " has: " + list_names(names);
      return;
    }
    if (found.size() > 1) {
      std::vector<std::string> alike;
      for (const std::size_t column : found) alike.push_back(names[column]);
      header_columns_problem_ = in_quotes(spec) + " names " + std::to_string(found.size()) +
                                " columns of " + where + ", names compared without case and " +
                                "'_', '.', '-', ' ': " + list_names(alike) +
                                "; give the one meant as written";
      return;
    }
    file_.columns[i] = found.front();
  }
  header_columns_problem_ = repeated_column_problem();
  if (!header_columns_problem_.empty()) return;
  columns_known_ = true;
  header_chose_columns_ = true;
  warn_if_other_sensor();
}

void SampleFileReader::take_header_unit() {
  // JSON lines name their values by keys as a header names its columns: one rule for both.
  std::array<std::string, 3> fitted;  // the fitted columns' names, or the keys holding them
  if (json_keys_) {
    for (std::size_t i = 0; i < 3; ++i) {
      if ((*json_keys_)[i].empty()) return;
      fitted[i] = (*json_keys_)[i].back();
    }
  } else if (file_.header) {
    for (std::size_t i = 0; i < 3; ++i) {
      if (file_.columns[i] >= file_.header->size()) return;
      fitted[i] = (*file_.header)[file_.columns[i]];
    }
  } else {
    return;
  }
  std::array<std::optional<AxisColumn>, 3> named;
  std::string listed;
  for (std::size_t i = 0; i < 3; ++i) {
    named[i] = unit_named_column(fitted[i]);
    if (!named[i]) return;  // not all named by unit: the names fix none
    listed += (i == 0 ? "" : ", ") + fitted[i];
  }
  const Unit unit = named[0]->unit;
  const std::size_t line = json_keys_ ? json_keys_line_ : header_line_;
  const std::string where = (json_keys_ ? "the JSON keys (line " : "the header (line ") +
                            std::to_string(line) + ")" + (json_keys_ ? " name" : " names");
  const std::string what = json_keys_ ? " the fitted values " : " the fitted columns ";
  if (named[1]->unit != unit || named[2]->unit != unit)
    throw SampleFileError(line,
                          where + what + listed + " in different units: one fit needs one unit");
  if (file_.unit != Unit::unknown && file_.unit != unit)
    throw SampleFileError(
        line, where + what + listed + ", in " + to_string(unit) + ", but " + file_.unit_source);
  file_.unit = unit;
  file_.unit_source =
      (json_keys_ ? "its JSON keys name the values " : "its header names the columns ") + listed;
}

bool SampleFileReader::repeats_header(std::string_view text, std::size_t line_number) const {
  if (std::any_of(fields_.begin(), fields_.end(), is_number_token)) return false;
  const std::vector<std::string> names = header_names(text, semicolon_separated_ ? ';' : ',');
  if (names == *file_.header) return true;
  const std::optional<Unit> unit = fitted_columns_unit(names);
  const std::optional<Unit> header_unit = fitted_columns_unit(*file_.header);
  if (!unit || unit == header_unit) return false;
  const auto fitted = [&](const std::vector<std::string>& n) {
    std::string listed;
    for (std::size_t i = 0; i < 3; ++i)
      listed += (i == 0 ? "" : ", ") + (file_.columns[i] < n.size() ? n[file_.columns[i]] : "-");
    return listed;
  };
  throw SampleFileError(line_number,
                        "line " + std::to_string(line_number) + " names the fitted columns " +
                            fitted(names) + ", in " + to_string(*unit) + ", the header (line " +
                            std::to_string(header_line_) + ") " + fitted(*file_.header) +
                            ": one fit needs one unit (files in two units joined?)");
}

std::optional<Unit> SampleFileReader::fitted_columns_unit(
    const std::vector<std::string>& names) const {
  std::optional<Unit> unit;
  for (std::size_t i = 0; i < 3; ++i) {
    if (file_.columns[i] >= names.size()) return std::nullopt;
    const auto named = unit_named_column(names[file_.columns[i]]);
    if (!named || (unit && named->unit != *unit)) return std::nullopt;
    unit = named->unit;
  }
  return unit;
}

bool SampleFileReader::header_width_matches() const {
  std::size_t name_count = file_.header->size();
  std::size_t field_count = fields_.size();
  if (name_count > 0 && file_.header->back().empty()) --name_count;
  if (field_count > 0 && fields_.back().empty()) --field_count;
  return name_count == field_count;
}

std::string SampleFileReader::header_width_problem(std::size_t line_number) const {
  return "the header (line " + std::to_string(header_line_) + ") has " +
         std::to_string(file_.header->size()) + " names but line " + std::to_string(line_number) +
         ", the first data line, has " + std::to_string(fields_.size()) + " fields";
}

bool SampleFileReader::header_fits_line(std::size_t line_number) {
  if (header_width_matches()) return true;
  const std::string problem = header_width_problem(line_number) + kHeaderMismatchAdvice;
  if (!options_.skip_bad) throw SampleFileError(line_number, problem);
  if (header_mismatch_line_ == 0) {
    header_mismatch_line_ = line_number;
    header_mismatch_ = problem;
  }
  return false;
}

void SampleFileReader::warn_if_other_sensor() {
  if (!file_.header) return;
  const std::vector<std::string>& names = *file_.header;
  for (std::size_t column : file_.columns) {
    if (column < names.size() && other_sensor_axis(names[column])) {
      // Chosen by --columns, the advice to choose them is already taken: only what they are.
      file_.warnings.push_back("the fitted columns include " + in_quotes(names[column]) +
                               ", named like another sensor's (accelerometer or gyroscope), "
                               "not a magnetometer's" +
                               (options_.columns.empty() ? "; choose them with --columns" : ""));
      return;
    }
  }
}

}  // namespace magcal::input::detail
