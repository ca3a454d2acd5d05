// A fresh directory for one test under the system's temp directory, removed with all it holds
// when the test ends.
#pragma once

#include <filesystem>
#include <string_view>

namespace magcal::testing {

struct TempDir {
  std::filesystem::path path;
  // `prefix` names the test in the directory's name (e.g. "magcal-scan").
  explicit TempDir(std::string_view prefix = "magcal-test");
  ~TempDir();
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
};

}  // namespace magcal::testing
