// FileSamples: each pass is a scan of the file (input::scan_sample_path), checked against the
// first scan so that every pass hands the fit the same samples.
#include "file_samples.hpp"

#include <span>
#include <string>
#include <utility>

#include "input_error.hpp"

namespace magcal::programs {

FileSamples::FileSamples(std::string path, input::SampleFileOptions options)
    : path_(std::move(path)), options_(std::move(options)) {
  // The first scan only counts: its samples are not needed before the fit's first pass.
  first_ = input::scan_sample_path(path_, options_, [](std::span<const Eigen::Vector3d>) {});
  if (first_.opened != first_.finished) throw InputError(path_ + " changed while it was read");
}

void FileSamples::pass(Visitor& visitor) const {
  std::size_t handed_on = 0;
  input::SampleScan scan;
  try {
    scan = input::scan_sample_path(path_, options_, [&](std::span<const Eigen::Vector3d> chunk) {
      // More samples than the first read: stop before the fit sees more than size() of them.
      if (chunk.size() > size() - handed_on) changed("it holds more samples than it did");
      handed_on += chunk.size();
      visitor.chunk(chunk);
    });
  } catch (const input::SampleFileError& error) {
    changed(error.what());  // it read without error the first time
  }
  if (scan.opened != first_.opened || scan.finished != first_.opened) {
    changed("its size, modification time or inode differ from the first read's");
  }
  if (scan.file.sample_count != size()) changed("it holds fewer samples than it did");
}

void FileSamples::changed(const std::string& how) const {
  throw InputError(path_ + " changed while it was being fitted (" + how + ")");
}

}  // namespace magcal::programs
