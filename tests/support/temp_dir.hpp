// A fresh directory for one test under the system's temp directory ($TMPDIR, else /tmp),
// removed with all it holds when the test ends.
#pragma once

#include <filesystem>
#include <string_view>

namespace magcal::testing {

class TempDir {
 public:
  // `prefix` names the test in the directory's name (e.g. "magcal-scan").
  explicit TempDir(std::string_view prefix = "magcal-test");
  ~TempDir();
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  // Read-only, so no test can point the destructor's remove_all somewhere else.
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

}  // namespace magcal::testing
