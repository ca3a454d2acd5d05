#include "sample_chip.hpp"

#include <cstdio>
#include <utility>
#include <vector>

#include "file_samples.hpp"
#include "input_error.hpp"

namespace magcal::programs {
namespace {

// The chip whose overflow markers the samples may hold, and why that chip. None for samples in
// a field unit (magcal decode checks none in --input-units uT either) or a chip named but not
// known here. --driver does not name it: it is an export's option, and the autopilot exports
// refuse counts.
std::optional<std::pair<protocol::Chip, std::string>> overflow_chip(const input::SampleFile& file,
                                                                    report::Units units) {
  if (units != report::Units::counts && units != report::Units::unknown) return std::nullopt;
  if (!file.chip.empty()) {
    const std::optional<protocol::Chip> chip = protocol::parse_chip(file.chip);
    if (!chip) return std::nullopt;
    return std::pair{*chip, std::string("the chip the file names")};
  }
  return std::pair{protocol::Chip::hmc5883l,
                   std::string("the file names no chip: taken as magcal decode takes it; "
                               "--chip qmc5883l names a QMC5883L")};
}

}  // namespace

void apply_chip_option(input::SampleFile& file, std::optional<protocol::Chip> chip,
                       const std::string& name) {
  if (!chip) return;
  const std::string named(protocol::to_string(*chip));
  if (!file.chip.empty() && protocol::parse_chip(file.chip) != chip)
    throw InputError(name + ": the file names the chip " + file.chip + ", --chip " + named);
  file.chip = named;
  file.chip_source = ChipSource::configured;
}

std::size_t drop_overflow_samples(std::string_view program, const std::string& name,
                                  input::SampleFile& file, report::Units units,
                                  FileSamples* low_memory) {
  const auto chip = overflow_chip(file, units);
  if (!chip) return 0;
  const auto in_overflow = [c = chip->first](const Eigen::Vector3d& sample) {
    return protocol::is_overflow_count(c, sample.x()) ||
           protocol::is_overflow_count(c, sample.y()) || protocol::is_overflow_count(c, sample.z());
  };
  std::size_t dropped = 0;
  if (low_memory != nullptr) {
    dropped = low_memory->drop(in_overflow);
  } else {
    dropped = std::erase_if(file.samples, in_overflow);
    file.sample_count -= dropped;
  }
  if (dropped > 0)
    std::fprintf(stderr,
                 "%.*s: %s: warning: %zu samples with an axis at the %s's overflow marker are left "
                 "out, counted in samples.overflow (%s)\n",
                 static_cast<int>(program.size()), program.data(), name.c_str(), dropped,
                 protocol::to_string(chip->first), chip->second.c_str());
  return dropped;
}

}  // namespace magcal::programs
