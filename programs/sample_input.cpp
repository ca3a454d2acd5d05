// read_sample_input: the reader of input/ and what both commands say of its file, in one place.
#include "sample_input.hpp"

#include <cstdio>
#include <utility>

#include "file_samples.hpp"
#include "input_error.hpp"
#include "sample_chip.hpp"
#include "stdin_stream.hpp"
#include "units_option.hpp"

namespace magcal::programs {
namespace {

input::SampleFile read_file(const SampleInputOptions& options, std::optional<FileSamples>* passes) {
  if (passes != nullptr) return passes->emplace(options.input, options.file).file();
  if (options.input == "-") return input::read_sample_file(stdin_stream(), options.file);
  return input::read_sample_path(options.input, options.file);
}

// Never "empty" for a file with lines read past: tagged records ("Sensor: HMC5883") and
// labelled lines the decoder's grammar refuses look alike to a person.
std::string why_no_samples(const input::SampleFile& file) {
  if (file.skipped_lines > 0)
    return " (all " + std::to_string(file.skipped_lines) + " data lines were bad)";
  if (file.ignored_lines > 0 || file.header)
    return " (" + std::to_string(file.ignored_lines) +
           " lines read past as metadata or tagged records" +
           (file.header ? std::string(", and a header line") : std::string()) +
           "; lines with axis labels are read as magcal decode reads them: three numbers, "
           "labelled x, y, z or not at all, such as 'X: 12  Y: -5  Z: 300')";
  return " (the file is empty or holds only comments)";
}

}  // namespace

SampleInput read_sample_input(const SampleCommand& command, const SampleInputOptions& options,
                              std::optional<FileSamples>* passes) {
  SampleInput in;
  in.name = options.input == "-" ? "stdin" : options.input;
  try {
    in.file = read_file(options, passes);
  } catch (const input::SampleFileError& error) {
    std::string message = in.name + ": " + error.what();
    if (error.binary_capture())
      message += ", which `magcal decode FILE | " + std::string(command.from_stdin) + "` reads";
    throw InputError(message);
  }
  if (in.file.sample_count == 0)
    throw InputError(in.name + ": no samples" + why_no_samples(in.file));
  apply_chip_option(in.file, options.chip, in.name);
  for (const std::string& warning : in.file.warnings) {
    std::fprintf(stderr, "%.*s: %s: warning: %s\n", static_cast<int>(command.program.size()),
                 command.program.data(), in.name.c_str(), warning.c_str());
  }
  in.units = sample_units(options.units, in.file, in.name);
  in.counts.skipped_lines = in.file.skipped_lines;
  // Before any conversion of the units: a marker is a count, and only samples in counts hold one.
  in.counts.overflow = drop_overflow_samples(command.program, in.name, in.file, in.units,
                                             passes != nullptr ? &**passes : nullptr);
  return in;
}

bool to_side_file_units(std::vector<Eigen::Vector3d>& samples, report::Units from, report::Units to,
                        const std::string& name, const std::string& side) {
  if (from == report::Units::unknown || to == report::Units::unknown || from == to) return false;
  const std::optional<double> factor = conversion_factor(from, to);
  if (!factor)
    throw InputError(name + ": the samples are in " + report::to_string(from) + ", " + side +
                     " is in " + report::to_string(to) +
                     ", and counts have no fixed size in a field unit to convert by");
  if (const auto i = first_unconvertible(samples, *factor))
    throw InputError(name + ": sample " + std::to_string(*i + 1) +
                     " is too large to convert from " + report::to_string(from) + " to " +
                     report::to_string(to) + " (it would be infinite)");
  for (Eigen::Vector3d& sample : samples) sample *= *factor;
  return true;
}

}  // namespace magcal::programs
