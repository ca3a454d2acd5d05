// A sample file as the fit's source of passes (`magcal fit --low-memory`): read again for every
// pass instead of held, so memory stays flat however long the file. The price is the reading:
// one read per pass of the fit (how many, measured: fit/README.md, "Memory").
#pragma once

#include <cstddef>
#include <functional>
#include <string>

#include "magcal/fit/sample_passes.hpp"
#include "magcal/input/sample_file.hpp"

namespace magcal::programs {

class FileSamples final : public fit::SamplePasses {
 public:
  // Reads the file once, for what a command reports of it before fitting: its errors (thrown as
  // input::SampleFileError, as read_sample_path throws them), warnings, counts and sample count.
  // Throws InputError for a path that is no regular file (a pipe cannot be read again).
  FileSamples(std::string path, input::SampleFileOptions options);

  // The first read's counts, warnings, header and columns; `samples` is empty.
  const input::SampleFile& file() const { return first_.file; }

  // From now on the passes leave out the samples `drops` takes (a chip's overflow markers):
  // counted by one more read of the file, whose count this returns. Throws as pass() does.
  using Drop = std::function<bool(const Eigen::Vector3d&)>;
  std::size_t drop(Drop drops);

  std::size_t size() const override { return first_.file.sample_count - dropped_; }
  // Reads the file again and hands its samples on. Throws InputError ("PATH changed while it
  // was being fitted") when it is not the file first read: another file at the path, another
  // size or modification time, another sample count, or a read that now fails.
  void pass(Visitor& visitor) const override;

 private:
  // One read of the file for a pass, checked against the first, handing on at most `most`
  // samples; returns how many it handed on.
  std::size_t read_pass(Visitor& visitor, std::size_t most) const;
  [[noreturn]] void changed(const std::string& how) const;

  std::string path_;
  input::SampleFileOptions options_;
  input::SampleScan first_;
  Drop drops_;               // empty: every sample is handed on
  std::size_t dropped_ = 0;  // samples of the file drops_ takes
};

}  // namespace magcal::programs
