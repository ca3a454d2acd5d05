// The reader's state machine: lines in, samples, counts and warnings out (the rules are in
// sample_file.hpp). The common data line is kept by the inline members here, inlined into the
// line loop of each source; any other line goes to feed_general (sample_reader.cpp), whose
// steps hand the header and chip comment to reader_header.cpp, labelled lines to
// reader_labelled.cpp and JSON lines to reader_json.cpp. Internal to input/.
#pragma once

#include <algorithm>
#include <array>
#include <cstddef>
#include <map>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "magcal/input/sample_file.hpp"
#include "plain_line.hpp"
#include "sample_memory.hpp"

namespace magcal::input::detail {

// The reader's state: what has been seen so far.
enum class ReaderState {
  expecting_first_line,  // no non-comment line seen yet: the next one may be the header
  expecting_data,        // header (if any) handled, columns known or chosen by the next line
};

// Paths (key steps; "0".."2" index an array) to a JSON object's x, y and z values.
using JsonPath = std::vector<std::string>;

class SampleFileReader {
 public:
  // With a sink, the samples go to it a chunk at a time instead of into file_.samples.
  explicit SampleFileReader(const SampleFileOptions& options,
                            const SampleChunkSink* sink = nullptr);

  // One line of the input. The common data line is read here, inlined into the line loop:
  // feed_general's frame and saved registers alone cost ~30 instructions a line.
  [[gnu::always_inline]] void feed(std::string_view line, std::size_t line_number) {
    bytes_fed_ += line.size() + 1;
    if (!semicolon_separated_ && keep_plain_line(line)) return;
    feed_general(line, line_number);
  }

  // The first data line goes the general way: it sets the field count the others must have
  // (so once it is set, the columns are known and the header is behind). After it, a line the
  // one-scan parse fully understands is kept here; false for any other.
  [[gnu::always_inline]] bool keep_plain_line(std::string_view line) {
    if (field_count_ == 0 || json_keys_) return false;
    Eigen::Vector3d sample;
    const std::size_t fields = first_three_columns_
                                   ? parse_plain_line<true>(line, file_.columns, sample)
                                   : parse_plain_line<false>(line, file_.columns, sample);
    if (fields != field_count_) return false;
    keep(sample);
    return true;
  }

  // Any line the one-scan parse leaves: its steps in order, each of which may take the line.
  void feed_general(std::string_view line, std::size_t line_number);

  // The input's size in bytes, when known: the samples are reserved once for it after the
  // first lines show how long a line is, so they are not copied as they grow.
  void expect_bytes(std::size_t bytes) { expected_bytes_ = bytes; }

  // The last line, when the input ends without a line end after it.
  [[gnu::always_inline]] void feed_unterminated(std::string_view line, std::size_t line_number) {
    unterminated_line_ = line_number;
    feed(line, line_number);
  }

  // Every malformed line comes here: skipped and counted with skip_bad, else an error (bad_line).
  // An unterminated last line of no more fields than the data lines is a capture stopped
  // mid-line: skipped, counted and warned of, even without skip_bad.
  void skip_or_throw(std::size_t line_number, const std::string& problem);

  // The unterminated last line, malformed, is what an interrupted capture leaves.
  bool is_cut_short() const;

  // After the last line: the checks of the whole file, then its result.
  SampleFile finish();

 private:
  // --- feed_general's steps (sample_reader.cpp), in the order it takes them ---

  // The steps on one line; feed_general adds to an error in a ';' file what the line is.
  void take_general_line(std::string_view line, std::size_t line_number);
  // What an error of `line` in a ';' file adds: the line as written, and the line that made the
  // file ';'-separated.
  std::string semicolon_note(std::string_view line) const;
  // Text of the line in semicolon_line_ as the file writes it (its ';' and ','), for a message;
  // other text as it is.
  std::string_view as_written(std::string_view text) const;

  // A line of a ';'-separated file as the usual rules read it: ';' a blank, ',' a decimal point.
  // Copied, with kLineSlackBytes after it for parse_plain_line.
  std::string_view with_semicolons_read(std::string_view line);
  // A whole line of its own form: a comment (perhaps "# chip:"), a JSON object, a labelled
  // sample. True when the line was taken.
  bool take_own_form(std::string_view trimmed, std::size_t line_number);
  // A ';' on the header or the first data line: a spreadsheet's export, whose commas are
  // decimal commas. Decided for now on any ';' line before the data; feed_general takes the
  // decision back when the line is read past (a title, a metadata pair). The line as the rest
  // of the steps read it.
  std::string_view detect_semicolons(std::string_view trimmed, std::size_t line_number);
  // What a record tag makes of the line: a MotionCal Raw: record (its tag removed from
  // `trimmed`), another tag (read past, counted), or no tag.
  enum class Record { untagged, motioncal_raw, ignored };
  Record take_record_tag(std::string_view& trimmed);
  // A Raw: record without all nine fields: there is no magnetometer in it, and its first three
  // numbers would be the accelerometer's. False when the line was skipped.
  bool has_motioncal_fields(std::size_t line_number);
  // The lines that are no sample before the data (banner, header, metadata pair) and the header
  // again after it. True when the line was read past. `written`: the line as in the file.
  bool read_past_non_data(std::string_view trimmed, std::string_view written,
                          std::size_t line_number, bool motioncal_raw);
  // The first line that is no comment nor banner: the header, a metadata pair, or the first data
  // line (then --columns names must have had a header).
  bool read_past_first_line(std::string_view written, std::size_t line_number);
  // A line of names after the header, before any data: the header was a title, read past and
  // counted; everything it decided (names, columns, ';') is undone and `written` is read again
  // as the first line.
  void read_past_title(std::string_view written, std::size_t line_number);
  // Decimal commas: on the first data line an error even with skip_bad; on a later one (among
  // decimal points) a malformed line. False when the line was skipped.
  bool check_decimal_commas(std::string_view trimmed, std::size_t line_number, bool motioncal_raw);
  // The columns the line is read by: MotionCal's, the header's (checked against the first data
  // line's width) or the first three numbers. False when the line was skipped.
  bool choose_line_columns(std::size_t line_number, bool motioncal_raw);
  // The sample of the line in fields_, checked against the data lines' field count, kept.
  void take_sample(std::size_t line_number, bool motioncal_raw);
  // The first data line sets the field count every later one must have.
  void take_first_data_line(std::size_t line_number, bool motioncal_raw);

  // What is wrong with `line`, written with decimal commas and split into fields_.
  std::string decimal_commas_problem(std::string_view line) const;
  void resolve_indices();
  // --columns entries that give one column twice ("mx" and "1" for a header's first column),
  // or nothing (empty). x, y and z are three columns.
  std::string repeated_column_problem() const;
  // No --columns: the first three fields of the first data line that are numbers. Returns
  // false (with skip_bad; throws otherwise) when the line has fewer than three; the next line
  // then decides. Without a header, a line of more than three numbers is an error even with
  // skip_bad.
  bool choose_default_columns(std::size_t line_number);
  // A line of more than three numbers with nothing naming its columns: what it holds, and the
  // --columns that would read it.
  std::string unnamed_columns_problem(std::size_t line_number) const;
  bool parse_sample(Eigen::Vector3d& sample, std::string& problem) const;

  // --- the header and the chip comment (reader_header.cpp) ---

  // "# chip: qmc5883l" (chip_comment_line); other comments say nothing. Files joined together
  // (two GET /samples downloads) have more than one: another chip's samples in the same file
  // would be fitted as one sensor and exported in one chip's frame, so that is an error.
  void take_chip_comment(std::string_view comment, std::size_t line_number);
  // `text`: the header line as written (a ';' file's before its commas are read).
  void take_header(std::size_t line_number, std::string_view text);
  // The unit the header names the fitted columns in ("x_uT,y_uT,z_uT"), or the JSON keys the
  // fitted values ({"x_mG": ...}), when they name one.
  void take_header_unit();
  // A line of names after the header, split into fields_: the header again (files joined, as
  // two GET /samples downloads are) is read past. One naming the fitted columns in a unit the
  // header does not is an error even with skip_bad: the samples after it are in another unit.
  // Any other is no header repeat, and malformed as before.
  bool repeats_header(std::string_view text, std::size_t line_number) const;
  // The one unit `names` give the fitted columns (x_uT,y_uT,z_uT), if they name one.
  std::optional<Unit> fitted_columns_unit(const std::vector<std::string>& names) const;
  // The header against the line in fields_: as many names as fields, a trailing comma on
  // either aside.
  bool header_width_matches() const;
  std::string header_width_problem(std::size_t line_number) const;
  // When the header's names chose the columns, a first data line of another width leaves them
  // unmatched to its fields: an error (every line would be misread). With skip_bad it is a bad
  // line like any other (a torn one): false, and the next line is compared; finish() throws
  // when none matches.
  bool header_fits_line(std::size_t line_number);
  // The fitted columns, when the header names them like an accelerometer's or a gyroscope's.
  void warn_if_other_sensor();

  // --- lines with axis labels (reader_labelled.cpp) ---

  // A line magcald's ascii decoder reads as a labelled sample: taken, true; else false.
  bool take_labelled_line(std::string_view trimmed, std::size_t line_number);
  // A labelled line's x, y, z: no columns to choose, and its values as magcald's ascii decoder
  // hands them on in counts or --input-units (its unit words are ignored, as there).
  void take_labelled(const std::array<double, 3>& xyz, std::string_view tag,
                     std::size_t line_number);
  // The capture's record is the first tag seen on two lines (a glitch line or a torn first
  // line comes before it at most once): its held lines are kept and the others skipped, as every
  // later line of another tag is; check_labelled_forms judges the skipped ones. nullopt (no tag
  // on two lines, at the end): every held line is kept, for check_labelled_forms to judge.
  void settle_main_tag(const std::optional<std::string>& tag);
  void keep_labelled(const Eigen::Vector3d& sample);
  // A labelled line of another tag than the capture's: not fitted, and a bad line with skip_bad
  // when check_labelled_forms finds it a glitch (else the file is refused).
  void skip_stray_line();
  // `cat /dev/ttyUSB0 > cap.txt` starts mid-line: the first labelled line may be torn ("ag: 1, 2,
  // 3") when it is the file's first data line, no header nor sample before it.
  bool first_may_be_torn() const;
  // One form per file, as for Raw: lines: columns chosen for the data lines say nothing of the
  // labelled ones, and two forms in one capture are two sources more likely than one. But a torn
  // first line of another form or tag ("ag: 1, 2, 3", "2, 3") is kept (the fit's outlier rounds
  // take a torn number) with a warning.
  void check_labelled_forms();
  // Labelled lines of another tag than the capture's: a serial glitch or two sensors.
  void check_labelled_tags();

  // --- JSON lines (reader_json.cpp) ---

  // One JSON object per line. The keys are chosen on the first object and kept.
  void feed_json(std::string_view line, std::size_t line_number);

  // --- the samples kept ---

  // Samples taken before the reservation is sized: enough lines to know their length.
  static constexpr std::size_t kLinesBeforeReserve = 64;

  // Once the samples are reserved (or there is no size to reserve for), a sample is one store.
  [[gnu::always_inline]] void keep(const Eigen::Vector3d& sample) {
    if (sink_ == nullptr && expected_bytes_ == 0) {
      file_.samples.push_back(sample);
      return;
    }
    keep_reserving(sample);
  }

  // Inline as keep is: with a sink (every pass of `magcal fit`) each sample comes here.
  void keep_reserving(const Eigen::Vector3d& sample) {
    if (sink_ != nullptr) {
      chunk_.push_back(sample);
      if (chunk_.size() == kScanChunkSamples) hand_on_chunk();
      return;
    }
    file_.samples.push_back(sample);
    if (expected_bytes_ > 0 && file_.samples.size() == kLinesBeforeReserve) {
      // Bytes per sample so far, with an eighth to spare for a file whose lines grow longer.
      const std::size_t per_sample = std::max<std::size_t>(1, bytes_fed_ / kLinesBeforeReserve);
      file_.samples.reserve(huge_page_capacity(
          expected_bytes_ / per_sample * 9 / 8 + kLinesBeforeReserve, sizeof(Eigen::Vector3d)));
      advise_huge_pages(file_.samples.data(), file_.samples.capacity() * sizeof(Eigen::Vector3d));
      // The expected samples without the spare eighth, which a file of even lines leaves unused.
      populate(file_.samples.data(), expected_bytes_ / per_sample * sizeof(Eigen::Vector3d));
      expected_bytes_ = 0;
    }
  }

  // The chunk to the sink, then emptied (its capacity stays: one buffer for the whole scan).
  void hand_on_chunk() {
    file_.sample_count += chunk_.size();
    (*sink_)(std::span<const Eigen::Vector3d>(chunk_));
    chunk_.clear();
  }

  const SampleFileOptions& options_;
  const SampleChunkSink* sink_;         // null: the samples are kept in file_.samples
  std::vector<Eigen::Vector3d> chunk_;  // with a sink: samples not yet handed on
  SampleFile file_;
  ReaderState state_ = ReaderState::expecting_first_line;
  bool needs_header_ = false;               // some column is given by name
  bool columns_known_ = false;              // file_.columns holds the columns to read
  bool header_chose_columns_ = false;       // the header's names picked file_.columns
  std::size_t header_mismatch_line_ = 0;    // with skip_bad: the first line skipped for its width
  std::string header_mismatch_;             // and why
  std::size_t header_line_ = 0;             // the header's line number, when there is one
  std::string header_columns_problem_;      // a --columns name the header lacks, said at the data
  std::size_t warnings_before_header_ = 0;  // file_.warnings before the header added any
  std::size_t chip_line_ = 0;               // the first "# chip:" line's number, when there is one
  std::vector<std::string_view> fields_;
  std::optional<std::array<JsonPath, 3>> json_keys_;  // chosen on the first JSON object
  std::size_t json_keys_line_ = 0;                    // that object's line number
  std::size_t expected_bytes_ = 0;       // the input's size, until the samples are reserved for it
  std::size_t bytes_fed_ = 0;            // bytes of the lines fed so far
  std::size_t field_count_ = 0;          // fields of the first data line; 0 before it
  bool first_three_columns_ = false;     // file_.columns is {0, 1, 2}, once field_count_ is set
  std::size_t first_data_line_ = 0;      // its line number
  std::size_t unterminated_line_ = 0;    // the last line's number, when no line end follows it
  std::size_t first_labelled_line_ = 0;  // the first labelled sample's line number, or 0
  struct TagCount {
    std::size_t lines = 0, first_line = 0;
  };
  std::map<std::string, TagCount> labelled_tags_;  // by record tag ("Mag", "X"; "" for none)
  std::optional<std::string> main_tag_;            // the capture's record tag, once settled
  struct PendingLabelled {
    Eigen::Vector3d sample;
    std::string tag;
    std::size_t line = 0;
  };
  std::vector<PendingLabelled> pending_;     // labelled lines held until main_tag_ is settled
  std::size_t samples_before_labelled_ = 0;  // samples kept before the first labelled one
  bool semicolon_separated_ = false;         // fields separated by ';', commas decimal commas
  std::string semicolon_line_;               // the current line of such a file, as read
  std::string_view semicolon_written_;       // the text semicolon_line_ was read from
  std::size_t semicolon_decided_line_ = 0;   // the line whose ';' made the file so, or 0
};

}  // namespace magcal::input::detail
