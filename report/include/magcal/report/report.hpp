// Turns fit results into what users read: the result JSON (shared by `magcal fit` and the
// daemon's /result), firmware/autopilot exports, and the sample-file reader of `magcal fit`.
// Depends on fit/ and nlohmann-json; no device or network I/O.
#pragma once

#include <cstddef>
#include <istream>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "magcal/fit/fit.hpp"

namespace magcal::report {

// Extra context that the fit itself does not know.
struct ResultContext {
  std::size_t skipped_lines = 0;  // input lines skipped by --skip-bad
};

// The result JSON documented in README.md ("calibration", "verification", "uncalibrated",
// "noise", "coverage", "samples", "quality"). Contains no NaN/Inf.
nlohmann::json result_to_json(const fit::FitResult& result, const ResultContext& context = {});

// {"error": {"code": ..., "message": ...}} for a refusal.
nlohmann::json refusal_to_json(const fit::FitRefusal& refusal);

enum class ExportFormat { json, c, ardupilot, px4 };
std::optional<ExportFormat> parse_export_format(const std::string& text);

// Renders an export from the result JSON (so the daemon can export a stored result).
// Throws std::invalid_argument if the JSON lacks the calibration fields.
std::string render_export(const nlohmann::json& result_json, ExportFormat format);

// --- the sample-file reader of `magcal fit` ---

struct SampleFileOptions {
  // Empty: the first three numeric columns. Otherwise three 1-based indices or header names,
  // e.g. {"4","5","6"} or {"mx","my","mz"}.
  std::vector<std::string> columns;
  bool skip_bad = false;  // skip and count malformed lines instead of failing
};

struct SampleFile {
  std::vector<Eigen::Vector3d> samples;
  std::size_t skipped_lines = 0;
  std::optional<std::vector<std::string>> header;  // header names when a header line was found
};

// Error with the 1-based line number it concerns (0 when not about one line).
class SampleFileError : public std::runtime_error {
 public:
  SampleFileError(std::size_t line, const std::string& message)
      : std::runtime_error(message), line_(line) {}
  std::size_t line() const { return line_; }

 private:
  std::size_t line_;
};

// Reads one sample per line: numbers separated by commas or whitespace; '#' lines and a header
// line are skipped. Throws SampleFileError for a malformed line unless skip_bad.
SampleFile read_sample_file(std::istream& in, const SampleFileOptions& options);

}  // namespace magcal::report
