// The sample-file reader: table-driven, each row a file's text and what the reader must make
// of it.
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "magcal/report/report.hpp"

namespace magcal::report {
namespace {

struct ReadCase {
  const char* legend;
  const char* text;
  std::vector<std::string> columns;
  std::vector<Eigen::Vector3d> expected;
};

SampleFile read(const std::string& text, const std::vector<std::string>& columns = {},
                bool skip_bad = false) {
  std::istringstream in(text);
  SampleFileOptions options;
  options.columns = columns;
  options.skip_bad = skip_bad;
  return read_sample_file(in, options);
}

TEST(SampleFile, ReadsTheSeparatorsAndNumberFormatsOfTheTable) {
  const std::vector<ReadCase> cases = {
      {"whitespace", "1 2 3\n4 5 6\n", {}, {{1, 2, 3}, {4, 5, 6}}},
      {"tabs and runs of spaces", "1\t 2    3\n\t4 5\t6\t\n", {}, {{1, 2, 3}, {4, 5, 6}}},
      {"commas", "1,2,3\n4,5,6\n", {}, {{1, 2, 3}, {4, 5, 6}}},
      {"comma and space", "1, 2, 3\n4 ,5 , 6\n", {}, {{1, 2, 3}, {4, 5, 6}}},
      {"CRLF line ends", "1,2,3\r\n4,5,6\r\n", {}, {{1, 2, 3}, {4, 5, 6}}},
      {"no final newline", "1 2 3\n4 5 6", {}, {{1, 2, 3}, {4, 5, 6}}},
      {"comments and blank lines",
       "# sensor A\n\n  # indented comment\n1 2 3\n\n   \n4 5 6\n",
       {},
       {{1, 2, 3}, {4, 5, 6}}},
      {"negative ints and floats",
       "-163 64 1\n0.25 -1.5e-3 +7\n",
       {},
       {{-163, 64, 1}, {0.25, -1.5e-3, 7}}},
      {"header skipped", "x,y,z\n1,2,3\n", {}, {{1, 2, 3}}},
      {"columns by index", "9 1 2 3 8\n9 4 5 6 8\n", {"2", "3", "4"}, {{1, 2, 3}, {4, 5, 6}}},
      {"columns by index, reordered", "1 2 3\n", {"3", "1", "2"}, {{3, 1, 2}}},
      {"columns by name",
       "ax,ay,az,mx,my,mz\n0,0,1,0.1,0.2,0.3\n",
       {"mx", "my", "mz"},
       {{0.1, 0.2, 0.3}}},
      {"names and indices mixed", "t,mx,my,mz\n5,1,2,3\n", {"mx", "3", "mz"}, {{1, 2, 3}}},
      {"default: first three numeric columns",
       "time,x,y,z\nnoon,1,2,3\nnoon,4,5,6\n",
       {},
       {{1, 2, 3}, {4, 5, 6}}},
      {"unselected junk is not checked",
       "1,2,3,junk\n4,5,6,\n",
       {"1", "2", "3"},
       {{1, 2, 3}, {4, 5, 6}}},
  };
  for (const ReadCase& c : cases) {
    SCOPED_TRACE(c.legend);
    const SampleFile file = read(c.text, c.columns);
    ASSERT_EQ(file.samples.size(), c.expected.size());
    for (std::size_t i = 0; i < c.expected.size(); ++i) {
      EXPECT_EQ(file.samples[i], c.expected[i]) << "sample " << i;
    }
    EXPECT_EQ(file.skipped_lines, 0u);
  }
}

TEST(SampleFile, KeepsTheHeaderNamesAndTheChosenColumns) {
  const SampleFile file = read("# log\nax,ay,az,mx,my,mz\n0,0,1,0.1,0.2,0.3\n", {"mx", "my", "mz"});
  ASSERT_TRUE(file.header.has_value());
  EXPECT_EQ(*file.header, (std::vector<std::string>{"ax", "ay", "az", "mx", "my", "mz"}));
  EXPECT_EQ(file.columns, (std::array<std::size_t, 3>{3, 4, 5}));

  const SampleFile with_bom = read("\xEF\xBB\xBFmx,my,mz\n1,2,3\n", {"mx", "my", "mz"});
  EXPECT_EQ(with_bom.samples.at(0), Eigen::Vector3d(1, 2, 3));

  const SampleFile no_header = read("1 2 3\n");
  EXPECT_FALSE(no_header.header.has_value());
}

struct BadCase {
  const char* legend;
  const char* text;
  std::vector<std::string> columns;
  std::size_t line;          // the line the error must name
  const char* message_part;  // what the message must say
};

TEST(SampleFile, NamesTheLineAndTheProblemOfAMalformedLine) {
  const std::vector<BadCase> cases = {
      {"not a number", "1 2 3\n4 5 6\n1 abc 3\n", {}, 3, "line 3: field 2 'abc' is not a number"},
      {"too few fields", "1 2 3\n4 5\n", {}, 2, "line 2: too few fields (2)"},
      {"NaN", "# c\n1 2 3\nnan 2 3\n", {}, 3, "line 3: field 1 'nan' is not a finite number"},
      {"NaN upper case", "1 2 3\n1 2 NaN\n", {}, 2, "field 3 'NaN' is not a finite number"},
      {"Inf", "1 2 3\n1 inf 3\n", {}, 2, "field 2 'inf' is not a finite number"},
      {"-Infinity", "1 2 3\n1 2 -Infinity\n", {}, 2, "field 3 '-Infinity' is not a finite"},
      {"out of range", "1 2 3\n1 2 1e999\n", {}, 2, "field 3 '1e999' is out of range"},
      {"trailing junk in a number", "1 2 3\n1 2 3x\n", {}, 2, "field 3 '3x' is not a number"},
      {"empty field", "1,2,3\n1,,3\n", {}, 2, "line 2: field 2 is empty"},
      {"column beyond the line",
       "1 2 3 4\n1 2 3\n",
       {"2", "3", "4"},
       2,
       "line 2: column 4 is beyond the line's 3 fields"},
      {"first line junk", "1 abc 3\n1 2 3\n", {}, 1, "line 1: only 2 of its fields are numbers"},
      {"NaN as first line", "nan nan nan\n1 2 3\n", {}, 1, "line 1: field 1 'nan' is not a finite"},
  };
  for (const BadCase& c : cases) {
    SCOPED_TRACE(c.legend);
    try {
      read(c.text, c.columns);
      ADD_FAILURE() << "no error for: " << c.text;
    } catch (const SampleFileError& error) {
      EXPECT_EQ(error.line(), c.line);
      EXPECT_NE(std::string(error.what()).find(c.message_part), std::string::npos)
          << "message: " << error.what();
    }
  }
}

TEST(SampleFile, SkipBadSkipsAndCountsMalformedLines) {
  const SampleFile file =
      read("x y z\n1 2 3\n1 abc 3\n4 5\nnan 1 1\n\n# note\n4 5 6\n1 2 1e999\n7 8 9\n", {}, true);
  ASSERT_EQ(file.samples.size(), 3u);
  EXPECT_EQ(file.samples[2], Eigen::Vector3d(7, 8, 9));
  EXPECT_EQ(file.skipped_lines, 4u);  // abc, too few, nan, 1e999; not the comment or blank
}

TEST(SampleFile, SkipBadAlsoSkipsABadFirstDataLineBeforeChoosingColumns) {
  const SampleFile file = read("1 abc\n1 2 3\n", {}, true);
  ASSERT_EQ(file.samples.size(), 1u);
  EXPECT_EQ(file.skipped_lines, 1u);
}

TEST(SampleFile, UnknownColumnNameListsTheHeadersNames) {
  try {
    read("ax,ay,az,mx,my,mz\n0,0,1,1,2,3\n", {"mx", "my", "bz"}, true);
    FAIL() << "no error";
  } catch (const SampleFileError& error) {
    const std::string message = error.what();
    EXPECT_NE(message.find("no column named 'bz'"), std::string::npos) << message;
    EXPECT_NE(message.find("'ax', 'ay', 'az', 'mx', 'my', 'mz'"), std::string::npos) << message;
    EXPECT_EQ(error.line(), 1u);
  }
}

TEST(SampleFile, ColumnNamesNeedAHeader) {
  EXPECT_THROW(read("1,2,3\n", {"mx", "my", "mz"}), SampleFileError);
  EXPECT_THROW(read("# only a comment\n", {"mx", "my", "mz"}), SampleFileError);
}

TEST(SampleFile, RejectsABadColumnSpec) {
  EXPECT_THROW(read("1 2 3\n", {"0", "1", "2"}), SampleFileError);
  EXPECT_THROW(read("1 2 3\n", {"1", "2"}), SampleFileError);
}

TEST(SampleFile, EmptyInputGivesNoSamples) {
  EXPECT_TRUE(read("").samples.empty());
  EXPECT_TRUE(read("# nothing\n\n").samples.empty());
  const SampleFile header_only = read("x,y,z\n");
  EXPECT_TRUE(header_only.samples.empty());
  EXPECT_TRUE(header_only.header.has_value());
}

TEST(ColumnList, SplitsThreeEntries) {
  EXPECT_EQ(parse_column_list("mx,my,mz"), (std::vector<std::string>{"mx", "my", "mz"}));
  EXPECT_EQ(parse_column_list("4, 5, 6"), (std::vector<std::string>{"4", "5", "6"}));
  EXPECT_THROW(parse_column_list("1,2"), std::invalid_argument);
  EXPECT_THROW(parse_column_list("1,,3"), std::invalid_argument);
  EXPECT_THROW(parse_column_list("1,2,3,4"), std::invalid_argument);
}

}  // namespace
}  // namespace magcal::report
