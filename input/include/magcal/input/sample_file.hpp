// The sample-file reader of `magcal fit` and `magcal verify`: files as people have them
// (CSV with metadata and headers, serial-monitor logs, JSON lines, gzip) turned into samples.
// Reading files is this library's one job; fit/ and protocol/ do no I/O.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <istream>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "magcal/chip_source.hpp"
#include "magcal/units.hpp"

namespace magcal::input {

struct SampleFileOptions {
  // Empty: the header's columns, else the line's three numbers (read_sample_file's rules).
  // Otherwise three different 1-based indices or header names, e.g. {"4","5","6"} or
  // {"mx","my","mz"}.
  std::vector<std::string> columns;
  bool skip_bad = false;  // skip and count malformed lines instead of failing
};

struct SampleFile {
  std::vector<Eigen::Vector3d> samples;  // empty after a scan (scan_sample_path)
  std::size_t sample_count = 0;          // samples read: samples.size(), or a scan's count
  std::size_t skipped_lines = 0;         // bad lines skip_bad skipped, and a torn last line
  // Metadata before the data (a logger's "Fs,50.00", a title "Calibration run 7", a sketch's
  // banner "Max Value: 800.00 uT"), tagged serial-monitor records other than
  // "Raw:" that are no labelled sample (MotionCal's "Uni:", "Cal1:", a sketch's "Sensor:
  // HMC5883"), and the header repeated (files joined): read past, counted.
  std::size_t ignored_lines = 0;
  // For a person, e.g. the fitted columns are named like an accelerometer's.
  std::vector<std::string> warnings;
  std::optional<std::vector<std::string>> header;  // header names when a header line was found
  std::array<std::size_t, 3> columns{0, 1, 2};     // 0-based columns the samples were taken from
  // Samples whose unit the format fixes, read in uT: MotionCal Raw: lines (fields of 0.1 uT)
  // read by their default columns. Either 0 or all of them: a file that mixes is an error.
  std::size_t microtesla_samples = 0;
  // Samples from lines with axis labels ("X: 12  Y: -5  Z: 300"), read as magcald's ascii
  // decoder reads them. Either 0 or all of them, as microtesla_samples.
  std::size_t labelled_samples = 0;
  // The samples' unit when the file fixes it (MotionCal Raw: lines, or a header naming the fitted
  // columns x_uT,y_uT,z_uT as magcald's GET /samples writes them), and what fixed it.
  Unit unit = Unit::unknown;
  std::string unit_source;  // e.g. "its header names the columns x_uT, y_uT, z_uT"
  // The sensor chip a "# chip: NAME" line names (magcald's GET /samples writes it before its
  // header: the exports' driver frame depends on it), empty when none does. A file whose lines
  // name two chips is an error.
  std::string chip;
  // Where the line says the chip came from (magcal/chip_source.hpp): no suffix for one the
  // device identified, "(configured)" for magcald's --chip, "(default)" for its default, a guess,
  // "(unrecorded)" for an older magcald's session, which may be the default.
  // Lines that differ: the least trusted.
  ChipSource chip_source = ChipSource::device;
};

// The comment line naming the samples' chip, as magcald's GET /samples writes it before its
// header and the reader takes it into SampleFile::chip and chip_source: "# chip: qmc5883l\n" for
// a chip the device identified, "# chip: hmc5883l (configured)\n" for one only magcald's --chip
// names, "# chip: hmc5883l (default)\n" for its default.
inline constexpr std::string_view kChipCommentPrefix = "# chip: ";
inline std::string chip_comment_line(std::string_view chip, ChipSource source) {
  return std::string(kChipCommentPrefix) + std::string(chip) +
         (source == ChipSource::device ? std::string()
                                       : " (" + std::string(to_string(source)) + ")") +
         "\n";
}

// Error with the 1-based line number it concerns (0 when not about one line).
class SampleFileError : public std::runtime_error {
 public:
  SampleFileError(std::size_t line, const std::string& message, bool binary_capture = false,
                  bool bad_line = false)
      : std::runtime_error(message),
        line_(line),
        binary_capture_(binary_capture),
        bad_line_(bad_line) {}
  std::size_t line() const { return line_; }
  // The bad line holds bytes that are not text, and the message says it looks like a binary
  // capture of the bridge: the command completes it with the pipe that reads one (magcal
  // decode into itself), which the reader, shared by several commands, cannot name.
  bool binary_capture() const { return binary_capture_; }
  // A malformed line, which skip_bad would have skipped (the message says so).
  bool bad_line() const { return bad_line_; }

 private:
  std::size_t line_;
  bool binary_capture_;
  bool bad_line_;
};

// Reads one sample per line: numbers separated by commas or whitespace; '#' lines and a header
// line are skipped (a "# chip: NAME" line sets SampleFile::chip). Throws
// SampleFileError for a malformed line unless skip_bad.
//
// Rules:
// - A separator is a run of spaces/tabs holding at most one comma; "1,,3" has an empty field 2.
// - A file whose header or first data line holds a ';' is ';'-separated (a European
//   spreadsheet's export): from that line on ';' separates and ',' is a decimal comma, so
//   "1,5;2,5;3,5" is the sample (1.5, 2.5, 3.5). A ';' line before them is read by those rules
//   too ("Fs;50,00" is a metadata pair, "Logger v2; rate 50 Hz" one of a title), but when it is
//   read past it decides nothing. An error of a line of a ';' file quotes the line and its
//   fields as written and names the line that made the file ';'-separated.
// - A first data line written with decimal commas between blanks ("1,5 2,5 3,5") is an error
//   even with skip_bad: read the usual way it would give six fields and the wrong columns. A
//   later one whose field count is thereby wrong is a malformed line saying so, with its number.
// - Every data line has as many fields as the first one: a line with more or fewer is malformed.
// - Before the first data line, a line that is neither data nor names is metadata, read past
//   and counted in ignored_lines (is_metadata_line, the one rule): a line of more words than
//   numbers, a title or a note ("Magnetometer log, 100 Hz, 3 axes, 16 bit", "Calibration run
//   7"), a "key,value" pair of fewer than three numbers, its key none (a logger's "Fs,50.00",
//   "Initialization time,60"; "Fs;50,00" in a ';' file), or a sketch's banner: a label of words
//   closed by ':' and one or two numbers ("Max Value: 800.00 uT", "Driver Ver: 1", as Adafruit's
//   sensor sketches print in setup), or a rule ("-----"). After the first sample such lines are
//   malformed.
// - The header is found by its names: the line none of whose fields is a number that the data
//   follows; its names are kept. An earlier such line ("Logger v2; no numbers here") is a
//   title: read past, counted in ignored_lines, deciding no column and no ';'.
//   Selecting columns by name requires it. A header with ',' (or ';' in a ';' file, or tab)
//   between its names is split on that only, so names may hold blanks ("Mag X", "time stamp").
//   When its names pick the fitted columns it must have as many names as the first data line
//   has fields (a trailing comma on either aside): an error, and with skip_bad such a line (a
//   torn one) is skipped and the next compared, an error when no data line matches; otherwise
//   a mismatch with the first data line read is a warning.
// - A line of names after the header: the header again (files joined, as two GET /samples
//   downloads are, each its chip line and header) is read past, counted in ignored_lines; one
//   naming the fitted columns in another unit (x_mG after x_uT) is an error even with skip_bad,
//   naming both lines; any other is malformed.
// - A field in double quotes ("-0.0969686", spreadsheet exports) is read without them.
// - Default columns: the header's magnetometer columns when it names them (mx/my/mz, mag_x,
//   magX, Mx, MagX, "Mag X", compass_x, Bx, phyphox's "Magnetic Field x (µT)", ...; see
//   is_magnetometer_name), else axis letters with a unit (x_uT), else bare axis letters x, y, z,
//   else the first three fields that are numbers on the first data line, passing over a column
//   the header names as time (t, time, timestamp, "Time (s)", millis, TimeUS, time_ms, ...).
//   A header that does not name a magnetometer's x, y and z so ("a,b,c,d", "mx,my,temp")
//   gives these first three numbers too, with a warning naming them and advising --columns
//   (unless the other-sensor warning below already speaks of them).
//   Without a header (nor --columns) a line holds three numbers, as magcal decode reads it: a
//   first data line of more is an error even with skip_bad (its first three may be a time or
//   an accelerometer), listing its fields and a --columns that reads it.
// - --columns names match the header's as they are compared there (is_magnetometer_name: case
//   and '_', '.', '-', ' ' ignored), a name as written first; one alike to two names is an
//   error. The three columns are different ones: one given twice is an error.
//   A warning when a fitted column is named like another sensor's (ax, gyro_x, ...), which
//   advises --columns unless --columns chose them.
// - A unit in parentheses or brackets ("MagX (uT)", "x [mG]") reads as a "_U" suffix.
// - A header naming the fitted columns x_U, y_U, z_U with one unit U of magcal/units.hpp ("uT",
//   "gauss", "mG", "counts": axis_column_name, the names magcald's GET /samples writes) fixes
//   the samples' unit (SampleFile::unit); without magnetometer names such columns are the
//   default ones. Fitted columns named with different units are an error even with skip_bad.
// - An Arduino serial-monitor timestamp "12:01:02.345 -> " before a line is dropped. A line
//   "Raw:ax,ay,az,gx,gy,gz,mx,my,mz" (the PJRC MotionCal serial format) is a sample of its
//   fields 7-9, and malformed unless it has those 9 fields. Those fields are 0.1 uT: the
//   sample is in uT (counted in microtesla_samples; with --columns the fields are taken as
//   they are). Other tagged lines ("Uni:", "Cal1:") are counted in ignored_lines.
// - A line with axis labels or brackets, as magcald's ascii decoder takes it (protocol/FORMAT.md:
//   "X: 12  Y: -5  Z: 300", "x=12 y=-5 z=300", "Mag: 1, 2, 3", "(12, -5, 300)", trailing unit
//   words ignored) is a sample of its three numbers by their labels (counted in
//   labelled_samples). Tried only on a tagged line other than "Raw:" or one holding '=',
//   brackets or '|', which a line of number fields never holds; a tagged line it does not take is
//   counted in ignored_lines as before. Its values are taken as they are, in --units as decode's
//   are in --input-units. A file mixing such lines with data lines of another form is an error,
//   and so is --columns with them, both even with skip_bad. A header before them (a sketch's
//   banner) is read past and fixes no unit. The capture's record is the first tag seen on two
//   lines; a line of another tag is not fitted: on at most 1 line in 100 a serial glitch,
//   malformed (skipped and counted with skip_bad; else an error naming --skip-bad), on more two
//   sensors, an error even with skip_bad. A torn first line of another tag is kept, warned.
// - A line starting with '{' is a JSON object: the three values are the keys named by
//   `columns`, else the keys holding numbers picked by the header's rule ("mx", "x_uT", "x"),
//   else an array of three or an object {x, y, z} under "mag", "magnetometer", "compass" or
//   "m". Keys naming the values with one unit ("x_mG", "mx_uT"; the last key of a --columns
//   path) fix the samples' unit as a header's names do, and in different units are an error.
// - Malformed (an error naming the line, or skipped and counted with skip_bad): a selected field
//   missing, empty, not a number, out of range, NaN or Inf. Fields not selected are not checked.
// - Text of the file quoted in a message has its control bytes (NUL, ESC, ...) written \xNN.
//   The error of a line holding such bytes adds that the file looks like a binary capture of
//   the bridge (SampleFileError::binary_capture).
// - An unknown column name or a bad column spec is an error even with skip_bad (line 0, or the
//   header's line), listing the header's names.
// - A line longer than kMaxLineBytes is malformed (the reader holds one buffer of that size and
//   a newline).
// - A line ends at LF, CRLF or a bare CR; line numbers count those ends.
// - gzip data is told by its magic bytes (1f 8b), whatever the source or its name, and inflated
//   (members joined with cat read as one); gzip inside it is refused on line 1, saying to
//   decompress it once. UTF-16 text (its byte order mark) is refused on line 1, saying how to
//   convert it.
// - A malformed line's error ends " (--skip-bad skips such lines)" (SampleFileError::bad_line),
//   unless it looks like a binary capture. The last line, with no line end after it, is what a
//   capture stopped mid-line leaves: malformed and of no more fields than the data lines (or
//   a bad JSON object after JSON lines), it is left out, counted in skipped_lines and warned
//   of by number, even without skip_bad.
//
// Every form streams: the bytes pass through one buffer of kMaxLineBytes, each line is parsed
// in place where it lies, and only the samples are kept.
SampleFile read_sample_file(std::istream& in, const SampleFileOptions& options);
// The same over text already in memory.
SampleFile read_sample_text(std::string_view text, const SampleFileOptions& options);
// Reads the file at `path` (gzip or not by its first bytes); throws
// SampleFileError (line 0) when it cannot be opened, read or decompressed.
SampleFile read_sample_path(const std::string& path, const SampleFileOptions& options);

// What fstat says of a file being read. The same file, unchanged, gives the same on every read.
struct FileIdentity {
  std::uint64_t device = 0;
  std::uint64_t inode = 0;
  std::uint64_t size_bytes = 0;
  std::int64_t mtime_ns = 0;  // last modification, nanoseconds since the epoch
  bool operator==(const FileIdentity&) const = default;
};

// Receives the samples of a scan: consecutive runs of at most kScanChunkSamples, in file order.
using SampleChunkSink = std::function<void(std::span<const Eigen::Vector3d>)>;

// A scan's result: the file's counts, warnings and columns (no samples), and the file's identity
// when it was opened and once its last byte was read.
struct SampleScan {
  SampleFile file;
  FileIdentity opened;
  FileIdentity finished;
};

// Reads the file at `path` exactly as read_sample_path does (the same rules, errors, counts and
// warnings; gzip by its first bytes) but keeps no samples: they go to `sink` through one buffer of
// kScanChunkSamples, and file.sample_count counts them. So memory does not grow with the file,
// and a caller can read a file once per pass over its samples. Lets through what `sink` throws.
SampleScan scan_sample_path(const std::string& path, const SampleFileOptions& options,
                            const SampleChunkSink& sink);

// Samples a scan hands on at a time: enough that a call per chunk costs nothing beside the
// parsing, few enough (96 KiB) to stay in cache.
inline constexpr std::size_t kScanChunkSamples = 4096;

// The reader's one buffer, and so the longest line it takes (bytes, newline excluded): far
// beyond any sample line, small enough to stay in cache.
inline constexpr std::size_t kMaxLineBytes = std::size_t{1} << 18;

// True for a column name that says magnetometer axis `axis` (0 x, 1 y, 2 z), ignoring case and
// '_', '.', '-', ' ': mx, magx, mag_x, magnetometer_x, compass_x, hx, x_mag, mx_raw, ...
bool is_magnetometer_name(std::string_view name, int axis);

// Splits "a,b,c" into the three column specs of SampleFileOptions::columns; throws
// std::invalid_argument unless there are exactly three non-empty entries, no two of them one
// column as written ("1,1,2", "01,1,2", "mx,my,mx").
std::vector<std::string> parse_column_list(const std::string& text);

}  // namespace magcal::input
