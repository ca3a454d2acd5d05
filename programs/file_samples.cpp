// FileSamples: each pass is a scan of the file (input::scan_sample_path), checked against the
// first scan so that every pass hands the fit the same samples.
#include "file_samples.hpp"

#include <sys/stat.h>

#include <span>
#include <string>
#include <utility>

#include "input_error.hpp"

namespace magcal::programs {

FileSamples::FileSamples(std::string path, input::SampleFileOptions options)
    : path_(std::move(path)), options_(std::move(options)) {
  // A pipe or a device gives its bytes once (and opening a FIFO again could wait for ever). A
  // path that cannot be stat'ed is left to the scan, which names the problem as usual.
  struct stat info {};
  if (::stat(path_.c_str(), &info) == 0 && !S_ISREG(info.st_mode)) {
    throw InputError(path_ +
                     " is not a regular file, and --low-memory reads it again for each "
                     "pass of the fit");
  }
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
