// `magcal fit` as a user runs it: the real binary on real files (and stdin), exit status,
// stdout and stderr.
#include <fcntl.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "magcal/report/report.hpp"
#include "temp_dir.hpp"
#include "text_files.hpp"

namespace {

using magcal::testing::TempDir;
using nlohmann::json;
namespace fs = std::filesystem;

// Calibrated radius std of the public captures (fit/README.md, verdict table: 0.013-0.021); the
// tolerance allows for the estimator's choices (outlier rule, refinement), not for a wrong fit:
// the raw spread of these captures is 3.6 % and 1.3 % of the radius.
constexpr double kBazhinRadiusStd = 0.021;
constexpr double kCkExplorerRadiusStd = 0.013;
constexpr double kRadiusStdTolerance = 0.003;
// The calibrated radius is 1 by construction (no --field); allow the spread of a sphere fit.
constexpr double kUnitRadiusTolerance = 0.01;

struct RunResult {
  int exit_status = -1;
  std::string out;
  std::string err;
};

std::string slurp(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// True when the text holds "nan" or "inf" (any case, "infinity" too) as a word of its own,
// that is, not inside a longer word such as "information". (No std::regex: GCC 12's <regex>
// trips -Wmaybe-uninitialized under the sanitizer build.)
bool has_non_finite_word(const std::string& text) {
  auto is_letter = [](char c) { return std::isalpha(static_cast<unsigned char>(c)) != 0; };
  std::string lower = text;
  for (char& c : lower) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  for (const std::string word : {"nan", "inf", "infinity"}) {
    for (std::size_t at = lower.find(word); at != std::string::npos;
         at = lower.find(word, at + 1)) {
      const std::size_t end = at + word.size();
      if ((at == 0 || !is_letter(lower[at - 1])) && (end == lower.size() || !is_letter(lower[end])))
        return true;
    }
  }
  return false;
}

std::string shell_quote(const std::string& text) {
  std::string out = "'";
  for (char c : text) {
    if (c == '\'') {
      out += "'\\''";
    } else {
      out += c;
    }
  }
  return out + "'";
}

const std::string kBazhin = std::string(MAGCAL_TESTDATA_DIR) + "/bazhin-ellipsoid/mag_out.txt";
const std::string kCkExplorer =
    std::string(MAGCAL_TESTDATA_DIR) + "/ck-explorer-accmag/acc_mag_log.csv";

class FitCommand : public ::testing::Test {
 protected:
  fs::path write_file(const std::string& name, const std::string& text) {
    const fs::path path = dir_ / name;
    std::ofstream(path) << text;
    return path;
  }

  // Runs `magcal fit ARGS...` with stdin from `stdin_path`.
  RunResult run(const std::vector<std::string>& args, const fs::path& stdin_path = "/dev/null") {
    return run_tool("fit", args, stdin_path);
  }
  // Runs `magcal TOOL ARGS...` the same way.
  RunResult run_tool(const std::string& tool, const std::vector<std::string>& args,
                     const fs::path& stdin_path = "/dev/null") {
    std::string command = shell_quote(MAGCAL_PATH) + " " + tool;
    for (const std::string& arg : args) command += " " + shell_quote(arg);
    const fs::path out = dir_ / "stdout.txt";
    const fs::path err = dir_ / "stderr.txt";
    command += " <" + shell_quote(stdin_path.string()) + " >" + shell_quote(out.string()) + " 2>" +
               shell_quote(err.string());
    const int status = std::system(command.c_str());
    RunResult result;
    result.exit_status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    result.out = slurp(out);
    result.err = slurp(err);
    // Whatever happened, no output may carry a NaN or an Inf.
    EXPECT_FALSE(has_non_finite_word(result.out)) << result.out;
    return result;
  }

  // The calibration verify's tests of the ck-explorer capture start from: the capture fitted in
  // `units`, its result written to result.json. Its path, or empty (a failure added) when the
  // fit failed.
  fs::path ck_explorer_result(const std::string& units) {
    const RunResult fit = run({"--units", units, kCkExplorer});
    EXPECT_EQ(fit.exit_status, 0) << fit.err;
    if (fit.exit_status != 0) return {};
    return write_file("result.json", fit.out);
  }

  TempDir temp_{"magcal-fit-test"};
  const fs::path& dir_ = temp_.path();
};

TEST(NonFiniteWord, FindsNanAndInfAsWordsOnly) {
  EXPECT_TRUE(has_non_finite_word("{\"radius\": nan}"));
  EXPECT_TRUE(has_non_finite_word("x = -Inf"));
  EXPECT_TRUE(has_non_finite_word("Infinity"));
  EXPECT_FALSE(has_non_finite_word("information about the nanotesla range"));
  EXPECT_FALSE(has_non_finite_word("{\"radius\": 1.0}"));
}

TEST_F(FitCommand, BazhinCaptureFitsGood) {
  const RunResult r = run({kBazhin});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j.at("quality").at("verdict"), "good") << j.at("quality").dump();
  EXPECT_NEAR(j.at("verification").at("radius_std").get<double>(), kBazhinRadiusStd,
              kRadiusStdTolerance);
  EXPECT_NEAR(j.at("verification").at("radius").get<double>(), 1.0, kUnitRadiusTolerance);
  EXPECT_EQ(j.at("samples").at("total"), 347);
  EXPECT_EQ(j.at("samples").at("skipped_lines"), 0);
  EXPECT_EQ(j.at("units"), "unknown");
}

TEST_F(FitCommand, CkExplorerCaptureFitsGoodByColumnNames) {
  const RunResult r = run({"--columns", "mx,my,mz", "--units", "gauss", kCkExplorer});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j.at("quality").at("verdict"), "good") << j.at("quality").dump();
  EXPECT_NEAR(j.at("verification").at("radius_std").get<double>(), kCkExplorerRadiusStd,
              kRadiusStdTolerance);
  EXPECT_EQ(j.at("samples").at("total"), 12000);
  EXPECT_EQ(j.at("units"), "gauss");
  // The magnetometer columns, not the accelerometer's (|a| ~ 1 g): the field is ~0.31 gauss.
  EXPECT_NEAR(j.at("calibration").at("field_radius").get<double>(), 0.31, 0.03);
}

// Files as people have them: the capture's own header picks its magnetometer columns, behind
// a logger's metadata lines too, behind a title whose ';' does not make the file a ';' one, and
// from a gzip copy.
TEST_F(FitCommand, CkExplorerCapturePicksTheMagnetometerColumnsByTheirNames) {
  const std::string capture = slurp(kCkExplorer);
  const fs::path with_metadata =
      write_file("qmc.csv", "Fs,50.00\nInitialization time,60\n" + capture);
  const fs::path titled = write_file("titled.csv", "Logger v2; rate 50 Hz\n" + capture);
  ASSERT_EQ(std::system(("gzip -c " + shell_quote(with_metadata.string()) + " > " +
                         shell_quote(with_metadata.string() + ".gz"))
                            .c_str()),
            0);
  const RunResult by_columns = run({"--columns", "mx,my,mz", "--units", "gauss", kCkExplorer});
  ASSERT_EQ(by_columns.exit_status, 0) << by_columns.err;
  for (const std::string& path :
       {kCkExplorer, with_metadata.string(), with_metadata.string() + ".gz", titled.string()}) {
    const RunResult r = run({"--units", "gauss", path});
    ASSERT_EQ(r.exit_status, 0) << path << ": " << r.err;
    EXPECT_EQ(r.out, by_columns.out) << path;
    EXPECT_EQ(r.err.find("warning"), std::string::npos) << r.err;
  }
}

// Lines before the header that are no data, titles and notes with any count of numbers among
// their words, are read past as --help says: the capture fits as without them, with --skip-bad
// too, and --columns names still find the header.
TEST_F(FitCommand, TitleAndNoteLinesBeforeTheHeaderAreReadPastWhateverTheirNumbers) {
  const std::string capture = slurp(kCkExplorer);
  const RunResult plain = run({"--units", "gauss", kCkExplorer});
  ASSERT_EQ(plain.exit_status, 0) << plain.err;
  for (const std::string title :
       {"Magnetometer log, 100 Hz, 3 axes, 16 bit\n", "Logged 2024-05-01 by rig 3 unit 12 run 4\n",
        "Calibration run 7\n", "HMC5883L rev 2\n"}) {
    SCOPED_TRACE(title);
    const fs::path path = write_file("titled.csv", title + capture);
    for (const std::vector<std::string>& extra :
         {std::vector<std::string>{}, std::vector<std::string>{"--skip-bad"},
          std::vector<std::string>{"--columns", "mx,my,mz"}}) {
      std::vector<std::string> args = extra;
      for (const std::string& arg : {std::string("--units"), std::string("gauss"), path.string()})
        args.push_back(arg);
      const RunResult r = run(args);
      ASSERT_EQ(r.exit_status, 0) << r.err;
      EXPECT_EQ(r.out, plain.out);
    }
  }
  const RunResult help = run({"--help"});
  EXPECT_NE(help.out.find("metadata lines before the data (more words than numbers"),
            std::string::npos)
      << help.out;
}

// A headerless copy of the acc_mag capture (six numbers a line, the accelerometer first) and a
// capture with a millis column: nothing names their columns, so no fit of the first three (the
// accelerometer fitted "good", field_radius 1.0006), but exit 2 naming the line's numbers and
// a --columns that reads it, which then fits the magnetometer as the header's names do.
TEST_F(FitCommand, AHeaderlessLineOfMoreThanThreeNumbersNeedsColumns) {
  std::string capture = slurp(kCkExplorer);
  const fs::path headerless = write_file("nohdr.csv", capture.substr(capture.find('\n') + 1));
  for (const std::vector<std::string>& extra :
       {std::vector<std::string>{}, std::vector<std::string>{"--skip-bad"},
        std::vector<std::string>{"--low-memory"}}) {
    std::vector<std::string> args = extra;
    args.push_back(headerless.string());
    const RunResult r = run(args);
    EXPECT_EQ(r.exit_status, 2);
    EXPECT_TRUE(r.out.empty()) << r.out;
    EXPECT_NE(r.err.find("line 1: 6 numbers, where a line holds 3 (x, y, z), and no header names "
                         "its columns (1 '-0.0969686', 2 '0.148642'"),
              std::string::npos)
        << r.err;
    EXPECT_NE(r.err.find("--columns 4,5,6"), std::string::npos) << r.err;
  }
  const RunResult by_number = run({"--columns", "4,5,6", "--units", "gauss", headerless.string()});
  ASSERT_EQ(by_number.exit_status, 0) << by_number.err;
  EXPECT_EQ(json::parse(by_number.out).at("calibration"),
            json::parse(run({"--units", "gauss", kCkExplorer}).out).at("calibration"));
  std::string millis;
  for (int i = 0; i < 60; ++i) {
    const double t = 0.5 * i, z = std::sin(0.21 * i);
    const double r = std::sqrt(1 - z * z);
    millis += std::to_string(20 * i) + "," + std::to_string(40 * r * std::cos(t)) + "," +
              std::to_string(40 * r * std::sin(t)) + "," + std::to_string(40 * z) + "\n";
  }
  const RunResult timed = run({write_file("millis.csv", millis).string()});
  EXPECT_EQ(timed.exit_status, 2);
  EXPECT_NE(timed.err.find("line 1: 4 numbers"), std::string::npos) << timed.err;
  EXPECT_NE(timed.err.find("--columns 2,3,4"), std::string::npos) << timed.err;
}

// --columns names match the header as its own names are matched (MagX by magx), and one
// column given twice is refused naming it: by the command line as written, by the header when
// a name and a number are one column.
TEST_F(FitCommand, ColumnsMatchHeaderNamesWithoutCaseAndMayNotRepeat) {
  std::string capture = slurp(kCkExplorer);
  const fs::path named =
      write_file("MagX.csv", "AccX,AccY,AccZ,MagX,MagY,MagZ" + capture.substr(capture.find('\n')));
  const RunResult as_written = run({"--columns", "MagX,MagY,MagZ", named.string()});
  ASSERT_EQ(as_written.exit_status, 0) << as_written.err;
  for (const char* columns : {"magx,magy,magz", "MAG_X,mag_y,Mag Z"}) {
    SCOPED_TRACE(columns);
    const RunResult r = run({"--columns", columns, named.string()});
    ASSERT_EQ(r.exit_status, 0) << r.err;
    EXPECT_EQ(r.out, as_written.out);
  }
  const RunResult both = run({"--columns", "MagX,MagY,4", named.string()});
  EXPECT_EQ(both.exit_status, 2);
  EXPECT_NE(both.err.find("--columns 'MagX' and '4' are both column 4 ('MagX' in the header, "
                          "line 1): x, y and z need three different columns"),
            std::string::npos)
      << both.err;
}

// Chosen by --columns, by number or name: the warning says what they are named like, and does
// not advise choosing them with --columns.
TEST_F(FitCommand, WarnsWhenFittingColumnsNamedLikeTheAccelerometers) {
  for (const char* columns : {"1,2,3", "ax,ay,az"}) {
    const RunResult r = run({"--columns", columns, kCkExplorer});
    EXPECT_NE(r.err.find("warning"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("'ax', named like another sensor's"), std::string::npos) << r.err;
    EXPECT_EQ(r.err.find("choose them"), std::string::npos) << r.err;
  }
}

// Bazhin's capture (counts) as a phone's phyphox export or a timestamped Bx,By,Bz log writes it:
// the field columns are fitted, never the time column before them.
std::string bazhin_as(const std::string& header) {
  std::ifstream in(kBazhin);
  std::string text = header + "\n";
  double x = 0, y = 0, z = 0;
  for (int n = 1; in >> x >> y >> z; ++n)
    text += std::to_string(n) + "," + std::to_string(x / 4) + "," + std::to_string(y / 4) + "," +
            std::to_string(z / 4) + "\n";
  return text;
}

TEST_F(FitCommand, ATimeColumnBeforeTheFieldColumnsIsNotFitted) {
  const std::string field = "\"Magnetic Field ";
  const std::string in_ut = " (\xc2\xb5T)\"";  // phyphox's µT
  const std::string phyphox =
      write_file("ph.csv", bazhin_as("\"Time (s)\"," + field + "x" + in_ut + "," + field + "y" +
                                     in_ut + "," + field + "z" + in_ut))
          .string();
  const RunResult by_columns = run({"--columns", "2,3,4", "--units", "uT", phyphox});
  ASSERT_EQ(by_columns.exit_status, 0) << by_columns.err;
  EXPECT_EQ(json::parse(by_columns.out).at("quality").at("verdict"), "good");
  const RunResult r = run({phyphox});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  EXPECT_EQ(json::parse(r.out).at("units"), "uT");  // the header's "(µT)"
  EXPECT_EQ(r.out, by_columns.out);
  EXPECT_TRUE(r.err.empty()) << r.err;
  for (const char* header : {"timestamp,Bx,By,Bz", "timestamp,a,b,c", "t,u,v,w"}) {
    const std::string timed = write_file("timed.csv", bazhin_as(header)).string();
    const RunResult by_default = run({timed});
    ASSERT_EQ(by_default.exit_status, 0) << header << ": " << by_default.err;
    EXPECT_EQ(by_default.out, run({"--columns", "2,3,4", timed}).out) << header;
  }
}

// JSON keys name their unit as a header's names do: the same lines as a CSV of x_mG,y_mG,z_mG
// fit in mG, export to ArduPilot without --units, and refuse a --units that contradicts them.
TEST_F(FitCommand, AUnitInJsonKeysIsTheSamplesUnitAsInAHeader) {
  std::ifstream in(kBazhin);
  std::string csv = "x_mG,y_mG,z_mG\n", lines;
  std::string x, y, z;
  while (in >> x >> y >> z) {
    csv += x + "," + y + "," + z + "\n";
    lines += "{\"x_mG\": " + x + ", \"y_mG\": " + y + ", \"z_mG\": " + z + "}\n";
  }
  const std::string json_path = write_file("mag.jsonl", lines).string();
  const RunResult from_csv = run({write_file("mag.csv", csv).string()});
  const RunResult r = run({json_path});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  EXPECT_EQ(json::parse(r.out).at("units"), "mG");
  EXPECT_EQ(r.out, from_csv.out);
  const RunResult ardupilot = run({"--format", "ardupilot", json_path});
  EXPECT_EQ(ardupilot.exit_status, 0) << ardupilot.err;
  EXPECT_NE(ardupilot.out.find("COMPASS_OFS_X"), std::string::npos) << ardupilot.out;
  const RunResult gauss = run({"--units", "gauss", json_path});
  EXPECT_EQ(gauss.exit_status, 2);
  EXPECT_NE(gauss.err.find("--units gauss contradicts"), std::string::npos) << gauss.err;
  EXPECT_NE(gauss.err.find("its JSON keys name the values x_mG, y_mG, z_mG"), std::string::npos)
      << gauss.err;
}

// A MotionCal serial log: "Raw:ax,ay,az,gx,gy,gz,mx,my,mz" with the magnetometer in integers of
// 0.1 uT (PJRC MotionCal, 10 LSB/uT). A 48 uT field offset by (12, -30, 7) uT, turned through
// every direction, is fitted in uT whether --units says ut or nothing; another unit is refused.
TEST_F(FitCommand, MotionCalRawLinesAreFittedInMicrotesla) {
  std::string log;
  const int n = 600;
  for (int i = 0; i < n; ++i) {  // golden-spiral directions
    const double z = 1 - 2 * (i + 0.5) / n;
    const double r = std::sqrt(1 - z * z);
    const double a = i * std::numbers::pi * (3 - std::sqrt(5.0));
    const double mx = 48 * r * std::cos(a) + 12, my = 48 * r * std::sin(a) - 30, mz = 48 * z + 7;
    log += "Raw:10,-20,8192,1,2,3," + std::to_string(std::lround(10 * mx)) + "," +
           std::to_string(std::lround(10 * my)) + "," + std::to_string(std::lround(10 * mz)) + "\n";
  }
  const fs::path path = write_file("motioncal.txt", log);
  for (const std::vector<std::string>& units :
       {std::vector<std::string>{}, std::vector<std::string>{"--units", "ut"}}) {
    std::vector<std::string> args = units;
    args.push_back(path.string());
    const RunResult r = run(args);
    ASSERT_EQ(r.exit_status, 0) << r.err;
    const json j = json::parse(r.out);
    EXPECT_EQ(j.at("units"), "uT");
    EXPECT_NEAR(j.at("calibration").at("field_radius").get<double>(), 48.0, 0.05);
    EXPECT_NEAR(j.at("calibration").at("b")[1].get<double>(), -30.0, 0.05);
  }
  const RunResult both = run({"--units", "ut", "--input-units", "gauss", path.string()});
  EXPECT_EQ(both.exit_status, 2);
  EXPECT_NE(both.err.find("--input-units 'gauss' contradicts the unit given before (uT)"),
            std::string::npos)
      << both.err;
  EXPECT_EQ(run({"--units", "ut", "--input-units", "uT", path.string()}).exit_status, 0);
  const RunResult gauss = run({"--units", "gauss", path.string()});
  EXPECT_EQ(gauss.exit_status, 2);
  EXPECT_NE(gauss.err.find("MotionCal Raw: lines carry 0.1 uT"), std::string::npos) << gauss.err;
}

// A file of tagged records without a sample (a sketch's details) is never called empty, and
// the message says which labelled lines are read.
TEST_F(FitCommand, AFileOfTaggedRecordsWithoutSamplesIsNotCalledEmptyAndNamesMagcalDecode) {
  const fs::path path = write_file("details.txt", "Sensor: HMC5883\nResolution: 0.20 uT\n");
  const RunResult r = run({path.string()});
  EXPECT_EQ(r.exit_status, 2);
  EXPECT_EQ(r.err.find("empty"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("2 lines read past"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("magcal decode"), std::string::npos) << r.err;
}

// The Bazhin capture written as a sketch prints it, one labelled form per file: `fmt` with
// %X %Y %Z for the numbers, `eol` the line end.
std::string labelled_capture(const std::string& fmt, const std::string& eol = "\n") {
  std::istringstream in(slurp(kBazhin));
  std::string out;
  std::string x, y, z;
  while (in >> x >> y >> z) {
    std::string line = fmt;
    for (const auto& [key, value] : {std::pair{"%X", x}, {"%Y", y}, {"%Z", z}})
      line.replace(line.find(key), 2, value);
    out += line + eol;
  }
  return out;
}

// Every labelled form of protocol/FORMAT.md that the column reader used to read past or refuse:
// `magcal fit FILE` fits it as `magcal decode FILE | magcal fit -` does, and as the plain file.
TEST_F(FitCommand, ALabelledCaptureFitsAsMagcalDecodePipedIntoMagcalFit) {
  const RunResult plain = run({kBazhin});
  ASSERT_EQ(plain.exit_status, 0) << plain.err;
  const json plain_calibration = json::parse(plain.out).at("calibration");
  const std::vector<std::pair<std::string, std::string>> forms = {
      {"X: %X  Y: %Y  Z: %Z", "\n"},
      {"X: %X  Y: %Y  Z: %Z  uT", "\r\n"},  // Serial.println's CRLF, a unit word
      {"x=%X y=%Y z=%Z", "\n"},
      {"X:%X Y:%Y Z:%Z", "\n"},
      {"Mag: %X, %Y, %Z", "\r\n"},
      {"mag: %X, %Y, %Z", "\n"},
      {"mx=%X my=%Y mz=%Z", "\n"},
      {"z=%Z x=%X y=%Y", "\n"},
      {"(%X, %Y, %Z)", "\n"},
  };
  for (const auto& [fmt, eol] : forms) {
    SCOPED_TRACE(fmt);
    const fs::path path = write_file("capture.txt", labelled_capture(fmt, eol));
    const RunResult direct = run({path.string()});
    ASSERT_EQ(direct.exit_status, 0) << direct.err;
    const RunResult decoded = run_tool("decode", {path.string()});
    ASSERT_EQ(decoded.exit_status, 0) << decoded.err;
    const RunResult piped = run({"-"}, write_file("decoded.txt", decoded.out));
    ASSERT_EQ(piped.exit_status, 0) << piped.err;
    const json result = json::parse(direct.out);
    EXPECT_EQ(result.at("calibration"), json::parse(piped.out).at("calibration"));
    EXPECT_EQ(result.at("calibration"), plain_calibration);
    EXPECT_EQ(result.at("samples").at("total"), 347);
  }
}

// A labelled line's values are in counts or what --units says, as decode's are in counts or
// what --input-units says: the fit's unit is decode's.
TEST_F(FitCommand, ALabelledCapturesUnitIsTheOneGivenAsForMagcalDecode) {
  const fs::path path = write_file("capture.txt", labelled_capture("X: %X  Y: %Y  Z: %Z  uT"));
  const RunResult counts = run({path.string()});
  ASSERT_EQ(counts.exit_status, 0) << counts.err;
  EXPECT_EQ(json::parse(counts.out).at("units"), json::parse(run({kBazhin}).out).at("units"));
  const RunResult direct = run({"--units", "uT", path.string()});
  ASSERT_EQ(direct.exit_status, 0) << direct.err;
  const RunResult decoded = run_tool("decode", {"--input-units", "uT", path.string()});
  ASSERT_EQ(decoded.exit_status, 0) << decoded.err;
  EXPECT_NE(decoded.err.find("\"units\": \"uT\""), std::string::npos) << decoded.err;
  const RunResult piped = run({"--units", "uT", "-"}, write_file("decoded.txt", decoded.out));
  ASSERT_EQ(piped.exit_status, 0) << piped.err;
  const json result = json::parse(direct.out);
  EXPECT_EQ(result.at("units"), "uT");
  EXPECT_EQ(result.at("calibration"), json::parse(piped.out).at("calibration"));
}

// A sketch's banner before its lines is read past; data lines of another form among them are
// refused with a message that says so.
TEST_F(FitCommand, ALabelledCaptureWithABannerFitsAndOneMixedWithDataLinesIsRefused) {
  const std::string capture = labelled_capture("X: %X  Y: %Y  Z: %Z  uT");
  const RunResult banner =
      run({write_file("banner.txt", "HMC5883 Magnetometer Test\nSensor: HMC5883\n" + capture)
               .string()});
  ASSERT_EQ(banner.exit_status, 0) << banner.err;
  EXPECT_EQ(json::parse(banner.out).at("calibration"),
            json::parse(run({kBazhin}).out).at("calibration"));
  const RunResult mixed =
      run({write_file("mixed.txt", "mx,my,mz\n-163,64,1\n" + capture).string()});
  EXPECT_EQ(mixed.exit_status, 2);
  EXPECT_NE(
      mixed.err.find("mixes 347 lines with axis labels (from line 3) with a data line of another"),
      std::string::npos)
      << mixed.err;
}

// The Bazhin capture with three readings an HMC5883L flags as overflow (-4096 on one axis,
// its datasheet's marker) after lines 50, 150 and 250, with `first` before it.
std::string with_overflow_lines(const std::string& first, const std::string& fmt) {
  std::istringstream in(labelled_capture(fmt));
  std::string out = first;
  std::string line;
  const std::vector<std::string> overflow = {"-4096 64 1", "-163 -4096 1", "-163 64 -4096"};
  for (int i = 1; std::getline(in, line); ++i) {
    out += line + "\n";
    if (i % 100 == 50 && i < 300) {
      std::istringstream xyz(overflow[static_cast<std::size_t>(i / 100)]);
      std::string x, y, z;
      xyz >> x >> y >> z;
      std::string marked = fmt;
      for (const auto& [key, value] : {std::pair{"%X", x}, {"%Y", y}, {"%Z", z}})
        marked.replace(marked.find(key), 2, value);
      out += marked + "\n";
    }
  }
  return out;
}

// A saturated axis reads -4096 on an HMC5883L: in a file of counts whose chip is that or not
// named, such a sample is not fitted but counted, as magcal decode drops it, so the calibration
// is the capture's without them. On a QMC5883L (+-32768) -4096 is a reading, kept.
TEST_F(FitCommand, OverflowMarkersOfAnHmc5883lInCountsAreNotFittedButCounted) {
  const json clean = json::parse(run({"--no-outlier-rejection", kBazhin}).out).at("calibration");
  for (const std::string fmt : {"%X %Y %Z", "X: %X  Y: %Y  Z: %Z  uT"}) {
    SCOPED_TRACE(fmt);
    for (const std::string first : {"", "# chip: hmc5883l\n"}) {
      const fs::path path = write_file("overflow.txt", with_overflow_lines(first, fmt));
      for (const std::vector<std::string>& options :
           {std::vector<std::string>{}, {"--low-memory"}, {"--units", "counts"}}) {
        std::vector<std::string> args = {"--no-outlier-rejection", path.string()};
        args.insert(args.begin(), options.begin(), options.end());
        const RunResult fitted = run(args);
        ASSERT_EQ(fitted.exit_status, 0) << fitted.err;
        const json result = json::parse(fitted.out);
        EXPECT_EQ(result.at("calibration"), clean);
        EXPECT_EQ(result.at("samples").at("overflow"), 3);
        EXPECT_EQ(result.at("samples").at("total"), 347);
        EXPECT_NE(fitted.err.find("warning: 3 samples with an axis at the hmc5883l's overflow"),
                  std::string::npos)
            << fitted.err;
      }
      // magcal decode drops them too: the same fit through it.
      const RunResult decoded = run_tool("decode", {path.string()});
      ASSERT_EQ(decoded.exit_status, 0) << decoded.err;
      const RunResult piped =
          run({"--no-outlier-rejection", "-"}, write_file("decoded.txt", decoded.out));
      ASSERT_EQ(piped.exit_status, 0) << piped.err;
      EXPECT_EQ(json::parse(piped.out).at("calibration"), clean);
    }
    // A QMC5883L's -4096 is a reading, and so is a field unit's: fitted.
    const fs::path qmc = write_file("qmc.txt", with_overflow_lines("# chip: qmc5883l\n", fmt));
    const fs::path plain = write_file("plain.txt", with_overflow_lines("", fmt));
    for (const std::vector<std::string>& args : {std::vector<std::string>{qmc.string()},
                                                 {"--chip", "qmc5883l", plain.string()},
                                                 {"--units", "uT", plain.string()}}) {
      const RunResult kept = run(args);
      ASSERT_EQ(kept.exit_status, 0) << kept.err;
      const json result = json::parse(kept.out);
      EXPECT_EQ(result.at("samples").at("overflow"), 0);
      EXPECT_EQ(result.at("samples").at("total"), 350);
      EXPECT_EQ(kept.err.find("overflow"), std::string::npos) << kept.err;
    }
    // --chip is the operator's word for the chip: one the file contradicts is an error.
    const RunResult contradicted = run({"--chip", "hmc5883l", qmc.string()});
    EXPECT_EQ(contradicted.exit_status, 2);
    EXPECT_NE(contradicted.err.find("names the chip qmc5883l, --chip hmc5883l"), std::string::npos)
        << contradicted.err;
  }
}

// magcal verify leaves the markers out as magcal fit does, by the same rule and with the same
// warning: a file with them verifies as the file without them, and counts them. A QMC5883L's
// -4096 (its file's line or --chip) and a field unit's are readings, verified.
TEST_F(FitCommand, VerifyLeavesOutOverflowMarkersAsFitDoes) {
  const RunResult fit = run({"--no-outlier-rejection", kBazhin});
  ASSERT_EQ(fit.exit_status, 0) << fit.err;
  const std::string calibration = write_file("result.json", fit.out).string();
  for (const std::string fmt : {"%X %Y %Z", "X: %X  Y: %Y  Z: %Z  uT"}) {
    SCOPED_TRACE(fmt);
    const fs::path plain_capture = write_file("clean.txt", labelled_capture(fmt));
    const RunResult clean =
        run_tool("verify", {"--calibration", calibration, plain_capture.string()});
    ASSERT_EQ(clean.exit_status, 0) << clean.err;
    const json expected = json::parse(clean.out);
    EXPECT_EQ(expected.at("samples").at("overflow"), 0);
    for (const std::string first : {"", "# chip: hmc5883l\n"}) {
      const fs::path path = write_file("overflow.txt", with_overflow_lines(first, fmt));
      for (const std::vector<std::string>& options :
           {std::vector<std::string>{}, {"--units", "counts"}, {"--chip", "hmc5883l"}}) {
        std::vector<std::string> args = {"--calibration", calibration, path.string()};
        args.insert(args.begin(), options.begin(), options.end());
        const RunResult verified = run_tool("verify", args);
        ASSERT_EQ(verified.exit_status, 0) << verified.err;
        const json v = json::parse(verified.out);
        EXPECT_EQ(v.at("verification"), expected.at("verification"));
        EXPECT_EQ(v.at("residuals"), expected.at("residuals"));
        EXPECT_EQ(v.at("samples").at("overflow"), 3);
        EXPECT_EQ(v.at("samples").at("total"), 347);
        EXPECT_NE(verified.err.find("magcal verify: " + path.string() +
                                    ": warning: 3 samples with an axis at the hmc5883l's overflow"),
                  std::string::npos)
            << verified.err;
      }
    }
    const fs::path qmc = write_file("qmc.txt", with_overflow_lines("# chip: qmc5883l\n", fmt));
    const fs::path plain = write_file("plain.txt", with_overflow_lines("", fmt));
    for (const std::vector<std::string>& args : {std::vector<std::string>{qmc.string()},
                                                 {"--chip", "qmc5883l", plain.string()},
                                                 {"--units", "uT", plain.string()}}) {
      std::vector<std::string> all = {"--calibration", calibration};
      all.insert(all.end(), args.begin(), args.end());
      // Three readings at -4096 sit far off the unit sphere: kept, they fail verify's default
      // limits (exit 4), which says they were verified as readings.
      const RunResult kept = run_tool("verify", all);
      ASSERT_EQ(kept.exit_status, 4) << kept.err;
      const json v = json::parse(kept.out);
      EXPECT_EQ(v.at("samples").at("overflow"), 0);
      EXPECT_EQ(v.at("samples").at("total"), 350);
      EXPECT_NE(v.at("verification"), expected.at("verification"));
      EXPECT_EQ(kept.err.find("overflow"), std::string::npos) << kept.err;
      EXPECT_NE(kept.err.find("not verified"), std::string::npos) << kept.err;
      EXPECT_NE(kept.err.find("not verified"), std::string::npos) << kept.err;
    }
    const RunResult contradicted =
        run_tool("verify", {"--calibration", calibration, "--chip", "hmc5883l", qmc.string()});
    EXPECT_EQ(contradicted.exit_status, 2);
    EXPECT_NE(contradicted.err.find("names the chip qmc5883l, --chip hmc5883l"), std::string::npos)
        << contradicted.err;
  }
}

// The lines of stderr that are the reader's warnings about `path`, without the program's name.
std::vector<std::string> warnings_about(const std::string& err, const std::string& path) {
  std::vector<std::string> warnings;
  std::istringstream lines(err);
  const std::string about = ": " + path + ": warning: ";
  for (std::string line; std::getline(lines, line);) {
    const std::size_t at = line.find(about);
    if (at != std::string::npos) warnings.push_back(line.substr(at + 2));
  }
  return warnings;
}

// What magcal verify is told of a file is what magcal fit is told, by the same reader: the same
// warnings on stderr (a torn first line kept, a header after metadata lines narrower than the
// data and naming no magnetometer's axes, overflow markers left out), the same "no samples"
// reason, and the same counts of what was left out in "samples"; a .gz file is read as gzip by
// both.
TEST_F(FitCommand, VerifyTellsOfTheFileWhatFitTells) {
  const RunResult fit = run({"--no-outlier-rejection", kBazhin});
  ASSERT_EQ(fit.exit_status, 0) << fit.err;
  const std::string calibration = write_file("result.json", fit.out).string();
  std::string narrow_header = "Fs,50.00\nInit,60\na,b,c\n";
  std::istringstream xyz(slurp(kBazhin));
  for (std::string x, y, z; xyz >> x >> y >> z;) narrow_header += x + "," + y + "," + z + ",7\n";
  narrow_header += "1,abc,3,7\n";  // skipped with --skip-bad
  const fs::path gz = dir_ / "overflow.txt.gz";
  magcal::testing::write_gzip(gz, with_overflow_lines("", "%X %Y %Z"));
  const struct {
    fs::path path;
    std::size_t warnings, skipped_lines, overflow;
  } cases[] = {
      {write_file("torn.txt", "ag: 1, 2, 3\n" + labelled_capture("Mag: %X, %Y, %Z")), 1, 0, 0},
      {write_file("narrow.csv", narrow_header), 2, 1, 0},
      {gz, 1, 0, 3},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.path.string());
    const RunResult f = run({"--skip-bad", "--no-outlier-rejection", c.path.string()});
    ASSERT_EQ(f.exit_status, 0) << f.err;
    const RunResult v =
        run_tool("verify", {"--skip-bad", "--calibration", calibration, c.path.string()});
    ASSERT_EQ(v.exit_status, 0) << v.err;
    const std::vector<std::string> warned = warnings_about(f.err, c.path.string());
    EXPECT_EQ(warned.size(), c.warnings) << f.err;
    EXPECT_EQ(warnings_about(v.err, c.path.string()), warned) << v.err;
    const json fitted = json::parse(f.out).at("samples");
    const json verified = json::parse(v.out).at("samples");
    EXPECT_EQ(fitted.at("skipped_lines"), c.skipped_lines);
    EXPECT_EQ(fitted.at("overflow"), c.overflow);
    for (const char* count : {"total", "skipped_lines", "overflow"})
      EXPECT_EQ(verified.at(count), fitted.at(count)) << count;
  }
  const fs::path details = write_file("details.txt", "Sensor: HMC5883\nResolution: 0.20 uT\n");
  const RunResult f = run({details.string()});
  const RunResult v = run_tool("verify", {"--calibration", calibration, details.string()});
  EXPECT_EQ(f.exit_status, 2);
  EXPECT_EQ(v.exit_status, 2);
  const std::string why = ": no samples (2 lines read past as metadata or tagged records";
  EXPECT_NE(f.err.find("magcal fit: " + details.string() + why), std::string::npos) << f.err;
  EXPECT_NE(v.err.find("magcal verify: " + details.string() + why), std::string::npos) << v.err;
}

// A capture of the bridge given as text: the hint names the pipe into the command that was run,
// for a file and for stdin alike.
TEST_F(FitCommand, ABinaryCapturesHintNamesThePipeIntoTheCommandRun) {
  const RunResult fit = run({kBazhin});
  ASSERT_EQ(fit.exit_status, 0) << fit.err;
  const std::string calibration = write_file("result.json", fit.out).string();
  std::string capture = "1 2 3\n\xa5\x5a";
  capture += '\0';
  capture += "\x01 \x34\x01\n";
  const fs::path path = write_file("capture.bin", capture);
  const std::string hint = "this looks like a binary capture of the bridge, which `magcal decode";
  const struct {
    std::string tool;
    std::vector<std::string> options;
    std::string pipe;
  } commands[] = {
      {"fit", {}, " FILE | magcal fit -` reads"},
      {"verify",
       {"--calibration", calibration},
       " FILE | magcal verify --calibration RESULT.json -` reads"},
  };
  for (const auto& c : commands) {
    for (const std::string& input : std::vector<std::string>{path.string(), "-"}) {
      SCOPED_TRACE(c.tool + " " + input);
      std::vector<std::string> args = c.options;
      args.push_back(input);
      const RunResult r = run_tool(c.tool, args, path);
      EXPECT_EQ(r.exit_status, 2);
      EXPECT_NE(
          r.err.find("magcal " + c.tool + ": " + (input == "-" ? "stdin" : input) + ": line 2: "),
          std::string::npos)
          << r.err;
      EXPECT_NE(r.err.find(hint + c.pipe), std::string::npos) << r.err;
    }
  }
}

// A logger's 9-column CSV (ax..gz, mx, my, mz) is no ascii stream: magcal decode names its first
// bad line and why, and, its lines holding more than three numbers, the command that reads it;
// the counters stay the last line of stderr. `magcal fit --columns` does read it.
TEST_F(FitCommand, DecodeOfANineColumnCsvSaysWhyItsLinesAreBadAndWhatReadsThem) {
  std::string csv = "ax,ay,az,gx,gy,gz,mx,my,mz\n";
  for (int i = 0; i < 40; ++i) {
    const double t = 0.3 * i;
    csv += "0.01,-0.02,9.81,0.1,0.2,-0.1," + std::to_string(std::lround(300 * std::cos(t))) + "," +
           std::to_string(std::lround(300 * std::sin(t))) + "," + std::to_string(i - 20) + "\n";
  }
  const fs::path path = write_file("imu9.csv", csv);
  const RunResult decoded = run_tool("decode", {path.string()});
  EXPECT_EQ(decoded.exit_status, 1);
  EXPECT_NE(decoded.err.find("magcal decode: " + path.string() +
                             ": 41 bad lines, the first is line 1: no number on it"),
            std::string::npos)
      << decoded.err;
  EXPECT_NE(decoded.err.find(path.string() +
                             ": line 2: 9 numbers, where a line holds 3 (x, y, z): `magcal fit "
                             "--columns a,b,c` reads files of more columns"),
            std::string::npos)
      << decoded.err;
  const std::string last = decoded.err.substr(decoded.err.rfind('\n', decoded.err.size() - 2) + 1);
  EXPECT_EQ(json::parse(last).at("bad_lines"), 41) << decoded.err;
  EXPECT_EQ(run({"--columns", "mx,my,mz", path.string()}).exit_status, 0);
  // A stream without bad lines says nothing more than its counters.
  const RunResult clean = run_tool("decode", {write_file("ok.txt", "1 2 3\n").string()});
  EXPECT_EQ(clean.err.find("bad line"), std::string::npos) << clean.err;
}

// The acc_mag capture with its header's names written with blanks fits the magnetometer.
TEST_F(FitCommand, AHeaderWithBlanksInItsNamesFitsTheMagnetometer) {
  std::string text = slurp(kCkExplorer);
  const std::size_t header_end = text.find('\n');
  ASSERT_NE(header_end, std::string::npos);
  const RunResult plain = run({kCkExplorer});
  text = "Acc X,Acc Y,Acc Z,Mag X,Mag Y,Mag Z" + text.substr(header_end);
  const RunResult r = run({write_file("blanks.csv", text).string()});
  EXPECT_EQ(r.exit_status, plain.exit_status) << r.err;
  EXPECT_EQ(r.err.find("warning"), std::string::npos) << r.err;
  EXPECT_EQ(r.out, plain.out);
}

TEST_F(FitCommand, ACorruptGzipFileIsAnInputError) {
  const fs::path path = write_file("broken.csv.gz", std::string("\x1f\x8b\x08\x00garbage", 12));
  const RunResult r = run({path.string()});
  EXPECT_EQ(r.exit_status, 2);
  EXPECT_NE(r.err.find("broken.csv.gz"), std::string::npos) << r.err;
}

// A download or copy cut off half way: an input error, not a fit of the first half.
TEST_F(FitCommand, ACutShortGzipFileIsAnInputError) {
  const fs::path whole = dir_ / "whole.txt.gz";
  magcal::testing::write_gzip(whole, slurp(kBazhin));
  ASSERT_EQ(run({whole.string()}).exit_status, 0);
  const fs::path cut = dir_ / "cut.txt.gz";
  fs::copy_file(whole, cut);
  fs::resize_file(cut, fs::file_size(whole) / 2);
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{cut.string()}, {"--low-memory", cut.string()}}) {
    const RunResult r = run(args);
    EXPECT_EQ(r.exit_status, 2) << r.out;
    EXPECT_NE(r.err.find("cut.txt.gz"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("cut short"), std::string::npos) << r.err;
    EXPECT_TRUE(r.out.empty()) << r.out;
  }
  // Damaged in the middle: zlib's own finding, without its "<fd:N>: " name for the stream.
  const fs::path damaged = dir_ / "damaged.txt.gz";
  std::string bytes = slurp(whole);
  for (std::size_t i = bytes.size() / 3; i < bytes.size() / 3 + 16; ++i) bytes[i] ^= '\x5a';
  std::ofstream(damaged, std::ios::binary) << bytes;
  const RunResult r = run({damaged.string()});
  EXPECT_EQ(r.exit_status, 2) << r.out;
  EXPECT_NE(r.err.find(damaged.string() + ": not valid gzip data: "), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("<fd:"), std::string::npos) << r.err;
}

// --prior end to end: the full capture's result JSON is read back as the prior and the re-check
// of the same samples keeps its K shape. (Small caps of this capture against the same prior:
// fit_captures_test.)
TEST_F(FitCommand, APriorFromAResultJsonIsReadAndKeepsItsK) {
  const RunResult full = run({"--units", "gauss", kCkExplorer});
  ASSERT_EQ(full.exit_status, 0) << full.err;
  const fs::path prior = write_file("prior.json", full.out);
  const RunResult recheck = run({"--units", "gauss", "--prior", prior.string(), kCkExplorer});
  ASSERT_EQ(recheck.exit_status, 0) << recheck.err;
  const json f = json::parse(full.out);
  const json r = json::parse(recheck.out);
  for (std::size_t i = 0; i < 3; ++i) {
    // The same samples: the centre moves by a small share of the 0.31 G field at most.
    EXPECT_NEAR(r["calibration"]["b"][i].get<double>(), f["calibration"]["b"][i].get<double>(),
                0.003)
        << "axis " << i;
    EXPECT_GT(r["calibration"]["b_stddev"][i].get<double>(), 0);
  }
  EXPECT_NEAR(r["verification"]["radius"].get<double>(), 1.0, kUnitRadiusTolerance);
}

// The re-check's result has the prior's model (an export prints it), and the options a prior
// decides, --model and --form, are a usage error saying why, not dropped with exit 0. An
// explicit --model auto, the default, lets the prior decide and gives the same result.
TEST_F(FitCommand, APriorsResultHasItsModelAndRefusesTheOptionsItDecides) {
  for (const char* model : {"diagonal", "full"}) {
    const RunResult fitted = run({"--model", model, kBazhin});
    ASSERT_EQ(fitted.exit_status, 0) << fitted.err;
    const fs::path prior = write_file(std::string(model) + ".json", fitted.out);
    const RunResult recheck = run({"--prior", prior.string(), kBazhin});
    ASSERT_EQ(recheck.exit_status, 0) << recheck.err;
    EXPECT_EQ(json::parse(recheck.out)["calibration"]["model"], model);
    for (const std::vector<std::string>& automatic :
         {std::vector<std::string>{"--model", "auto"}, {"--model", "full", "--model=auto"}}) {
      std::vector<std::string> args = automatic;
      args.insert(args.end(), {"--prior", prior.string(), kBazhin});
      const RunResult spelled = run(args);
      ASSERT_EQ(spelled.exit_status, 0) << spelled.err;
      EXPECT_EQ(spelled.out, recheck.out);
    }
  }
  const std::string prior = (dir_ / "diagonal.json").string();
  for (const std::vector<std::string>& options : {std::vector<std::string>{"--model", "offset"},
                                                  {"--form", "upper"},
                                                  {"--model", "full"},
                                                  {"--model", "auto", "--model", "diagonal"},
                                                  {"--form", "upper", "--model", "offset"},
                                                  {"--form", "symmetric", "--model", "auto"}}) {
    std::vector<std::string> args = options;
    args.insert(args.end(), {"--prior", prior, kBazhin});
    const RunResult r = run(args);
    EXPECT_EQ(r.exit_status, 2) << r.err;
    EXPECT_NE(r.err.find(options[0] + " does not apply with --prior: the prior's K is kept"),
              std::string::npos)
        << r.err;
    EXPECT_TRUE(r.out.empty()) << r.out;
  }
}

// `count` samples (counts, sigma 1) of a unit whose ellipsoid has semi-axes 300, 300 * stretch_y
// and 280 about (40, -25, 10), its directions uniform over the sphere or, with cap_deg, over a
// cap of that half angle about (1, 1, 0.3).
std::string synthetic_capture(double stretch_y, std::optional<double> cap_deg, unsigned seed,
                              int count = 4000) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  const Eigen::Vector3d axis = Eigen::Vector3d(1, 1, 0.3).normalized();
  const Eigen::Vector3d semi_axes(300, 300 * stretch_y, 280);
  const Eigen::Vector3d centre(40, -25, 10);
  std::string out;
  for (int n = 0; n < count;) {
    const Eigen::Vector3d d = Eigen::Vector3d(normal(rng), normal(rng), normal(rng)).normalized();
    if (cap_deg && d.dot(axis) < std::cos(*cap_deg * std::numbers::pi / 180)) continue;
    const Eigen::Vector3d m =
        centre + semi_axes.cwiseProduct(d) + Eigen::Vector3d(normal(rng), normal(rng), normal(rng));
    char line[96];
    std::snprintf(line, sizeof line, "%.3f %.3f %.3f\n", m.x(), m.y(), m.z());
    out += line;
    ++n;
  }
  return out;
}

// A prior whose soft iron changed (30 % along y, which a 30 deg cap shows) says what to do from the
// re-check's samples, in the message and in quality.prior_remedy: a full sphere is fitted again
// without the prior, a 30 deg cap asks for a full rotation.
TEST_F(FitCommand, APriorThatNoLongerFitsSaysWhetherTheseSamplesNeedAFullRotation) {
  const RunResult fitted = run({write_file("before.txt", synthetic_capture(1, {}, 1)).string()});
  ASSERT_EQ(fitted.exit_status, 0) << fitted.err;
  const std::string prior = write_file("prior.json", fitted.out).string();
  struct Case {
    const char* name;
    std::optional<double> cap_deg;
    const char* remedy;
    const char* says;
    const char* not_said;
  };
  for (const Case& c : {Case{"sphere", std::nullopt, "fit_without_prior",
                             "fit them again without the prior", "full rotation"},
                        Case{"cap", 30.0, "full_rotation", "calibrate again from a full rotation",
                             "without the prior"}}) {
    SCOPED_TRACE(c.name);
    const fs::path samples =
        write_file(std::string(c.name) + ".txt", synthetic_capture(1.3, c.cap_deg, 2));
    const RunResult r = run({"--prior", prior, samples.string()});
    ASSERT_EQ(r.exit_status, 0) << r.err;
    const json quality = json::parse(r.out).at("quality");
    EXPECT_EQ(quality.at("verdict"), "poor");
    EXPECT_EQ(quality.value("prior_remedy", ""), c.remedy) << quality.dump(2);
    std::string message;
    for (const json& issue : quality.at("issues"))
      if (issue.at("code") == "PRIOR_MISMATCH") message = issue.at("message");
    EXPECT_NE(message.find(c.says), std::string::npos) << message;
    EXPECT_EQ(message.find(c.not_said), std::string::npos) << message;
  }
}

// The ck-explorer capture (gauss) with its magnetometer columns m written as factor * m + shift:
// the same rotation in another unit (factor 1000: mG, 100: uT), or with its hard iron moved by
// `shift` gauss (the same unit after a magnet came near it, or another unit of the same kind).
std::string mapped_ck_explorer(double factor,
                               const Eigen::Vector3d& shift = Eigen::Vector3d::Zero()) {
  std::istringstream in(slurp(kCkExplorer));
  std::string line;
  std::getline(in, line);
  std::string out = line + "\n";
  while (std::getline(in, line)) {
    std::vector<double> v;
    std::istringstream fields(line);
    for (std::string field; std::getline(fields, field, ',');) v.push_back(std::stod(field));
    char text[160];
    std::snprintf(text, sizeof text, "%.6g,%.6g,%.6g,%.6f,%.6f,%.6f\n", v.at(0), v.at(1), v.at(2),
                  factor * v.at(3) + shift.x(), factor * v.at(4) + shift.y(),
                  factor * v.at(5) + shift.z());
    out += text;
  }
  return out;
}

// A calibration made in gauss applied to the same rotation in uT puts the calibrated samples
// on a sphere of ~100, not 1: no verification, but a unit mismatch, said so with its own exit
// status. Told the samples' unit, verify converts them and the rotation verifies.
TEST_F(FitCommand, VerifyOfSamplesInAnotherUnitFailsNamingTheUnitsUnlessTold) {
  const fs::path result = ck_explorer_result("gauss");
  ASSERT_FALSE(result.empty());
  const fs::path in_ut = write_file("in-ut.csv", mapped_ck_explorer(100));

  const RunResult same = run_tool("verify", {"--calibration", result.string(), kCkExplorer});
  ASSERT_EQ(same.exit_status, 0) << same.err;
  EXPECT_FALSE(json::parse(same.out).contains("field_mismatch"));

  const RunResult mismatch = run_tool("verify", {"--calibration", result.string(), in_ut.string()});
  EXPECT_EQ(mismatch.exit_status, 4) << mismatch.err;
  EXPECT_NE(mismatch.err.find("another unit"), std::string::npos) << mismatch.err;
  EXPECT_NE(mismatch.err.find("gauss"), std::string::npos) << mismatch.err;
  const json m = json::parse(mismatch.out);
  // 100 uT per gauss, and more: the offset b, in gauss, is off by the same factor.
  EXPECT_GT(m.at("field_mismatch").at("ratio").get<double>(), 100);

  for (const char* option : {"--units", "--input-units"}) {
    const RunResult told =
        run_tool("verify", {"--calibration", result.string(), option, "uT", in_ut.string()});
    ASSERT_EQ(told.exit_status, 0) << told.err;
    const json t = json::parse(told.out);
    EXPECT_FALSE(t.contains("field_mismatch"));
    EXPECT_NEAR(t.at("verification").at("radius").get<double>(), 1.0, kUnitRadiusTolerance);
    EXPECT_NEAR(t.at("verification").at("radius_std").get<double>(), kCkExplorerRadiusStd,
                kRadiusStdTolerance);
  }
}

// Without --accept a verification is still judged: calibrated samples whose sphere sits a whole
// field off the origin (the hard iron moved by the field's size) are not verified, exit 4, with
// the default limits' checks in the JSON and on stderr what is off and what to do. --accept
// replaces the defaults.
TEST_F(FitCommand, VerifyWithoutAcceptFailsACalibrationFarOffTheUnitSphere) {
  const fs::path result = ck_explorer_result("gauss");
  ASSERT_FALSE(result.empty());
  const RunResult same = run_tool("verify", {"--calibration", result.string(), kCkExplorer});
  ASSERT_EQ(same.exit_status, 0) << same.err;
  EXPECT_TRUE(json::parse(same.out).at("acceptance").at("pass").get<bool>());

  const fs::path moved = write_file("moved.csv", mapped_ck_explorer(1, {0.3, 0, 0}));
  const RunResult off = run_tool("verify", {"--calibration", result.string(), moved.string()});
  EXPECT_EQ(off.exit_status, 4) << off.err;
  const json o = json::parse(off.out);
  EXPECT_FALSE(o.contains("field_mismatch"));
  EXPECT_FALSE(o.at("acceptance").at("pass").get<bool>());
  bool residual_failed = false;
  for (const json& check : o.at("acceptance").at("checks")) {
    if (check.at("name") != "residual_rms_max") continue;
    residual_failed = !check.at("pass").get<bool>();
    EXPECT_EQ(check.at("limit").get<double>(), 0.1);
    EXPECT_GT(check.at("value").get<double>(), 0.2);
  }
  EXPECT_TRUE(residual_failed) << off.out;
  EXPECT_NE(off.err.find("acceptance failed: residual_rms_max"), std::string::npos) << off.err;
  EXPECT_NE(off.err.find("not verified"), std::string::npos) << off.err;
  EXPECT_NE(off.err.find("calibrate again from a full rotation"), std::string::npos) << off.err;

  const RunResult loose = run_tool("verify", {"--calibration", result.string(), "--accept",
                                              "residual_rms_max=2", moved.string()});
  EXPECT_EQ(loose.exit_status, 0) << loose.err;
}

// The default limits measure the samples against the calibration's own sphere, so a right
// calibration verifies on a small turn too, where a sphere fitted to the samples drifts: the
// capture's samples within 25 degrees of one direction.
TEST_F(FitCommand, VerifyWithoutAcceptPassesARightCalibrationOnASmallTurn) {
  const fs::path result = ck_explorer_result("gauss");
  ASSERT_FALSE(result.empty());
  const json c = json::parse(slurp(result)).at("calibration");
  Eigen::Matrix3d K;
  for (std::size_t i = 0; i < 3; ++i)
    for (std::size_t j = 0; j < 3; ++j)
      K(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) =
          c.at("K").at(i).at(j).get<double>();
  const Eigen::Vector3d b(c.at("b").at(0).get<double>(), c.at("b").at(1).get<double>(),
                          c.at("b").at(2).get<double>());
  std::istringstream in(slurp(kCkExplorer));
  std::string line;
  std::getline(in, line);
  std::string cap = line + "\n";
  std::optional<Eigen::Vector3d> axis;
  int kept = 0;
  while (std::getline(in, line)) {
    std::vector<double> v;
    std::istringstream fields(line);
    for (std::string field; std::getline(fields, field, ',');) v.push_back(std::stod(field));
    const Eigen::Vector3d direction =
        (K * (Eigen::Vector3d(v.at(3), v.at(4), v.at(5)) - b)).normalized();
    if (!axis) axis = direction;
    if (direction.dot(*axis) < std::cos(25 * std::numbers::pi / 180)) continue;
    cap += line + "\n";
    ++kept;
  }
  ASSERT_GE(kept, 30);
  const fs::path small = write_file("small-turn.csv", cap);
  const RunResult v = run_tool("verify", {"--calibration", result.string(), small.string()});
  EXPECT_EQ(v.exit_status, 0) << v.err << v.out;
  const json checks = json::parse(v.out).at("acceptance").at("checks");
  bool residual_checked = false;
  for (const json& check : checks) {
    EXPECT_NE(check.at("name"), "center_max") << checks.dump();
    if (check.at("name") == "residual_rms_max") residual_checked = check.at("pass").get<bool>();
  }
  EXPECT_TRUE(residual_checked) << checks.dump();
}

// Samples whose unit was given are converted: a field mismatch then is no unit to give, and the
// message says so (uT samples said to be mG land near 0 in gauss).
TEST_F(FitCommand, VerifyOfConvertedSamplesThatMismatchDoesNotAskForTheirUnit) {
  const fs::path result = ck_explorer_result("gauss");
  ASSERT_FALSE(result.empty());
  const fs::path in_ut = write_file("in-ut.csv", mapped_ck_explorer(100));
  const RunResult r =
      run_tool("verify", {"--calibration", result.string(), "--units", "mG", in_ut.string()});
  EXPECT_EQ(r.exit_status, 4) << r.err;
  EXPECT_EQ(r.err.find("--units"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("most likely in another unit"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("the samples are in mG, converted to the calibration's gauss"),
            std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("check that the calibration is this unit's"), std::string::npos) << r.err;
}

// A prior in gauss and samples in uT: told their unit, the samples are converted to the prior's
// (as verify converts them) and re-checked; not told, the factor of 100 is said to be a unit,
// not a changed soft iron.
TEST_F(FitCommand, APriorInAnotherUnitConvertsTheSamplesOrSaysToGiveTheirUnit) {
  const RunResult full = run({"--units", "gauss", kCkExplorer});
  ASSERT_EQ(full.exit_status, 0) << full.err;
  const fs::path prior = write_file("prior.json", full.out);
  const fs::path in_ut = write_file("in-ut.csv", mapped_ck_explorer(100));
  const RunResult told = run({"--prior", prior.string(), "--units", "uT", in_ut.string()});
  ASSERT_EQ(told.exit_status, 0) << told.err;
  const json t = json::parse(told.out);
  EXPECT_EQ(t.at("units"), "gauss");
  EXPECT_TRUE(t.at("quality").at("issues").empty()) << told.out;
  const json f = json::parse(full.out);
  for (std::size_t i = 0; i < 3; ++i)
    EXPECT_NEAR(t["calibration"]["b"][i].get<double>(), f["calibration"]["b"][i].get<double>(),
                0.003);

  const RunResult untold = run({"--prior", prior.string(), in_ut.string()});
  ASSERT_EQ(untold.exit_status, 0) << untold.err;
  const json u = json::parse(untold.out);
  EXPECT_EQ(u.at("quality").at("verdict"), "poor");
  ASSERT_EQ(u.at("quality").at("issues").size(), 1U) << untold.out;
  const std::string message = u["quality"]["issues"][0].at("message").get<std::string>();
  EXPECT_EQ(u["quality"]["issues"][0].at("code"), "PRIOR_MISMATCH");
  EXPECT_NE(message.find("most likely in another unit than the prior"), std::string::npos)
      << message;
  EXPECT_NE(message.find("--units"), std::string::npos) << message;
  EXPECT_EQ(message.find("soft iron"), std::string::npos) << message;
  EXPECT_EQ(u["quality"].value("prior_remedy", ""), "give_units");
  EXPECT_FALSE(t["quality"].contains("prior_remedy")) << told.out;
}

// A finite sample that the conversion would make infinite (1e308 gauss in mG) is named as such,
// not handed on for the verification to call "not a finite number".
TEST_F(FitCommand, VerifyRefusesASampleItsConversionWouldMakeInfinite) {
  const fs::path result = ck_explorer_result("mG");
  ASSERT_FALSE(result.empty());
  const fs::path huge = write_file("huge.csv", mapped_ck_explorer(1) + "0,0,0,1e308,0,0\n");
  const RunResult r =
      run_tool("verify", {"--calibration", result.string(), "--units", "gauss", huge.string()});
  EXPECT_EQ(r.exit_status, 2) << r.err;
  EXPECT_NE(r.err.find("too large to convert from gauss to mG"), std::string::npos) << r.err;
}

// Counts have no fixed size in gauss: a unit verify cannot convert is an input error, and two
// units that disagree are a usage error, as for `magcal fit`.
TEST_F(FitCommand, VerifyRefusesUnitsItCannotConvertOrThatDisagree) {
  const fs::path result = ck_explorer_result("gauss");
  ASSERT_FALSE(result.empty());
  const RunResult counts =
      run_tool("verify", {"--calibration", result.string(), "--units", "counts", kCkExplorer});
  EXPECT_EQ(counts.exit_status, 2);
  EXPECT_NE(counts.err.find("counts"), std::string::npos) << counts.err;
  const RunResult both = run_tool("verify", {"--calibration", result.string(), "--units", "uT",
                                             "--input-units", "mG", kCkExplorer});
  EXPECT_EQ(both.exit_status, 2);
  EXPECT_NE(both.err.find("contradicts"), std::string::npos) << both.err;
}

// Lines as a user meets them on the terminal: a stray wider line, decimal commas, a line with
// a NUL and an ESC in it. Each is an input error naming its line, and the message shows the
// control bytes escaped, whole.
TEST_F(FitCommand, SuspectLinesAreNamedAndQuotedWithTheirControlBytesEscaped) {
  std::string rows;
  for (int i = 0; i < 20; ++i) rows += std::to_string(i) + " " + std::to_string(i % 7) + " 3\n";
  const fs::path wide = write_file("wide.txt", rows + "1 2 3 4 5 6\n" + rows);
  const RunResult w = run({wide.string()});
  EXPECT_EQ(w.exit_status, 2);
  EXPECT_NE(w.err.find("line 21: 6 fields where the data lines have 3"), std::string::npos)
      << w.err;

  const fs::path commas = write_file("commas.txt", "1,5 2,5 3,5\n4,5 5,5 6,5\n");
  const RunResult c = run({commas.string()});
  EXPECT_EQ(c.exit_status, 2);
  EXPECT_NE(c.err.find("line 1: '1,5 2,5 3,5' is written with decimal commas"), std::string::npos)
      << c.err;

  std::string control = rows + "1 a";
  control += '\0';
  control += "b\x1b[31m 3\n";
  const fs::path bytes = write_file("control.txt", control);
  const RunResult b = run({bytes.string()});
  EXPECT_EQ(b.exit_status, 2);
  EXPECT_NE(b.err.find("line 21: field 2 'a\\x00b\\x1b[31m' is not a number"), std::string::npos)
      << b.err;
  EXPECT_EQ(b.err.find('\x1b'), std::string::npos);
}

TEST_F(FitCommand, ABrokenPriorFileIsAnInputError) {
  const fs::path prior = write_file("prior.json", "{\"calibration\": {\"K\": [1, 2]}}");
  const RunResult r = run({"--prior", prior.string(), kBazhin});
  EXPECT_EQ(r.exit_status, 2);
  EXPECT_NE(r.err.find("--prior"), std::string::npos) << r.err;
  const RunResult missing = run({"--prior", (dir_ / "none.json").string(), kBazhin});
  EXPECT_EQ(missing.exit_status, 2);
  EXPECT_NE(missing.err.find("none.json"), std::string::npos) << missing.err;
}

// A prior that does not parse, garbage or a result cut short, is said to be not JSON, as
// verify says of such a --calibration, not a JSON without a 'calibration' object.
TEST_F(FitCommand, APriorThatIsNotJsonIsSaidToBeNotJsonAsVerifySays) {
  const RunResult fit = run({kBazhin});
  ASSERT_EQ(fit.exit_status, 0) << fit.err;
  const fs::path garbage = write_file("garbage.json", "garbage");
  const fs::path cut = write_file("cut.json", fit.out.substr(0, fit.out.size() / 2));
  for (const fs::path& prior : {garbage, cut}) {
    SCOPED_TRACE(prior.string());
    const RunResult r = run({"--prior", prior.string(), kBazhin});
    EXPECT_EQ(r.exit_status, 2);
    EXPECT_EQ(r.err, "magcal fit: --prior " + prior.string() + ": not JSON\n");
    const RunResult v = run_tool("verify", {"--calibration", prior.string(), kBazhin});
    EXPECT_EQ(v.exit_status, 2);
    EXPECT_EQ(v.err, "magcal verify: " + prior.string() + ": not JSON\n");
  }
}

// The side files of fit and verify (a prior, a stored result, acceptance limits) are small
// regular files: a directory or a device is named as such (it used to read as empty, and
// /dev/zero until memory ran out), and a file beyond the bound is refused unread.
TEST_F(FitCommand, SideFilesThatAreNotSmallRegularFilesAreRefusedInOneLine) {
  const fs::path huge = write_file("huge.json", "");
  fs::resize_file(huge, (std::size_t{16} << 20) + 1);  // sparse, one byte past the bound
  struct Case {
    const char* tool;
    const char* option;
  };
  const Case cases[] = {{"fit", "--prior"}, {"fit", "--accept"}, {"verify", "--calibration"}};
  const std::pair<fs::path, const char*> files[] = {
      {dir_, "not a regular file"}, {"/dev/null", "not a regular file"}, {huge, "larger than"}};
  for (const Case& c : cases) {
    for (const auto& [file, why] : files) {
      SCOPED_TRACE(std::string(c.tool) + " " + c.option + " " + file.string());
      const RunResult r = run_tool(c.tool, {c.option, file.string(), kBazhin});
      EXPECT_EQ(r.exit_status, 2) << r.err;
      EXPECT_NE(r.err.find(file.string() + ": " + why), std::string::npos) << r.err;
      EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
      EXPECT_EQ(r.out, "");
    }
  }
}

TEST_F(FitCommand, StdinGivesTheSameResultAsTheFile) {
  const RunResult from_file = run({kBazhin});
  const RunResult from_stdin = run({"-"}, kBazhin);
  ASSERT_EQ(from_stdin.exit_status, 0) << from_stdin.err;
  EXPECT_EQ(from_stdin.out, from_file.out);
}

// Through a pipe, read(2) returns what the writer has written so far: the reader's buffer fills
// over many reads. fit and verify read stdin the same way and give the file's results.
TEST_F(FitCommand, StdinThroughAPipeInSmallWritesGivesTheFilesResults) {
  const std::string text = slurp(kBazhin);
  const RunResult fit_file = run({kBazhin});
  ASSERT_EQ(fit_file.exit_status, 0) << fit_file.err;
  const fs::path result = write_file("result.json", fit_file.out);
  const RunResult verify_file = run_tool("verify", {"--calibration", result.string(), kBazhin});
  ASSERT_EQ(verify_file.exit_status, 0) << verify_file.err;

  const fs::path fifo = dir_ / "stdin.fifo";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0) << std::strerror(errno);
  // Opening a FIFO to write waits for its reader (the tool's shell), so the writes overlap the
  // tool's reads; 97 bytes at a time end mid-line.
  const auto write_in_pieces = [&] {
    const int fd = ::open(fifo.c_str(), O_WRONLY | O_CLOEXEC);
    if (fd < 0) return;
    for (std::size_t at = 0; at < text.size(); at += 97) {
      const std::size_t piece = std::min<std::size_t>(97, text.size() - at);
      if (::write(fd, text.data() + at, piece) != static_cast<ssize_t>(piece)) break;
    }
    ::close(fd);
  };
  {
    std::thread writer(write_in_pieces);
    const RunResult fit_pipe = run({"-"}, fifo);
    writer.join();
    EXPECT_EQ(fit_pipe.exit_status, 0) << fit_pipe.err;
    EXPECT_EQ(fit_pipe.out, fit_file.out);
  }
  {
    std::thread writer(write_in_pieces);
    const RunResult verify_pipe = run_tool("verify", {"--calibration", result.string(), "-"}, fifo);
    writer.join();
    EXPECT_EQ(verify_pipe.exit_status, 0) << verify_pipe.err;
    EXPECT_EQ(verify_pipe.out, verify_file.out);
  }
}

// A directory as stdin opens but cannot be read (EISDIR): an input error, not an empty input
// (verify once took the failed read for the end of the samples and refused too few of them).
TEST_F(FitCommand, AStdinThatCannotBeReadIsAReadErrorForFitAndVerify) {
  const RunResult fit_file = run({kBazhin});
  ASSERT_EQ(fit_file.exit_status, 0) << fit_file.err;
  const fs::path result = write_file("result.json", fit_file.out);
  const RunResult fit = run({"-"}, dir_);
  EXPECT_EQ(fit.exit_status, 2) << fit.err;
  EXPECT_EQ(fit.err, "magcal fit: stdin: read error: Is a directory\n");
  const RunResult verify = run_tool("verify", {"--calibration", result.string(), "-"}, dir_);
  EXPECT_EQ(verify.exit_status, 2) << verify.err;
  EXPECT_EQ(verify.err, "magcal verify: stdin: read error: Is a directory\n");
  EXPECT_EQ(verify.out, "");
}

// gzip is told by its magic bytes: on stdin, and in a file of any name, it is read as the plain
// file is; gzip inside gzip is named, not read as a binary capture. UTF-16 text holds NULs: the
// advice for a binary capture of the bridge (decode it first) would lead nowhere, so it is
// named, with what to do.
TEST_F(FitCommand, GzipIsReadByItsMagicBytesAndUtf16TextIsNamedNotTakenForABridgeCapture) {
  const RunResult plain = run({kBazhin});
  ASSERT_EQ(plain.exit_status, 0) << plain.err;
  const fs::path gz = dir_ / "SAMPLES.TXT.GZ";
  magcal::testing::write_gzip(gz, slurp(kBazhin));
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{"-"}, {gz.string()}, {"--low-memory", gz.string()}}) {
    const RunResult r = run(args, gz);
    EXPECT_EQ(r.exit_status, 0) << r.err;
    EXPECT_EQ(r.out, plain.out);
  }
  const fs::path twice = dir_ / "samples.gz.gz";
  magcal::testing::write_gzip(twice, slurp(gz));
  const RunResult doubled = run({twice.string()});
  EXPECT_EQ(doubled.exit_status, 2) << doubled.err;
  EXPECT_NE(doubled.err.find("gzip-compressed twice"), std::string::npos) << doubled.err;
  EXPECT_NE(doubled.err.find("decompress it once first (gunzip)"), std::string::npos)
      << doubled.err;
  EXPECT_EQ(doubled.err.find("decode"), std::string::npos) << doubled.err;
  // --low-memory reads the file once per pass: stdin, gzip or not, is refused saying why.
  const RunResult low = run({"--low-memory", "-"}, gz);
  EXPECT_EQ(low.exit_status, 2);
  EXPECT_NE(low.err.find("stdin cannot be read again"), std::string::npos) << low.err;

  std::string utf16 = "\xFF\xFE";  // little-endian, as Windows' editors write it
  for (const char c : slurp(kBazhin)) utf16 += std::string{c, '\0'};
  const RunResult wide = run({write_file("wide.csv", utf16).string()});
  EXPECT_EQ(wide.exit_status, 2) << wide.err;
  EXPECT_NE(wide.err.find("line 1: the file is UTF-16 text"), std::string::npos) << wide.err;
  EXPECT_EQ(wide.err.find("decode"), std::string::npos) << wide.err;
}

// Line ends as old Mac tools write them (a bare CR) read as LF: the same result in memory and
// with --low-memory, and an error names the same line.
TEST_F(FitCommand, BareCrLineEndsFitAsLfDoesInMemoryAndWithLowMemory) {
  const RunResult plain = run({kBazhin});
  ASSERT_EQ(plain.exit_status, 0) << plain.err;
  std::string text = slurp(kBazhin);
  std::replace(text.begin(), text.end(), '\n', '\r');
  const fs::path cr = write_file("cr.txt", text);
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{cr.string()}, {"--low-memory", cr.string()}}) {
    const RunResult r = run(args);
    EXPECT_EQ(r.exit_status, 0) << r.err;
    EXPECT_EQ(r.out, plain.out);
  }
  const fs::path bad = write_file("bad_cr.txt", "1 2 3\r4 5 6\rx 8 9\r7 8 9\r");
  const RunResult r = run({bad.string()});
  EXPECT_EQ(r.exit_status, 2);
  EXPECT_NE(r.err.find("line 3: field 1 'x' is not a number (--skip-bad skips such lines)"),
            std::string::npos)
      << r.err;
}

// A capture stopped with Ctrl-C ends mid-line: that line is left out, warned of by number and
// counted in samples.skipped_lines, in memory and with --low-memory alike.
TEST_F(FitCommand, ATornLastLineIsLeftOutWithAWarningAndCounted) {
  std::string text = slurp(kBazhin);
  const RunResult whole = run({kBazhin});
  ASSERT_EQ(whole.exit_status, 0) << whole.err;
  const auto lines = static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n'));
  const fs::path torn = write_file("torn.txt", text + "-163 6");
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{torn.string()}, {"--low-memory", torn.string()}}) {
    const RunResult r = run(args);
    ASSERT_EQ(r.exit_status, 0) << r.err;
    EXPECT_EQ(r.err, "magcal fit: " + torn.string() + ": warning: line " +
                         std::to_string(lines + 1) +
                         ": left out: the last line has no line end and is cut short (too few "
                         "fields (2), a sample needs 3), as an interrupted capture leaves it\n");
    const json j = json::parse(r.out);
    EXPECT_EQ(j["samples"]["skipped_lines"], 1);
    EXPECT_EQ(j["calibration"], json::parse(whole.out)["calibration"]);
  }
  // Ended by a line end, the same line is a bad line as before, and the error says so.
  const fs::path ended = write_file("ended.txt", text + "-163 6\n");
  const RunResult r = run({ended.string()});
  EXPECT_EQ(r.exit_status, 2);
  EXPECT_NE(r.err.find("line " + std::to_string(lines + 1) +
                       ": too few fields (2), a sample needs 3 (--skip-bad skips such lines)"),
            std::string::npos)
      << r.err;
}

TEST_F(FitCommand, SameInputSameOutput) {
  const RunResult first = run({kBazhin});
  const RunResult second = run({kBazhin});
  ASSERT_EQ(first.exit_status, 0) << first.err;
  EXPECT_EQ(first.out, second.out);
}

TEST_F(FitCommand, OptionsReachTheFit) {
  const RunResult r = run({"--model", "full", "--form", "upper", "--field", "50", kBazhin});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j.at("calibration").at("model"), "full");
  EXPECT_EQ(j.at("calibration").at("form"), "upper");
  const json& K = j.at("calibration").at("K");
  EXPECT_EQ(K[1][0].get<double>(), 0.0);  // upper-triangular
  EXPECT_EQ(K[2][0].get<double>(), 0.0);
  EXPECT_EQ(K[2][1].get<double>(), 0.0);
  EXPECT_NEAR(j.at("verification").at("radius").get<double>(), 50.0, 50 * kUnitRadiusTolerance);

  const RunResult offset = run({"--model=offset", "--no-outlier-rejection", kBazhin});
  ASSERT_EQ(offset.exit_status, 0) << offset.err;
  const json jo = json::parse(offset.out);
  EXPECT_EQ(jo.at("calibration").at("model"), "offset");
  EXPECT_EQ(jo.at("samples").at("outliers"), 0);
}

// The sphere checks are fractions of the target field: the README's limits pass the same
// capture whether it is fitted to a unit sphere or to --field 50 (a station fitting to its
// local field in uT), with the same values.
TEST_F(FitCommand, SphereLimitsAreFractionsOfTheTargetField) {
  const std::string limits = "radius_std_max=0.05,center_max=0.05,radius_min=0.98,radius_max=1.02";
  const RunResult unit = run({"--accept", limits, kBazhin});
  const RunResult local = run({"--field", "50", "--accept", limits, kBazhin});
  ASSERT_EQ(unit.exit_status, 0) << unit.err;
  ASSERT_EQ(local.exit_status, 0) << local.err;
  const json a = json::parse(unit.out).at("acceptance");
  const json b = json::parse(local.out).at("acceptance");
  EXPECT_TRUE(b.at("pass").get<bool>()) << b.dump();
  ASSERT_EQ(a.at("checks").size(), 4u);
  ASSERT_EQ(b.at("checks").size(), 4u);
  for (std::size_t i = 0; i < 4; ++i) {
    const double value = a["checks"][i].at("value").get<double>();
    EXPECT_NEAR(b["checks"][i].at("value").get<double>(), value, 1e-6 * std::abs(value) + 1e-12)
        << a["checks"][i].at("name");
  }
}

TEST_F(FitCommand, EveryExportFormatIsPrinted) {
  const RunResult c = run({"--format", "c", kBazhin});
  ASSERT_EQ(c.exit_status, 0) << c.err;
  EXPECT_NE(c.out.find("const float mag_K[3][3]"), std::string::npos) << c.out;
  const RunResult ap =
      run({"--format", "ardupilot", "--units", "gauss", "--columns", "4,5,6", kCkExplorer});
  ASSERT_EQ(ap.exit_status, 0) << ap.err;
  EXPECT_NE(ap.out.find("COMPASS_OFS_X,"), std::string::npos) << ap.out;
  EXPECT_EQ(ap.out.find("WARNING"), std::string::npos) << ap.out;  // units are known
  const RunResult px4 = run({"--format", "px4", "--units", "gauss", "--columns", "4,5,6",
                             "--driver", "qmc5883l", "--external", "--orient", "2", kCkExplorer});
  ASSERT_EQ(px4.exit_status, 0) << px4.err;
  EXPECT_NE(px4.out.find("param set CAL_MAG0_XODIAG "), std::string::npos) << px4.out;
  EXPECT_NE(px4.out.find("param set CAL_MAG0_ROT 2\n"), std::string::npos) << px4.out;
  // Units unknown: an autopilot file would be wrong by an unknown factor, so none is printed.
  const RunResult refused = run({"--format", "px4", kBazhin});
  EXPECT_EQ(refused.exit_status, 1) << refused.err;
  EXPECT_TRUE(refused.out.empty()) << refused.out;
  EXPECT_NE(refused.err.find("UNITS_NOT_PHYSICAL"), std::string::npos) << refused.err;
  EXPECT_EQ(run({"--format", "px4", "--orient", "48", kBazhin}).exit_status, 2);
}

// Samples on a sphere of `radius` around `center` (a Fibonacci lattice, a little deterministic
// noise so the fit has some to estimate), one "x y z" line each after `header`.
std::string sphere_lines(const std::string& header, const Eigen::Vector3d& center, double radius) {
  std::string out = header;
  const double golden_angle = std::numbers::pi * (3.0 - std::sqrt(5.0));
  constexpr int kCount = 600;
  for (int i = 0; i < kCount; ++i) {
    const double z = 1.0 - 2.0 * (i + 0.5) / kCount;
    const double r = std::sqrt(1.0 - z * z);
    const Eigen::Vector3d u(r * std::cos(golden_angle * i), r * std::sin(golden_angle * i), z);
    const Eigen::Vector3d m = center + u * radius * (1 + 0.002 * std::sin(7.0 * i));
    char line[96];
    std::snprintf(line, sizeof line, "%.4f %.4f %.4f\n", m[0], m[1], m[2]);
    out += line;
  }
  return out;
}

// ArduPilot's pre-arm check takes the offset vector's length: 105 uT of hard iron on each axis
// is 1050 mG a COMPASS_OFS_ axis, below 1800, but 1818.7 mG long, and ArduPilot will not arm.
TEST_F(FitCommand, AnArduPilotOffsetTooLongForThePreArmCheckIsRefused) {
  const fs::path big = write_file(
      "big_uT.csv", sphere_lines("x_uT y_uT z_uT\n", Eigen::Vector3d(105, 105, 105), 48));
  const RunResult refused = run({"--format", "ardupilot", big.string()});
  EXPECT_EQ(refused.exit_status, 1) << refused.err;
  EXPECT_TRUE(refused.out.empty()) << refused.out;
  EXPECT_NE(
      refused.err.find("export refused (ARDUPILOT_LIMITS): the offset's length |OFS| = 1818."),
      std::string::npos)
      << refused.err;
  EXPECT_NE(refused.err.find("pre-arm check refuses to arm (\"Compass offsets too high\""),
            std::string::npos)
      << refused.err;
  // 103 uT on each axis is 1784 mG long: written (OFS_X = +1030 mG: ArduPilot adds -x).
  const fs::path fits = write_file(
      "fits_uT.csv", sphere_lines("x_uT y_uT z_uT\n", Eigen::Vector3d(103, 103, 103), 48));
  const RunResult written = run({"--format", "ardupilot", fits.string()});
  EXPECT_EQ(written.exit_status, 0) << written.err;
  EXPECT_NE(written.out.find("COMPASS_OFS_X,10"), std::string::npos) << written.out;
}

// HMC5883L counts fitted as uT: a field of 5230 mG, ten times Earth's, whose offsets break the
// limits too. Both exports say the field and ask about the units; the same counts fitted as
// counts are refused with `magcal fit`'s own option as the advice.
TEST_F(FitCommand, CountsTakenAsMicroteslaAreSaidAsAFieldFarFromEarths) {
  const fs::path counts =
      write_file("cnt_noh.txt", sphere_lines("", Eigen::Vector3d(-63, -470, -39), 523));
  for (const auto& [format, says] :
       {std::pair{"ardupilot", "(ARDUPILOT_LIMITS): the field radius 52"},
        std::pair{"px4", "(PX4_LIMITS): the field radius 5.2"}}) {
    const RunResult r = run({"--units", "uT", "--format", format, counts.string()});
    EXPECT_EQ(r.exit_status, 1) << r.err;
    EXPECT_NE(r.err.find(says), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(": are the samples' units right?\n"), std::string::npos) << r.err;
    EXPECT_EQ(r.err.find("COMPASS_OFS_"), std::string::npos) << r.err;
  }
  const RunResult as_counts = run({"--units", "counts", "--format", "ardupilot", counts.string()});
  EXPECT_EQ(as_counts.exit_status, 1) << as_counts.err;
  EXPECT_NE(as_counts.err.find("(UNITS_NOT_PHYSICAL): the result is in counts; ArduPilot needs a "
                               "field in mG: fit samples in uT, gauss or mG (`magcal fit --units`"),
            std::string::npos)
      << as_counts.err;
  EXPECT_EQ(as_counts.err.find("new session"), std::string::npos) << as_counts.err;
}

// --driver, --external and --orient set an autopilot's frame: with an output in the datasheet's
// axes (json, the default, or c) they would be dropped as if taken, so they are a usage error
// naming the option and the formats that take it, as magcald's 400 for ?driver= without one.
TEST_F(FitCommand, ExportOptionsWithoutAnAutopilotFormatAreAUsageError) {
  const struct {
    std::vector<std::string> args;
    const char* message;
  } cases[] = {
      {{"--driver", "qmc5883l"},
       "--driver applies only to the ardupilot, px4 exports, not to json"},
      {{"--format", "json", "--external"},
       "--external applies only to the ardupilot, px4 exports, not to json"},
      {{"--format", "c", "--orient", "2", "--driver", "hmc5883l"},
       "--driver, --orient apply only to the ardupilot, px4 exports, not to c"},
  };
  for (const auto& c : cases) {
    std::vector<std::string> args = c.args;
    args.push_back(kBazhin);
    const RunResult r = run(args);
    EXPECT_EQ(r.exit_status, 2) << c.message;
    EXPECT_TRUE(r.out.empty()) << r.out;
    EXPECT_NE(r.err.find(c.message), std::string::npos) << r.err;
  }
  const RunResult taken = run({"--format", "ardupilot", "--units", "gauss", "--columns", "4,5,6",
                               "--driver", "qmc5883l", "--orient", "2", kCkExplorer});
  EXPECT_EQ(taken.exit_status, 0) << taken.err;
}

// The C export compiles as C and, applied as its comment says, calibrates a sample as the
// result JSON's K and b do.
TEST_F(FitCommand, CExportCompilesAndCalibratesLikeTheJson) {
  const RunResult c = run({"--format", "c", kBazhin});
  ASSERT_EQ(c.exit_status, 0) << c.err;
  const RunResult j = run({kBazhin});
  ASSERT_EQ(j.exit_status, 0) << j.err;
  const json cal = json::parse(j.out).at("calibration");
  const double m[3] = {-163, 64, 1};  // the capture's first sample

  const fs::path source = write_file(
      "apply.c", c.out +
                     "#include <stdio.h>\n"
                     "int main(void) {\n"
                     "  const float m[3] = {-163.0f, 64.0f, 1.0f};\n"
                     "  for (int i = 0; i < 3; ++i) {\n"
                     "    float c = 0.0f;\n"
                     "    for (int k = 0; k < 3; ++k) c += mag_K[i][k] * (m[k] - mag_b[k]);\n"
                     "    printf(\"%.9g\\n\", (double)c);\n"
                     "  }\n"
                     "  return 0;\n"
                     "}\n");
  const fs::path program = dir_ / "apply";
  const std::string compile = shell_quote(MAGCAL_C_COMPILER) + " -std=c99 -Wall -Werror -o " +
                              shell_quote(program.string()) + " " + shell_quote(source.string());
  ASSERT_EQ(std::system(compile.c_str()), 0) << compile << "\n" << c.out;
  const fs::path printed = dir_ / "printed.txt";
  ASSERT_EQ(
      std::system((shell_quote(program.string()) + " >" + shell_quote(printed.string())).c_str()),
      0);
  std::istringstream values(slurp(printed));
  for (std::size_t i = 0; i < 3; ++i) {
    double expected = 0;
    for (std::size_t k = 0; k < 3; ++k) {
      expected += cal.at("K")[i][k].get<double>() * (m[k] - cal.at("b")[k].get<double>());
    }
    double actual = 0;
    values >> actual;
    // float arithmetic on |c| ~ 1: a few float epsilons.
    EXPECT_NEAR(actual, expected, 1e-5) << "axis " << i;
  }
}

TEST_F(FitCommand, EmptyFileIsAnInputError) {
  const RunResult r = run({write_file("empty.txt", "").string()});
  EXPECT_EQ(r.exit_status, 2);
  EXPECT_NE(r.err.find("no samples"), std::string::npos) << r.err;
  EXPECT_TRUE(r.out.empty()) << r.out;
}

TEST_F(FitCommand, ThreeSamplesAreRefusedWithTheRefusalJsonAndAMessage) {
  const RunResult r = run({write_file("three.txt", "1 2 3\n4 5 6\n7 8 10\n").string()});
  EXPECT_EQ(r.exit_status, 1);
  const json j = json::parse(r.out);
  ASSERT_TRUE(j.contains("error")) << r.out;
  EXPECT_TRUE(j.at("error").at("code").is_string());
  EXPECT_FALSE(j.at("error").at("message").get<std::string>().empty());
  EXPECT_NE(r.err.find("cannot calibrate"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;  // one line
}

// An export's stdout goes into the autopilot's file (`> compass.parm`): a refused fit leaves it
// empty, as a refused export does, and says why on stderr; --help says both refusals are exit 1.
TEST_F(FitCommand, ARefusedFitWithAnExportFormatWritesNothingOnStdout) {
  const fs::path three = write_file("three.txt", "1 2 3\n4 5 6\n7 8 10\n");
  for (const char* format : {"ardupilot", "px4", "c"}) {
    const RunResult r = run({"--format", format, "--units", "uT", three.string()});
    EXPECT_EQ(r.exit_status, 1) << format << r.err;
    EXPECT_EQ(r.out, "") << format;
    EXPECT_NE(r.err.find("cannot calibrate (TOO_FEW_SAMPLES)"), std::string::npos) << r.err;
  }
  const RunResult json_out = run({"--format", "json", three.string()});
  EXPECT_EQ(json_out.exit_status, 1);
  EXPECT_EQ(json::parse(json_out.out).at("error").at("code"), "TOO_FEW_SAMPLES");
  const RunResult help = run({"--help"});
  EXPECT_NE(help.out.find("export refusal"), std::string::npos) << help.out;
}

// Chip and driver names are matched in any case, as units are: a file's "# chip: QMC5883L" is
// the qmc5883l driver's frame, as --driver qmc5883l; an unknown chip is one warning that says
// the frame is a guess and why.
TEST_F(FitCommand, ChipAndDriverNamesAreTakenInAnyCaseAndAnUnknownChipIsOneWarning) {
  const std::string samples = slurp(kCkExplorer);
  const std::vector<std::string> px4 = {"--format", "px4",       "--units",
                                        "gauss",    "--columns", "4,5,6"};
  const auto with = [&](std::vector<std::string> args, const std::string& path) {
    args.insert(args.begin(), px4.begin(), px4.end());
    args.push_back(path);
    return run(args);
  };
  const RunResult told = with({"--driver", "qmc5883l"}, kCkExplorer);
  ASSERT_EQ(told.exit_status, 0) << told.err;
  const std::string frame = "# Frame: the qmc5883l driver";
  ASSERT_NE(told.out.find(frame), std::string::npos) << told.out;
  const auto values = [](const std::string& out) { return out.substr(out.find("param set")); };
  const RunResult upper = with({}, write_file("upper.csv", "# chip: QMC5883L\n" + samples));
  ASSERT_EQ(upper.exit_status, 0) << upper.err;
  EXPECT_NE(upper.out.find(frame), std::string::npos) << upper.out;
  EXPECT_EQ(values(upper.out), values(told.out));
  EXPECT_EQ(upper.err.find("warning"), std::string::npos) << upper.err;
  const RunResult options = with({"--chip", "QMC5883L", "--driver", "QMC5883L"}, kCkExplorer);
  ASSERT_EQ(options.exit_status, 0) << options.err;
  EXPECT_EQ(values(options.out), values(told.out));
  const RunResult unknown = with({}, write_file("lsm.csv", "# chip: lsm303\n" + samples));
  ASSERT_EQ(unknown.exit_status, 0) << unknown.err;
  EXPECT_EQ(std::count(unknown.err.begin(), unknown.err.end(), '\n'), 1) << unknown.err;
  EXPECT_NE(unknown.err.find("names the chip 'lsm303'"), std::string::npos) << unknown.err;
  EXPECT_NE(unknown.err.find("a guess"), std::string::npos) << unknown.err;
  EXPECT_EQ(unknown.err.find("does not name its chip"), std::string::npos) << unknown.err;
}

// Each autopilot's own rotation values: ArduPilot's go to 43, PX4's to 47 (the two number
// different rotations from 41); a value the format's autopilot lacks is a usage error naming
// its range. Blanks around the value are dropped, as around --columns.
TEST_F(FitCommand, OrientTakesEachAutopilotsOwnRotationValues) {
  const std::vector<std::string> base = {"--units", "gauss", "--columns", "4,5,6", "--external"};
  const auto with = [&](const std::string& format, const std::string& orient) {
    std::vector<std::string> args = base;
    for (const std::string& a : {std::string("--format"), format, std::string("--orient"), orient})
      args.push_back(a);
    args.push_back(kCkExplorer);
    return run(args);
  };
  const RunResult ap = with("ardupilot", " 41");
  ASSERT_EQ(ap.exit_status, 0) << ap.err;
  EXPECT_NE(ap.out.find("\nCOMPASS_ORIENT,41\n"), std::string::npos) << ap.out;
  const RunResult px4 = with("px4", "47");
  ASSERT_EQ(px4.exit_status, 0) << px4.err;
  EXPECT_NE(px4.out.find("param set CAL_MAG0_ROT 47\n"), std::string::npos) << px4.out;
  const RunResult past = with("ardupilot", "44");
  EXPECT_EQ(past.exit_status, 2);
  EXPECT_EQ(past.out, "");
  EXPECT_NE(past.err.find("(0..43)"), std::string::npos) << past.err;
  EXPECT_EQ(with("px4", "48").exit_status, 2);
}

// A limits file saved as "UTF-8 with BOM" (and CRLF) reads as the same file without: the mark
// is not part of its first key, with or without an [acceptance] line.
TEST_F(FitCommand, AnAcceptFileWithAUtf8ByteOrderMarkIsReadWithoutIt) {
  for (const std::string& text : {std::string("coverage_min = 0.5\r\n"),
                                  std::string("[acceptance]\r\ncoverage_min = 0.5\r\n")}) {
    const fs::path file = write_file("acc.conf", "\xEF\xBB\xBF" + text);
    const RunResult r = run({"--accept", file.string(), kBazhin});
    ASSERT_EQ(r.exit_status, 0) << r.err;
    const json checks = json::parse(r.out).at("acceptance").at("checks");
    ASSERT_EQ(checks.size(), 1U) << checks;
    EXPECT_EQ(checks[0].at("limit"), 0.5) << checks;
  }
  const fs::path utf16 = write_file("acc16.conf", std::string("\xFF\xFE"
                                                              "c\0=\0",
                                                              6));
  const RunResult r = run({"--accept", utf16.string(), kBazhin});
  EXPECT_EQ(r.exit_status, 2);
  EXPECT_NE(r.err.find("UTF-16"), std::string::npos) << r.err;
}

// Samples of no known unit: the refusals say so in words, and what to give.
TEST_F(FitCommand, UnknownUnitsAreSaidAsNotKnownWithWhatToGive) {
  const RunResult r = run({"--format", "ardupilot", kBazhin});
  EXPECT_EQ(r.exit_status, 1);
  EXPECT_NE(r.err.find("the result's units are not known: give --units"), std::string::npos)
      << r.err;
  EXPECT_EQ(r.err.find("in unknown"), std::string::npos) << r.err;
  const RunResult accept = run({"--accept", "b_stddev_max=1", kBazhin});
  EXPECT_EQ(accept.exit_status, 3) << accept.err;
  EXPECT_NE(accept.err.find("the result's units are not known: give --units"), std::string::npos)
      << accept.err;
  EXPECT_EQ(accept.err.find("in unknown"), std::string::npos) << accept.err;
}

// magcal copied away from magcal-client says where it looked and where the client comes from.
TEST_F(FitCommand, ACopiedMagcalSaysWhereMagcalClientIsLookedFor) {
  const fs::path copy = dir_ / "bin" / "magcal";
  fs::create_directories(copy.parent_path());
  fs::copy_file(MAGCAL_PATH, copy);
  const std::string command = shell_quote(copy.string()) + " run --help >/dev/null 2>" +
                              shell_quote((dir_ / "err.txt").string());
  const int status = std::system(command.c_str());
  EXPECT_EQ(WIFEXITED(status) ? WEXITSTATUS(status) : -1, 2);
  const std::string err = slurp(dir_ / "err.txt");
  EXPECT_NE(err.find((dir_ / "bin" / "magcal-client").string()), std::string::npos) << err;
  EXPECT_NE(err.find((dir_ / "libexec" / "magcal" / "magcal-client").string()), std::string::npos)
      << err;
  EXPECT_NE(err.find("The magcal package installs it"), std::string::npos) << err;
}

std::string bazhin_with(const std::string& extra_lines) {
  std::ifstream in(kBazhin);
  std::string text, line;
  int n = 0;
  while (std::getline(in, line)) {
    text += line + "\n";
    if (++n == 16) text += extra_lines;  // so the bad line is line 17
  }
  return text;
}

TEST_F(FitCommand, JunkLineIsNamedByLineAndField) {
  const RunResult r = run({write_file("junk.txt", bazhin_with("-163 abc 1\n")).string()});
  EXPECT_EQ(r.exit_status, 2);
  EXPECT_NE(r.err.find("line 17: field 2 'abc' is not a number"), std::string::npos) << r.err;
  EXPECT_TRUE(r.out.empty()) << r.out;
}

TEST_F(FitCommand, NanLineIsNamed) {
  const RunResult r = run({write_file("nan.txt", bazhin_with("-163 64 NaN\n")).string()});
  EXPECT_EQ(r.exit_status, 2);
  EXPECT_NE(r.err.find("line 17: field 3 'NaN' is not a finite number"), std::string::npos)
      << r.err;
}

// A 1e10 line after the capture: with outlier rejection set aside, without it the refusal says
// that one far sample makes the rest look flat (347 of 348 cover the sphere), not that they lie
// on a line; the same with the file read again per pass.
TEST_F(FitCommand, WithoutOutlierRejectionAFarSampleIsNamedAsTheReasonNotALine) {
  const fs::path path = write_file("huge.txt", slurp(kBazhin) + "1e10 1e10 1e10\n");
  EXPECT_EQ(run({path.string()}).exit_status, 0);
  for (const bool low_memory : {false, true}) {
    SCOPED_TRACE(low_memory);
    std::vector<std::string> args = {"--no-outlier-rejection", path.string()};
    if (low_memory) args.insert(args.begin(), "--low-memory");
    const RunResult r = run(args);
    EXPECT_EQ(r.exit_status, 1) << r.err;
    EXPECT_EQ(json::parse(r.out)["error"]["code"], "OUTLIERS_DOMINATE") << r.out;
    EXPECT_NE(r.err.find("cannot calibrate (OUTLIERS_DOMINATE): one sample far from the rest "
                         "(sample 348, 1e+10 1e+10 1e+10) dominates their spread"),
              std::string::npos)
        << r.err;
    EXPECT_NE(r.err.find("outlier rejection would drop it: drop --no-outlier-rejection or remove "
                         "it"),
              std::string::npos)
        << r.err;
    EXPECT_EQ(r.err.find("all samples lie on a line"), std::string::npos) << r.err;
  }
}

// A sample beyond the magnitudes the fit takes (1e30) after the capture: without outlier
// rejection the refusal names it, its value and that rejection would drop it, instead of
// asking for smaller units for all 348; the same with the file read again per pass.
TEST_F(FitCommand, WithoutOutlierRejectionASampleTooLargeToFitIsNamedWithItsValue) {
  const fs::path path = write_file("huger.txt", slurp(kBazhin) + "1e32 1e32 1e32\n");
  EXPECT_EQ(run({path.string()}).exit_status, 0);
  for (const bool low_memory : {false, true}) {
    SCOPED_TRACE(low_memory);
    std::vector<std::string> args = {"--no-outlier-rejection", path.string()};
    if (low_memory) args.insert(args.begin(), "--low-memory");
    const RunResult r = run(args);
    EXPECT_EQ(r.exit_status, 1) << r.err;
    EXPECT_EQ(json::parse(r.out)["error"]["code"], "OUTLIERS_DOMINATE") << r.out;
    EXPECT_NE(r.err.find("one sample far from the rest (sample 348, 1e+32 1e+32 1e+32) is too "
                         "large to fit"),
              std::string::npos)
        << r.err;
    EXPECT_NE(r.err.find("outlier rejection would drop it"), std::string::npos) << r.err;
    EXPECT_EQ(r.err.find("smaller units"), std::string::npos) << r.err;
  }
}

TEST_F(FitCommand, SkipBadSkipsAndCounts) {
  const fs::path path = write_file("bad.txt", bazhin_with("-163 abc 1\nnan 1 2\n1 2\n"));
  const RunResult r = run({"--skip-bad", path.string()});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j.at("samples").at("skipped_lines"), 3);
  EXPECT_EQ(j.at("samples").at("total"), 347);
}

// A header, then a torn first data line: with --skip-bad skipped as the same line later is;
// without, the header's error naming it.
TEST_F(FitCommand, SkipBadSkipsATornFirstDataLineAfterTheHeader) {
  const std::string body = bazhin_with("");
  const RunResult first =
      run({"--skip-bad", write_file("torn2.txt", "mx my mz\n2.5 -3\n" + body).string()});
  ASSERT_EQ(first.exit_status, 0) << first.err;
  const json j = json::parse(first.out);
  EXPECT_EQ(j.at("samples").at("skipped_lines"), 1);
  EXPECT_EQ(j.at("samples").at("total"), 347);
  const std::size_t second_line = body.find('\n') + 1;
  const std::string later =
      "mx my mz\n" + body.substr(0, second_line) + "2.5 -3\n" + body.substr(second_line);
  const RunResult third = run({"--skip-bad", write_file("torn3.txt", later).string()});
  ASSERT_EQ(third.exit_status, 0) << third.err;
  EXPECT_EQ(json::parse(third.out).at("calibration"), j.at("calibration"));
  const RunResult strict = run({write_file("torn2.txt", "mx my mz\n2.5 -3\n" + body).string()});
  EXPECT_EQ(strict.exit_status, 2);
  EXPECT_NE(strict.err.find(
                "the header (line 1) has 3 names but line 2, the first data line, has 2 fields"),
            std::string::npos)
      << strict.err;
}

// Two GET /samples downloads of one chip joined, each its chip line and header: one file of
// both downloads' samples, in the unit their header names.
TEST_F(FitCommand, TwoJoinedDownloadsOfOneChipFitAsOneFile) {
  std::ifstream in(kBazhin);
  std::vector<std::string> rows;
  for (std::string line; std::getline(in, line);) rows.push_back(line);
  const auto download = [&](std::size_t from, std::size_t to) {
    std::string text = "# chip: qmc5883l\nx_uT,y_uT,z_uT\n";
    for (std::size_t i = from; i < to; ++i) text += rows[i] + "\n";
    return text;
  };
  const std::string joined = download(0, 300) + download(300, rows.size());
  const RunResult r = run({write_file("joined.csv", joined).string()});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j.at("samples").at("total"), 347);
  EXPECT_EQ(j.at("samples").at("skipped_lines"), 0);
  EXPECT_EQ(j.at("calibration"),
            json::parse(run({write_file("one.csv", download(0, rows.size())).string()}).out)
                .at("calibration"));
}

TEST_F(FitCommand, UnknownColumnNameListsTheHeader) {
  const RunResult r = run({"--columns", "mx,my,bz", kCkExplorer});
  EXPECT_EQ(r.exit_status, 2);
  EXPECT_NE(r.err.find("no column named 'bz'"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("'mx', 'my', 'mz'"), std::string::npos) << r.err;
}

TEST_F(FitCommand, MissingFileIsNamed) {
  const RunResult r = run({(dir_ / "nope.txt").string()});
  EXPECT_EQ(r.exit_status, 2);
  EXPECT_NE(r.err.find("nope.txt"), std::string::npos) << r.err;
}

TEST_F(FitCommand, UsageErrorsNameTheProblem) {
  struct UsageCase {
    std::vector<std::string> args;
    const char* message_part;
  };
  const std::vector<UsageCase> cases = {
      {{"--frobnicate", kBazhin}, "unknown option '--frobnicate'"},
      {{kBazhin, "--model"}, "--model needs a value"},
      {{"--model", "--form", "upper", kBazhin},
       "--model needs a value (M), not the option '--form'"},
      {{"--model", "quadric", kBazhin}, "--model 'quadric' is not one of"},
      {{"--form", "lower", kBazhin}, "--form 'lower'"},
      {{"--field", "abc", kBazhin}, "--field 'abc' is not a positive number"},
      {{"--field", "-3", kBazhin}, "--field '-3' is not a positive number"},
      {{"--field", "nan", kBazhin}, "is not a positive number"},
      {{"--format", "xml", kBazhin}, "--format 'xml'"},
      {{"--units", "tesla", kBazhin}, "--units 'tesla'"},
      {{"--columns", "1,2", kBazhin}, "needs exactly three columns"},
      {{"--columns", "1,1,2", kBazhin}, "--columns '1,1,2' gives column '1' twice"},
      {{"--columns", "mx,my,mx", kCkExplorer}, "--columns 'mx,my,mx' gives 'mx' twice"},
      {{"--skip-bad=yes", kBazhin}, "--skip-bad takes no value"},
      {{}, "no input file"},
      {{kBazhin, kBazhin}, "more than one input file"},
  };
  for (const UsageCase& c : cases) {
    SCOPED_TRACE(c.message_part);
    const RunResult r = run(c.args);
    EXPECT_EQ(r.exit_status, 2);
    EXPECT_NE(r.err.find(c.message_part), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("--help"), std::string::npos) << r.err;
    EXPECT_TRUE(r.out.empty());
  }
}

TEST_F(FitCommand, HelpDescribesEveryOption) {
  const RunResult r = run({"--help"});
  EXPECT_EQ(r.exit_status, 0);
  for (const char* option :
       {"--model", "--form", "--field", "--columns", "--skip-bad", "--format", "--units",
        "--driver", "--external", "--orient", "--no-outlier-rejection", "--low-memory", "FILE|-"}) {
    EXPECT_NE(r.out.find(option), std::string::npos) << option;
  }
}

// A wind vane: the sensor turns about its z axis only, so the samples trace one circle of the
// ellipsoid and say nothing about the third axis.
TEST_F(FitCommand, WindVaneCaptureIsPoorOrRefused) {
  std::mt19937_64 rng(42);
  std::normal_distribution<double> noise(0.0, 2.0);  // counts
  const double radius = 230, inclination = 1.1;      // counts, rad (about 63 degrees)
  std::ostringstream text;
  for (int i = 0; i < 2000; ++i) {
    const double heading = 2 * std::numbers::pi * i / 2000.0;
    const double x = radius * std::cos(inclination) * std::cos(heading);
    const double y = radius * std::cos(inclination) * std::sin(heading);
    const double z = radius * std::sin(inclination);
    // Soft iron and hard iron as on a real board.
    text << (1.05 * x + 0.02 * y - 60 + noise(rng)) << ' ' << (0.97 * y - 200 + noise(rng)) << ' '
         << (1.1 * z - 40 + noise(rng)) << '\n';
  }
  const RunResult r = run({write_file("vane.txt", text.str()).string()});
  if (r.exit_status == 1) {
    EXPECT_TRUE(json::parse(r.out).contains("error")) << r.out;
    return;
  }
  ASSERT_EQ(r.exit_status, 0) << r.err;
  EXPECT_EQ(json::parse(r.out).at("quality").at("verdict"), "poor") << r.out;
}

// A board turned by hand over part of the sphere only (directions within 70 degrees of one
// axis), 3 % of its samples thrown off (a motor started, a steel tool passed): the outlier
// rounds have work to do.
std::string cap_with_outliers() {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0.0, 1.5);  // counts
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  const double radius = 230;                                   // counts
  const double z_min = std::cos(70 * std::numbers::pi / 180);  // the cap's edge
  std::ostringstream text;
  text << "# cap of 70 degrees with outliers\n";
  for (int i = 0; i < 3000; ++i) {
    const double z = z_min + (1 - z_min) * uniform(rng);
    const double phi = 2 * std::numbers::pi * uniform(rng);
    const double rho = std::sqrt(1 - z * z);
    const double strength = i % 33 == 0 ? 1.4 : 1.0;  // an outlier: 40 % too strong
    const double r = radius * strength;
    text << (1.05 * r * rho * std::cos(phi) - 60 + noise(rng)) << ' '
         << (0.97 * r * rho * std::sin(phi) - 200 + noise(rng)) << ' '
         << (1.1 * r * z - 40 + noise(rng)) << '\n';
  }
  return text.str();
}

// --low-memory changes how the samples are held, nothing that is printed: the same stdout,
// stderr and exit status on every kind of input, model choice and output. (Until the fit's
// streaming engine is in, the fit gathers FileSamples into memory, so this checks the reading;
// with it, it checks the engine too.)
TEST_F(FitCommand, LowMemoryPrintsExactlyWhatTheDefaultPrints) {
  const fs::path ck_copy = write_file("ck.csv", slurp(kCkExplorer));
  ASSERT_EQ(std::system(("gzip " + shell_quote(ck_copy.string())).c_str()), 0);
  const std::string bad = write_file("bad.txt", bazhin_with("-163 abc 1\nnan 1 2\n1 2\n")).string();
  const std::string cap = write_file("cap.txt", cap_with_outliers()).string();
  const std::string phyphox =
      write_file("ph.csv", bazhin_as("Time (s),Magnetic Field x (uT),Magnetic Field y (uT),"
                                     "Magnetic Field z (uT)"))
          .string();
  const std::string titled =
      write_file("titled.csv", "Logger v2; rate 50 Hz\n" + slurp(kCkExplorer)).string();
  const std::vector<std::vector<std::string>> inputs = {
      {kBazhin},
      {"--columns", "mx,my,mz", "--units", "gauss", kCkExplorer},
      {"--units", "gauss", ck_copy.string() + ".gz"},
      {"--skip-bad", bad},
      {cap},
      {phyphox},
      {titled},
  };
  const std::vector<std::vector<std::string>> fits = {
      {}, {"--model", "full"}, {"--no-outlier-rejection"}};
  const auto expect_same = [&](const std::vector<std::string>& args) {
    std::string legend;
    for (const std::string& arg : args) legend += arg + " ";
    SCOPED_TRACE(legend);
    const RunResult plain = run(args);
    std::vector<std::string> low_memory_args = {"--low-memory"};
    low_memory_args.insert(low_memory_args.end(), args.begin(), args.end());
    const RunResult low = run(low_memory_args);
    EXPECT_EQ(low.exit_status, plain.exit_status) << low.err;
    EXPECT_EQ(low.out, plain.out);
    EXPECT_EQ(low.err, plain.err);
    return plain;
  };
  for (const std::vector<std::string>& input : inputs) {
    for (const std::vector<std::string>& fit : fits) {
      std::vector<std::string> args = fit;
      args.insert(args.end(), input.begin(), input.end());
      const RunResult r = expect_same(args);
      EXPECT_EQ(r.exit_status, 0) << r.err;
    }
  }
  // The cap's outliers are found, so the comparison above went through the outlier rounds.
  EXPECT_GT(json::parse(expect_same({cap}).out).at("samples").at("outliers").get<int>(), 0);
  // Exports, --accept, warnings, refusals and input errors.
  expect_same({"--format", "px4", "--units", "gauss", "--columns", "4,5,6", kCkExplorer});
  expect_same({"--format", "c", kBazhin});
  expect_same({"--accept", "radius_std_max=0.001", kBazhin});
  expect_same({"--columns", "1,2,3", kCkExplorer});
  expect_same({write_file("three.txt", "1 2 3\n4 5 6\n7 8 10\n").string()});
  expect_same({write_file("empty.txt", "").string()});
  expect_same({write_file("junk.txt", bazhin_with("-163 abc 1\n")).string()});
  expect_same({(dir_ / "nope.txt").string()});
}

TEST_F(FitCommand, LowMemoryRefusesStdinAndPrior) {
  const RunResult full = run({kBazhin});
  ASSERT_EQ(full.exit_status, 0) << full.err;
  const fs::path prior = write_file("prior.json", full.out);
  struct Refusal {
    std::vector<std::string> args;
    const char* message_part;
  };
  for (const Refusal& c : std::vector<Refusal>{
           {{"--low-memory", "-"}, "stdin cannot be read again"},
           {{"--low-memory", "--prior", prior.string(), kBazhin}, "cannot be used with --prior"}}) {
    SCOPED_TRACE(c.message_part);
    const RunResult r = run(c.args, kBazhin);
    EXPECT_EQ(r.exit_status, 2);
    EXPECT_NE(r.err.find(c.message_part), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("usage:"), std::string::npos) << r.err;
    EXPECT_TRUE(r.out.empty()) << r.out;
  }
}

// Peak resident memory (KiB) of `magcal fit ARGS...`, its output thrown away: wait4's rusage of
// the child. A forked child starts with its parent's anonymous pages counted, so this process's
// own must stay below what it measures (own_anonymous_rss_kib).
long peak_rss_kib(const std::vector<std::string>& args) {
  std::vector<std::string> all = {MAGCAL_PATH, "fit"};
  all.insert(all.end(), args.begin(), args.end());
  // argv is built before fork: the child only execs.
  std::vector<char*> argv;
  for (std::string& arg : all) argv.push_back(arg.data());
  argv.push_back(nullptr);
  // Under AddressSanitizer, freed blocks wait in a quarantine (256 MiB by default) that grows
  // with what the program frees, not with what it holds: off, so that the peak is the
  // program's own. Other builds ignore the variable.
  std::string asan = "ASAN_OPTIONS=quarantine_size_mb=0";
  if (const char* given = std::getenv("ASAN_OPTIONS")) asan += std::string(":") + given;
  std::vector<char*> env;
  for (char** e = environ; *e != nullptr; ++e) {
    if (std::strncmp(*e, "ASAN_OPTIONS=", 13) != 0) env.push_back(*e);
  }
  env.push_back(asan.data());
  env.push_back(nullptr);
  const pid_t pid = fork();
  if (pid == 0) {
    const int null = open("/dev/null", O_WRONLY);
    dup2(null, 1);
    dup2(null, 2);
    execve(argv[0], argv.data(), env.data());
    _exit(127);
  }
  int status = 0;
  rusage usage{};
  EXPECT_EQ(wait4(pid, &status, 0, &usage), pid);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "status " << status;
  return usage.ru_maxrss;
}

// This process's anonymous resident memory (KiB): the floor under a forked child's peak.
long own_anonymous_rss_kib() {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line)) {
    if (line.rfind("RssAnon:", 0) == 0) return std::stol(line.substr(std::strlen("RssAnon:")));
  }
  return 0;
}

// `lines` samples on an ellipsoid (a Fibonacci sphere, scaled and moved), written line by line
// so that this process holds none of them.
std::string write_long_capture(const fs::path& path, std::size_t lines) {
  std::FILE* out = std::fopen(path.c_str(), "w");
  const double golden_angle = std::numbers::pi * (3 - std::sqrt(5.0));
  for (std::size_t i = 0; i < lines; ++i) {
    const double z = 1 - 2 * (static_cast<double>(i) + 0.5) / static_cast<double>(lines);
    const double rho = std::sqrt(1 - z * z);
    const double phi = golden_angle * static_cast<double>(i);
    std::fprintf(out, "%.2f %.2f %.2f\n", 241.5 * rho * std::cos(phi) - 60,
                 223.1 * rho * std::sin(phi) - 200, 253.0 * z - 40);
  }
  std::fclose(out);
  return path.string();
}

// The point of --low-memory: ten times the file, the same peak memory, where the default holds
// every sample. The offset model without outlier rounds takes few passes; the default fit, the
// automatic walk with its outlier rounds, is measured at 1e6 lines too.
TEST_F(FitCommand, LowMemoryPeakMemoryStaysFlatAsTheFileGrowsTenfold) {
  // The default holds the 900000 samples more (24 bytes each: 21.1 MiB) at least; --low-memory
  // only its fixed buffers (a 256 KiB line buffer, a 96 KiB chunk) and allocator noise.
  constexpr long kDefaultGrowthMinKib = 15 * 1024;
  constexpr long kLowMemoryGrowthMaxKib = 3 * 1024;
  const std::string small = write_long_capture(dir_ / "1e5.txt", 100000);
  const std::string large = write_long_capture(dir_ / "1e6.txt", 1000000);
  const auto peak = [](const std::string& path, bool low_memory) {
    std::vector<std::string> args = {"--model", "offset", "--no-outlier-rejection"};
    if (low_memory) args.push_back("--low-memory");
    args.push_back(path);
    return peak_rss_kib(args);
  };
  const long default_small = peak(small, false);
  const long default_large = peak(large, false);
  const long low_small = peak(small, true);
  const long low_large = peak(large, true);
  const long low_large_rounds = peak_rss_kib({"--low-memory", large});
  const long floor = own_anonymous_rss_kib();
  std::printf(
      "peak RSS KiB, 1e5 / 1e6 lines: default %ld / %ld, --low-memory %ld / %ld, 1e6 with "
      "the automatic model and outlier rounds %ld (this test's own anonymous: %ld)\n",
      default_small, default_large, low_small, low_large, low_large_rounds, floor);
  // Else the child's peak would be this process's pages, the same however long the file.
  ASSERT_LT(floor, low_small);
  EXPECT_GT(default_large - default_small, kDefaultGrowthMinKib);
  EXPECT_LT(low_large - low_small, kLowMemoryGrowthMaxKib);
  EXPECT_LT(low_large_rounds - low_small, kLowMemoryGrowthMaxKib);
}

}  // namespace
