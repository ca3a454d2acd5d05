// The reader's general way: every line the one-scan parse (plain_line.hpp) leaves, taken by
// feed_general's steps in order, and the checks of the whole file at its end.
#include <algorithm>
#include <cmath>
#include <functional>
#include <string>

#include "column_names.hpp"
#include "line_forms.hpp"
#include "magcal/motioncal_format.hpp"
#include "magcal/protocol/decoder.hpp"
#include "numbers.hpp"
#include "sample_reader.hpp"
#include "text_fields.hpp"

namespace magcal::input::detail {
namespace {

// MotionCal's magnetometer fields (magcal/motioncal_format.hpp), read in uT.
constexpr std::array<std::size_t, 3> kMotionCalRawColumns{kMotionCalRawFirstMagnetometerField,
                                                          kMotionCalRawFirstMagnetometerField + 1,
                                                          kMotionCalRawFirstMagnetometerField + 2};

}  // namespace

SampleFileReader::SampleFileReader(const SampleFileOptions& options, const SampleChunkSink* sink)
    : options_(options), sink_(sink) {
  if (sink_ != nullptr) chunk_.reserve(kScanChunkSamples);
  if (!options_.columns.empty() && options_.columns.size() != 3) {
    throw SampleFileError(
        0, "--columns needs exactly three columns, got " + std::to_string(options_.columns.size()));
  }
  for (const std::string& spec : options_.columns) {
    if (is_index_spec(spec)) {
      if (spec.size() > 9 || std::stoul(spec) == 0) {
        throw SampleFileError(
            0, "column index " + in_quotes(spec) + " is not a 1-based column number");
      }
    } else {
      needs_header_ = true;
    }
  }
  if (!options_.columns.empty() && !needs_header_) resolve_indices();
}

void SampleFileReader::feed_general(std::string_view line, std::size_t line_number) {
  try {
    take_general_line(line, line_number);
  } catch (const SampleFileError& error) {
    if (!semicolon_separated_ || error.line() != line_number) throw;
    // Its fields were read with ';' and ',' replaced: say what the line is as written and why.
    throw SampleFileError(line_number, error.what() + semicolon_note(line), error.binary_capture(),
                          error.bad_line());
  }
  // A ';' line read past before the header or data (a title, "Fs;50,00") decides nothing.
  if (semicolon_decided_line_ == line_number && header_line_ != line_number &&
      first_data_line_ != line_number) {
    semicolon_separated_ = false;
    semicolon_decided_line_ = 0;
  }
}

std::string SampleFileReader::semicolon_note(std::string_view line) const {
  return "; as written " + in_quotes(trim(line)) +
         ", in a file read with ';' between fields and decimal commas because line " +
         std::to_string(semicolon_decided_line_) + ", " +
         (semicolon_decided_line_ == header_line_ ? "its header" : "its first data line") +
         ", holds ';'";
}

void SampleFileReader::take_general_line(std::string_view line, std::size_t line_number) {
  const std::string_view written = line;  // a ';' file's line before its commas are read
  if (semicolon_separated_) {
    line = with_semicolons_read(line);
    if (keep_plain_line(line)) return;
  }
  std::string_view trimmed = without_timestamp(trim(line));
  if (trimmed.empty()) return;
  if (take_own_form(trimmed, line_number)) return;
  // The tag first: a line read past for its tag ("Status: ok; 50 Hz") says nothing of the
  // data's separator.
  const Record record = take_record_tag(trimmed);
  if (record == Record::ignored) return;
  trimmed = detect_semicolons(trimmed, line_number);
  const bool motioncal_raw = record == Record::motioncal_raw;
  split_fields(trimmed, fields_);
  if (motioncal_raw && !has_motioncal_fields(line_number)) return;
  if (read_past_non_data(trimmed, written, line_number, motioncal_raw)) return;
  if (!check_decimal_commas(trimmed, line_number, motioncal_raw)) return;
  if (!choose_line_columns(line_number, motioncal_raw)) return;
  take_sample(line_number, motioncal_raw);
}

bool SampleFileReader::take_own_form(std::string_view trimmed, std::size_t line_number) {
  if (trimmed.front() == '#') {
    take_chip_comment(trimmed, line_number);
    return true;
  }
  if (trimmed.front() == '{') {
    feed_json(trimmed, line_number);
    return true;
  }
  // Before the ';' test: "X: 1; Y: 2; Z: 3" is a labelled line, not a spreadsheet's.
  return take_labelled_line(trimmed, line_number);
}

std::string_view SampleFileReader::detect_semicolons(std::string_view trimmed,
                                                     std::size_t line_number) {
  if (!semicolon_separated_ && field_count_ == 0 && trimmed.find(';') != std::string_view::npos) {
    semicolon_separated_ = true;  // for now: kept only if this line is the header or data
    semicolon_decided_line_ = line_number;
    return with_semicolons_read(trimmed);
  }
  return trimmed;
}

SampleFileReader::Record SampleFileReader::take_record_tag(std::string_view& trimmed) {
  const auto tag = record_tag(trimmed);
  if (!tag) return Record::untagged;
  if (*tag != "Raw") {
    ++file_.ignored_lines;
    return Record::ignored;
  }
  trimmed.remove_prefix(tag->size() + 1);
  return Record::motioncal_raw;
}

bool SampleFileReader::has_motioncal_fields(std::size_t line_number) {
  if (fields_.size() == kMotionCalRawFields) return true;
  skip_or_throw(line_number, "a MotionCal Raw: line has " + std::to_string(kMotionCalRawFields) +
                                 " fields, this one " + std::to_string(fields_.size()));
  return false;
}

bool SampleFileReader::read_past_non_data(std::string_view trimmed, std::string_view written,
                                          std::size_t line_number, bool motioncal_raw) {
  // Before the first sample only: after it, such a line is a bad data line as any other.
  const bool before_data = field_count_ == 0 && first_labelled_line_ == 0 && !json_keys_;
  if (!motioncal_raw && before_data &&
      is_metadata_line(trimmed, without_timestamp(trim(written)), fields_,
                       semicolon_separated_ ? ';' : ',')) {
    ++file_.ignored_lines;
    return true;
  }
  if (state_ == ReaderState::expecting_first_line)
    return read_past_first_line(written, line_number);
  if (file_.header && !motioncal_raw &&
      repeats_header(without_timestamp(trim(written)), line_number)) {
    ++file_.ignored_lines;
    return true;
  }
  // Names again before any data: the line taken for the header was a title ("Logger v2; no
  // numbers here"), and the header is the line of names the data follows. Control bytes are no
  // names: a binary capture's line stays a bad data line.
  if (before_data && file_.header && !motioncal_raw &&
      std::none_of(fields_.begin(), fields_.end(), is_number_token) &&
      !holds_control_bytes(written)) {
    read_past_title(written, line_number);
    return true;
  }
  return false;
}

void SampleFileReader::read_past_title(std::string_view written, std::size_t line_number) {
  ++file_.ignored_lines;
  file_.header.reset();
  file_.warnings.resize(warnings_before_header_);
  header_line_ = 0;
  header_columns_problem_.clear();
  header_chose_columns_ = false;
  columns_known_ = false;
  file_.columns = {0, 1, 2};
  if (!options_.columns.empty() && !needs_header_) resolve_indices();
  // No data yet, so only the title can have made the file ';'-separated.
  semicolon_separated_ = false;
  semicolon_decided_line_ = 0;
  state_ = ReaderState::expecting_first_line;
  take_general_line(written, line_number);  // afresh, as the first line
}

bool SampleFileReader::read_past_first_line(std::string_view written, std::size_t line_number) {
  const auto numbers = std::count_if(fields_.begin(), fields_.end(), is_number_token);
  if (numbers == 0) {
    state_ = ReaderState::expecting_data;
    take_header(line_number, without_timestamp(trim(written)));
    return true;
  }
  // Metadata is read past before this (is_metadata_line): a line with numbers here is data.
  state_ = ReaderState::expecting_data;
  if (needs_header_) {
    throw SampleFileError(line_number,
                          "line " + std::to_string(line_number) +
                              ": --columns names columns but the file has no header line "
                              "before its first data line (this line holds numbers)");
  }
  return false;
}

bool SampleFileReader::check_decimal_commas(std::string_view trimmed, std::size_t line_number,
                                            bool motioncal_raw) {
  if (motioncal_raw || semicolon_separated_) return true;
  // A property of the file, so an error even with skip_bad: every line would be misread.
  if (field_count_ == 0 && uses_decimal_commas(trimmed)) {
    throw SampleFileError(line_number, "line " + std::to_string(line_number) + ": " +
                                           decimal_commas_problem(trimmed));
  }
  // A later line with decimal commas among decimal points: named as such, not as a field
  // count, nor read as wrong numbers when its count happens to be right ("1,5 2,5 3,5" in a
  // file of six fields). The fast path leaves every such line here (parse_plain_line); one
  // without a comma cannot be one.
  if (field_count_ != 0 && trimmed.find(',') != std::string_view::npos &&
      uses_decimal_commas(trimmed)) {
    skip_or_throw(line_number, decimal_commas_problem(trimmed));
    return false;
  }
  return true;
}

bool SampleFileReader::choose_line_columns(std::size_t line_number, bool motioncal_raw) {
  if (!header_columns_problem_.empty())
    throw SampleFileError(header_line_, header_columns_problem_);
  if (!columns_known_ && motioncal_raw && options_.columns.empty()) {
    file_.columns = kMotionCalRawColumns;
    columns_known_ = true;
  }
  // Before the sample is parsed: fields the header's names cannot be matched to would be
  // read as the wrong axes.
  if (field_count_ == 0 && header_chose_columns_ && !motioncal_raw &&
      !header_fits_line(line_number)) {
    ++file_.skipped_lines;  // only reached with skip_bad
    return false;
  }
  if (!columns_known_ && !choose_default_columns(line_number)) return false;
  return true;
}

void SampleFileReader::take_sample(std::size_t line_number, bool motioncal_raw) {
  std::string problem;
  Eigen::Vector3d sample;
  if (!parse_sample(sample, problem)) {
    skip_or_throw(line_number, problem);
    return;
  }
  // After the sample's own checks, whose messages say more ("too few fields").
  if (field_count_ != 0 && fields_.size() != field_count_) {
    skip_or_throw(line_number, std::to_string(fields_.size()) +
                                   " fields where the data lines have " +
                                   std::to_string(field_count_) + " (as line " +
                                   std::to_string(first_data_line_) + ", the first)");
    return;
  }
  if (field_count_ == 0) take_first_data_line(line_number, motioncal_raw);
  if (motioncal_raw && options_.columns.empty()) {
    sample /= kMotionCalRawPerMicrotesla;  // a division: -51 becomes the double nearest -5.1
    ++file_.microtesla_samples;
  }
  keep(sample);
}

void SampleFileReader::take_first_data_line(std::size_t line_number, bool motioncal_raw) {
  if (file_.header && !header_chose_columns_ && !motioncal_raw && !header_width_matches())
    file_.warnings.push_back(header_width_problem(line_number));
  field_count_ = fields_.size();
  // The columns are known from here on (the data lines' count is set).
  first_three_columns_ = file_.columns == std::array<std::size_t, 3>{0, 1, 2};
  first_data_line_ = line_number;
}

std::string SampleFileReader::decimal_commas_problem(std::string_view line) const {
  return in_quotes(line) + " is written with decimal commas, which would read as " +
         std::to_string(fields_.size()) +
         " fields; save the file with decimal points, or with ';' between the fields (then its "
         "commas are read as decimal points)";
}

void SampleFileReader::skip_or_throw(std::size_t line_number, const std::string& problem) {
  const std::string where = "line " + std::to_string(line_number) + ": ";
  if (line_number == unterminated_line_ && is_cut_short()) {
    ++file_.skipped_lines;
    file_.warnings.push_back(where + "left out: the last line has no line end and is cut short (" +
                             problem + "), as an interrupted capture leaves it");
    return;
  }
  if (options_.skip_bad) {
    ++file_.skipped_lines;
    return;
  }
  throw SampleFileError(line_number, where + problem, false, true);
}

bool SampleFileReader::is_cut_short() const {
  // A JSON line's fields_ are not split: any bad object after the first is a torn one.
  return json_keys_.has_value() || (field_count_ != 0 && fields_.size() <= field_count_);
}

SampleFile SampleFileReader::finish() {
  if (!pending_.empty()) settle_main_tag(std::nullopt);  // no tag on two lines: all kept
  // Every line the header was compared with was skipped for its width: none can be read.
  if (header_mismatch_line_ != 0 && field_count_ == 0 && file_.labelled_samples == 0) {
    throw SampleFileError(header_mismatch_line_,
                          header_mismatch_ + " (nor has any later line as many fields)");
  }
  if (!header_columns_problem_.empty())
    throw SampleFileError(header_line_, header_columns_problem_);
  if (needs_header_ && !file_.header && !json_keys_) {  // JSON lines name their keys
    throw SampleFileError(0, "--columns names columns but the file has no header line");
  }
  if (sink_ == nullptr) {
    file_.sample_count = file_.samples.size();
  } else if (!chunk_.empty()) {
    hand_on_chunk();
  }
  if (file_.microtesla_samples > 0 && file_.microtesla_samples != file_.sample_count) {
    throw SampleFileError(
        0, "the file mixes " + std::to_string(file_.microtesla_samples) +
               " MotionCal Raw: lines (0.1 uT each) with " +
               std::to_string(file_.sample_count - file_.microtesla_samples) +
               " data lines of another form, whose unit is not known: one fit needs one unit");
  }
  check_labelled_forms();
  if (file_.microtesla_samples > 0) {
    file_.unit = Unit::microtesla;
    file_.unit_source = "MotionCal Raw: lines carry 0.1 uT, read in uT";
  }
  // A header before labelled lines (a sketch's banner, "HMC5883 Magnetometer Test") names no
  // column of theirs, so no unit either.
  if (file_.labelled_samples == 0) take_header_unit();
  return std::move(file_);
}

std::string_view SampleFileReader::as_written(std::string_view text) const {
  const std::less_equal<const char*> at_or_before;
  const char* read = semicolon_line_.data();
  if (!semicolon_separated_ || !at_or_before(read, text.data()) ||
      !at_or_before(text.data() + text.size(), read + semicolon_written_.size()))
    return text;
  return semicolon_written_.substr(static_cast<std::size_t>(text.data() - read), text.size());
}

std::string_view SampleFileReader::with_semicolons_read(std::string_view line) {
  semicolon_written_ = line;
  semicolon_line_.assign(line);
  for (char& c : semicolon_line_) {
    if (c == ';') c = ' ';
    if (c == ',') c = '.';
  }
  semicolon_line_.append(kLineSlackBytes, '\0');
  return std::string_view(semicolon_line_).substr(0, line.size());
}

void SampleFileReader::resolve_indices() {
  for (std::size_t i = 0; i < 3; ++i) file_.columns[i] = std::stoul(options_.columns[i]) - 1;
  if (const std::string problem = repeated_column_problem(); !problem.empty())
    throw SampleFileError(0, problem);
  columns_known_ = true;
}

std::string SampleFileReader::repeated_column_problem() const {
  for (std::size_t i = 0; i < 3; ++i) {
    for (std::size_t j = i + 1; j < 3; ++j) {
      if (file_.columns[i] != file_.columns[j]) continue;
      const std::size_t column = file_.columns[i];
      const std::string name = file_.header && column < file_.header->size()
                                   ? " (" + in_quotes((*file_.header)[column]) +
                                         " in the header, line " + std::to_string(header_line_) +
                                         ")"
                                   : std::string();
      return "--columns " + in_quotes(options_.columns[i]) + " and " +
             in_quotes(options_.columns[j]) + " are both column " + std::to_string(column + 1) +
             name + ": x, y and z need three different columns";
    }
  }
  return {};
}

bool SampleFileReader::choose_default_columns(std::size_t line_number) {
  // Nothing names the columns (no header, no --columns): a line holds x, y, z, as magcal
  // decode reads it. Of more numbers the first three are as likely a time and two axes, or an
  // accelerometer, as the field, and such a fit can look good: a property of the file, so an
  // error even with skip_bad.
  if (!file_.header && std::count_if(fields_.begin(), fields_.end(), is_number_token) > 3)
    throw SampleFileError(line_number, unnamed_columns_problem(line_number));
  // A column the header names as time ("Time (s)", timestamp) holds numbers, but no axis.
  const auto is_time_column = [this](std::size_t i) {
    return file_.header && i < file_.header->size() && is_time_name((*file_.header)[i]);
  };
  std::size_t found = 0;
  std::optional<std::size_t> time_column;  // the first one passed over, for a message
  std::array<std::size_t, 3> chosen{};
  for (std::size_t i = 0; i < fields_.size() && found < 3; ++i) {
    if (!is_number_token(fields_[i])) continue;
    if (is_time_column(i)) {
      if (!time_column) time_column = i;
      continue;
    }
    chosen[found++] = i;
  }
  if (found < 3) {
    std::string problem =
        fields_.size() < 3
            ? "too few fields (" + std::to_string(fields_.size()) + "), a sample needs 3"
            : "only " + std::to_string(found) + " of its fields are numbers" +
                  (time_column
                       ? " outside the time column " + in_quotes((*file_.header)[*time_column])
                       : std::string()) +
                  ", a sample needs 3";
    for (std::string_view field : fields_) {
      if (!is_number_token(field)) {
        problem += "; " + in_quotes(as_written(field)) + " is not a number";
        break;
      }
    }
    skip_or_throw(line_number, problem);
    return false;
  }
  file_.columns = chosen;
  columns_known_ = true;
  const std::size_t warnings_before = file_.warnings.size();
  warn_if_other_sensor();
  // A header names the columns, but not a magnetometer's x, y, z (a,b,c,d; time,temp,...): its
  // first three numbers may as well be something else, and a fit of them can look good. Fitted
  // as before, since such a header is often one of a logger that names its columns its own way,
  // but said once (the other-sensor warning already says more).
  if (file_.header && file_.warnings.size() == warnings_before) {
    std::string fitted;
    for (std::size_t i = 0; i < 3; ++i)
      fitted += (i == 0 ? "" : ", ") + (chosen[i] < file_.header->size()
                                            ? in_quotes((*file_.header)[chosen[i]])
                                            : "field " + std::to_string(chosen[i] + 1));
    file_.warnings.push_back(
        "the header (line " + std::to_string(header_line_) +
        ") does not name a magnetometer's x, y and z (" + list_names(*file_.header) +
        "): the fitted columns are " + fitted + ", the first three numbers" +
        (time_column ? " past the time column " + in_quotes((*file_.header)[*time_column])
                     : std::string()) +
        "; choose the magnetometer's with --columns (by number or name)");
  }
  return true;
}

std::string SampleFileReader::unnamed_columns_problem(std::size_t line_number) const {
  constexpr std::size_t kListedFields = 12;  // enough for a 9-axis logger's line and a time
  std::vector<std::size_t> numbers;          // 0-based columns holding numbers
  for (std::size_t i = 0; i < fields_.size(); ++i)
    if (is_number_token(fields_[i])) numbers.push_back(i);
  std::string listed;
  for (std::size_t i = 0; i < fields_.size() && i < kListedFields; ++i)
    listed +=
        (i == 0 ? "" : ", ") + std::to_string(i + 1) + " " + in_quotes(as_written(fields_[i]));
  if (fields_.size() > kListedFields) listed += ", ...";
  // The example: the last three numbers, where loggers put the magnetometer after a time, an
  // accelerometer and a gyroscope.
  std::string example;
  for (std::size_t i = numbers.size() - 3; i < numbers.size(); ++i)
    example += (example.empty() ? "" : ",") + std::to_string(numbers[i] + 1);
  return protocol::describe(protocol::BadLine{line_number, protocol::BadLineReason::number_count,
                                              numbers.size(), 0}) +
         ", and no header names its columns (" + listed +
         "): say which three are the magnetometer's x, y, z with --columns, by 1-based number, "
         "e.g. --columns " +
         example + ", or put a header line naming them (mx,my,mz) first";
}

bool SampleFileReader::parse_sample(Eigen::Vector3d& sample, std::string& problem) const {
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
    const std::string quoted_text = " " + in_quotes(as_written(text));
    switch (kind) {
      case NumberKind::non_finite:
        problem = where + quoted_text + " is not a finite number";
        break;
      case NumberKind::out_of_range:
        problem = where + quoted_text + " is out of range";
        break;
      case NumberKind::not_a_number:
      case NumberKind::finite:
        problem = text.empty() ? where + " is empty" : where + quoted_text + " is not a number";
        break;
    }
    return false;
  }
  return true;
}

}  // namespace magcal::input::detail
