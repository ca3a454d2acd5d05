// FileSamples: each pass is a scan of the file (input::scan_sample_path), checked against the
// first scan so that every pass hands the fit the same samples.
#include "file_samples.hpp"

#include <sys/stat.h>

#include <span>
#include <string>
#include <utility>
#include <vector>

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

namespace {

// Takes a pass's samples without keeping them.
class IgnoringVisitor final : public fit::SamplePasses::Visitor {
 public:
  void chunk(std::span<const Eigen::Vector3d>) override {}
};

}  // namespace

std::size_t FileSamples::drop(Drop drops) {
  drops_ = std::move(drops);
  dropped_ = 0;
  IgnoringVisitor ignoring;
  dropped_ = first_.file.sample_count - read_pass(ignoring, first_.file.sample_count);
  return dropped_;
}

void FileSamples::pass(Visitor& visitor) const {
  // The same count of samples in the file, but not of those dropped: other samples.
  if (read_pass(visitor, size()) != size()) changed("its samples differ from the first read's");
}

std::size_t FileSamples::read_pass(Visitor& visitor, std::size_t most) const {
  std::size_t read = 0;  // samples of the file, dropped ones too
  std::size_t handed_on = 0;
  std::vector<Eigen::Vector3d> kept;  // with drops_: a chunk without the dropped samples
  input::SampleScan scan;
  try {
    scan = input::scan_sample_path(path_, options_, [&](std::span<const Eigen::Vector3d> chunk) {
      read += chunk.size();
      if (drops_) {
        kept.clear();
        for (const Eigen::Vector3d& sample : chunk)
          if (!drops_(sample)) kept.push_back(sample);
        chunk = kept;
      }
      // More samples than the first read: stop before the fit sees more than it did.
      if (read > first_.file.sample_count || chunk.size() > most - handed_on)
        changed("it holds more samples than it did");
      handed_on += chunk.size();
      if (!chunk.empty()) visitor.chunk(chunk);
    });
  } catch (const input::SampleFileError& error) {
    changed(error.what());  // it read without error the first time
  }
  if (scan.opened != first_.opened || scan.finished != first_.opened) {
    changed("its size, modification time or inode differ from the first read's");
  }
  if (scan.file.sample_count != first_.file.sample_count)
    changed("it holds fewer samples than it did");
  return handed_on;
}

void FileSamples::changed(const std::string& how) const {
  throw InputError(path_ + " changed while it was being fitted (" + how + ")");
}

}  // namespace magcal::programs
