// The things a path may name, made in one directory for the tests of readers that must tell
// them apart: a regular file of twelve bytes, a symlink to it, a FIFO and a symlink loop.
#pragma once

#include <sys/stat.h>

#include <filesystem>
#include <stdexcept>

#include "text_files.hpp"

namespace magcal::input {

struct PathKinds {
  explicit PathKinds(const std::filesystem::path& dir)
      : file(dir / "file.txt"), link(dir / "link"), fifo(dir / "fifo"), loop(dir / "loop") {
    magcal::testing::write_text(file, "twelve bytes");
    if (::mkfifo(fifo.c_str(), 0600) != 0) throw std::runtime_error("mkfifo " + fifo.string());
    std::filesystem::create_symlink(loop, loop);
    std::filesystem::create_symlink(file, link);
  }
  std::filesystem::path file, link, fifo, loop;
};

}  // namespace magcal::input
