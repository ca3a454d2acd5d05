// The first bytes of one real file read by both of input/'s readers that know byte-order marks:
// a token file refuses every mark, naming it; a sample file drops UTF-8's and refuses the others
// with the way to convert. gzip's magic bytes are no byte-order mark: the sample reader inflates
// what follows them (here no gzip data), and a token file starting with them is refused for its
// control byte as any other.
#include <filesystem>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "magcal/input/sample_file.hpp"
#include "magcal/input/token_file.hpp"
#include "temp_dir.hpp"
#include "text_files.hpp"

namespace magcal::input {
namespace {

namespace fs = std::filesystem;
using magcal::testing::TempDir;
using magcal::testing::write_text;

TEST(ByteOrderMarks, ATokenFileRefusesEachByNameAndASampleFileDropsUtf8sAndRefusesTheRest) {
  const TempDir dir("magcal-bom");
  struct Case {
    const char* legend;
    std::string start;
    const char* token_error;   // a part of the token file's refusal
    const char* sample_error;  // the start of the sample file's error; null: read
  };
  const std::vector<Case> cases = {
      {"UTF-8", "\xEF\xBB\xBF", " starts with a UTF-8 byte-order mark (0xEF 0xBB 0xBF)", nullptr},
      {"UTF-16 little-endian", "\xFF\xFE",
       " starts with a UTF-16 little-endian byte-order mark (0xFF 0xFE)",
       "line 1: the file is UTF-16 text (it starts with a UTF-16 byte order mark); save it as "
       "UTF-8 (iconv -f UTF-16 -t UTF-8)"},
      {"UTF-16 big-endian", "\xFE\xFF",
       " starts with a UTF-16 big-endian byte-order mark (0xFE 0xFF)",
       "line 1: the file is UTF-16 text (it starts with a UTF-16 byte order mark); save it as "
       "UTF-8 (iconv -f UTF-16 -t UTF-8)"},
      {"gzip", "\x1F\x8B\x08", ": the token contains a space or control character",
       "not valid gzip data: "},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.legend);
    const fs::path path = dir.path() / "file";
    write_text(path, c.start + "1,2,3\n");
    fs::permissions(path, fs::perms::owner_read | fs::perms::owner_write);

    const TokenFile token = read_token_file(path.string());
    EXPECT_FALSE(token.token) << *token.token;
    EXPECT_NE(token.error.find("token file " + path.string() + c.token_error), std::string::npos)
        << token.error;

    if (c.sample_error == nullptr) {
      const SampleFile samples = read_sample_path(path.string(), {});
      ASSERT_EQ(samples.samples.size(), 1u);
      EXPECT_EQ(samples.samples[0], Eigen::Vector3d(1, 2, 3));
      continue;
    }
    try {
      read_sample_path(path.string(), {});
      ADD_FAILURE() << "read as text";
    } catch (const SampleFileError& error) {
      // The marks are line 1's; gzip data is the file's as a whole.
      EXPECT_EQ(error.line(), std::string_view(c.sample_error).starts_with("line 1") ? 1u : 0u);
      EXPECT_TRUE(std::string(error.what()).starts_with(c.sample_error)) << error.what();
    }
  }
  // The same file without a mark: one token, one sample.
  const fs::path plain = dir.path() / "plain";
  write_text(plain, "1,2,3\n");
  fs::permissions(plain, fs::perms::owner_read | fs::perms::owner_write);
  EXPECT_EQ(read_token_file(plain.string()).token, "1,2,3");
  EXPECT_EQ(read_sample_path(plain.string(), {}).samples.size(), 1u);
}

}  // namespace
}  // namespace magcal::input
