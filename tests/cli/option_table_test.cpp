// The option-table parser: both value forms, flags, operands, and an error naming the option
// for each way a command line can be wrong; --help lists every row the parser accepts.
#include <gtest/gtest.h>

#include <regex>
#include <set>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "magcal/cli/daemon_rows.hpp"
#include "magcal/cli/option_table.hpp"
#include "magcal/cli/text.hpp"

namespace {

using magcal::cli::Option;
using magcal::cli::trim;
using magcal::cli::UsageError;

struct Settings {
  std::string model = "auto";
  int count = 0;
  bool quiet = false;
  bool help = false;
};

const std::vector<Option<Settings>>& table() {
  static const std::vector<Option<Settings>> rows = {
      {{"model", "M", "auto", "auto, offset or full"},
       [](Settings& s, const std::string& v) {
         if (v != "auto" && v != "offset" && v != "full")
           throw std::invalid_argument("is not one of auto, offset, full");
         s.model = v;
       }},
      {{"count", "N", "0", "how many"},
       [](Settings& s, const std::string& v) {
         if (v.empty() || v.find_first_not_of("0123456789") != std::string::npos)
           throw std::invalid_argument("is not a count");
         s.count = std::stoi(v);
       }},
      {{"quiet", "", "", "no progress"}, [](Settings& s, const std::string&) { s.quiet = true; }},
      {{"help", "", "", "this text"}, [](Settings& s, const std::string&) { s.help = true; }},
  };
  return rows;
}

std::string error_of(const std::vector<std::string>& args) {
  Settings settings;
  try {
    magcal::cli::parse(table(), args, settings);
  } catch (const UsageError& error) {
    return error.what();
  }
  return "no error";
}

TEST(OptionTable, TakesBothValueFormsFlagsAndOperandsInOrder) {
  Settings s;
  const auto operands = magcal::cli::parse(
      table(), {"in.csv", "--model", "offset", "--count=12", "--quiet", "-", "--model=full"}, s);
  EXPECT_EQ(s.model, "full");  // the later one wins
  EXPECT_EQ(s.count, 12);
  EXPECT_TRUE(s.quiet);
  EXPECT_EQ(operands, (std::vector<std::string>{"in.csv", "-"}));
}

TEST(OptionTable, AValueMayLookLikeAnOptionAndDoubleDashEndsTheOptions) {
  Settings s;
  const auto operands = magcal::cli::parse(table(), {"--count", "7", "--", "--quiet", "-h"}, s);
  EXPECT_EQ(s.count, 7);
  EXPECT_FALSE(s.quiet);
  EXPECT_EQ(operands, (std::vector<std::string>{"--quiet", "-h"}));
  // An option where a value should be: the value was forgotten, and the option is named.
  EXPECT_EQ(error_of({"--model", "--quiet"}),
            "--model needs a value (M), not the option '--quiet' (a value beginning with -- is "
            "given as --model=VALUE)");
  EXPECT_EQ(error_of({"--model=--quiet"}), "--model '--quiet' is not one of auto, offset, full");
  // A value of one dash (a negative number, stdin) is still a value.
  EXPECT_EQ(error_of({"--count", "-3"}), "--count '-3' is not a count");
  EXPECT_EQ(error_of({"--model="}), "--model '' is not one of auto, offset, full");
}

TEST(OptionTable, ShortHelpIsTheHelpRow) {
  Settings s;
  magcal::cli::parse(table(), {"-h"}, s);
  EXPECT_TRUE(s.help);
}

TEST(OptionTable, EveryWayToBeWrongIsNamed) {
  EXPECT_EQ(error_of({"--frobnicate"}), "unknown option '--frobnicate'");
  EXPECT_EQ(error_of({"--frobnicate=3"}), "unknown option '--frobnicate'");
  EXPECT_EQ(error_of({"-x"}), "unknown option '-x'");
  EXPECT_EQ(error_of({"--count"}), "--count needs a value (N)");
  EXPECT_EQ(error_of({"--count", "many"}), "--count 'many' is not a count");
  EXPECT_EQ(error_of({"--quiet=yes"}), "--quiet takes no value");
  // The unknown option is reported before any setter runs on a later bad value.
  EXPECT_EQ(error_of({"--count", "x", "--bogus"}), "unknown option '--bogus'");
}

TEST(OptionTable, HelpListsEveryRowWithItsValueDefaultAndHelp) {
  const std::string help = magcal::cli::options_help(table());
  EXPECT_NE(help.find("--model M"), std::string::npos) << help;
  EXPECT_NE(help.find("auto, offset or full (default: auto)"), std::string::npos) << help;
  EXPECT_NE(help.find("--count N"), std::string::npos) << help;
  EXPECT_NE(help.find("-h, --help"), std::string::npos) << help;
  // Exactly the table's names, each once: what the parser accepts is what --help lists.
  std::set<std::string> listed;
  const std::regex name(R"((^|\n)  (-h, )?--([a-z-]+))");
  for (auto it = std::sregex_iterator(help.begin(), help.end(), name); it != std::sregex_iterator();
       ++it)
    EXPECT_TRUE(listed.insert((*it)[3]).second) << (*it)[3];
  std::set<std::string> rows;
  for (const auto& row : table()) rows.insert(std::string(row.name));
  EXPECT_EQ(listed, rows);
  for (const std::string& row : rows) {
    Settings s;
    const std::string value = row == "model" ? "full" : row == "count" ? "1" : "";
    std::vector<std::string> args = {"--" + row};
    if (!value.empty()) args.push_back(value);
    EXPECT_NO_THROW(magcal::cli::parse(table(), args, s)) << row;
  }
}

TEST(OptionTable, LongHelpWrapsUnderItsColumnAndLongNamesGetTheirOwnLine) {
  struct T {};
  const std::vector<Option<T>> rows = {
      {{"a-rather-long-option-name", "VALUE", "", "short"}, [](T&, const std::string&) {}},
      {{"x", "", "",
        "one two three four five six seven eight nine ten eleven twelve thirteen fourteen "
        "fifteen sixteen seventeen eighteen nineteen twenty"},
       [](T&, const std::string&) {}},
  };
  const std::string help = magcal::cli::options_help(rows);
  EXPECT_NE(help.find("  --a-rather-long-option-name VALUE\n                            short\n"),
            std::string::npos)
      << help;
  std::size_t start = 0;
  int lines = 0;
  for (std::size_t end; (end = help.find('\n', start)) != std::string::npos; start = end + 1) {
    EXPECT_LE(end - start, 100u) << help.substr(start, end - start);
    ++lines;
  }
  EXPECT_EQ(lines, 4) << help;
}

TEST(OptionTable, AUsageErrorPrintsTheMessageTheUsageLineAndWhereToLook) {
  char buffer[512] = {};
  std::FILE* out = fmemopen(buffer, sizeof buffer - 1, "w");
  ASSERT_NE(out, nullptr);
  magcal::cli::print_usage_error(out, "magcal fit", "usage: magcal fit [options] FILE|-",
                                 "unknown option '--x'");
  std::fclose(out);
  EXPECT_STREQ(buffer,
               "magcal fit: unknown option '--x'\nusage: magcal fit [options] FILE|-\n"
               "`magcal fit --help` lists the options.\n");
}

}  // namespace

// --daemon takes magcald's root as http://HOST:PORT, with a trailing '/' or no scheme as typed
// by hand; a path, query, other scheme or bad port is refused with the reason, never handed to
// the HTTP client, which read them as part of the host and said only "Connection".
TEST(DaemonUrl, TakesTheRootWithATrailingSlashAndRefusesAPathQueryOrOtherScheme) {
  using magcal::cli::daemon_base_url;
  const std::vector<std::pair<std::string, std::string>> taken = {
      {"http://127.0.0.1:8750", "http://127.0.0.1:8750"},
      {"http://127.0.0.1:8750/", "http://127.0.0.1:8750"},
      {"HTTP://rig-3:8750/", "http://rig-3:8750"},
      {"127.0.0.1:8750", "http://127.0.0.1:8750"},
      {"http://[::1]:8750/", "http://[::1]:8750"},
      {"http://localhost", "http://localhost"},
  };
  for (const auto& [given, base] : taken) EXPECT_EQ(daemon_base_url(given), base) << given;
  const std::vector<std::pair<std::string, std::string>> refused = {
      {"http://127.0.0.1:8750/status", "'/status' is a path or query"},
      {"http://127.0.0.1:8750/?x=1", "'/?x=1' is a path or query"},
      {"http://127.0.0.1:8750?x=1", "'?x=1' is a path or query"},
      {"http://127.0.0.1:8750//", "'//' is a path or query"},
      {"https://127.0.0.1:8750", "the scheme 'https' is not http"},
      {"ftp://127.0.0.1:8750", "the scheme 'ftp' is not http"},
      {"http://127.0.0.1:0", "the port '0' is not 1 to 65535"},
      {"http://127.0.0.1:99999", "the port '99999' is not 1 to 65535"},
      {"http://127.0.0.1:", "the port '' is not 1 to 65535"},
      {"http://127.0.0.1:87a0", "the port '87a0' is not 1 to 65535"},
      {"http://:8750", "no host"},
      {"http://", "no host"},
      {"", "no host"},
      {"http://user@127.0.0.1:8750", "a user name goes in --token-file"},
      {"http://::1:8750", "an IPv6 address goes in brackets"},
      {"http://[::1:8750", "no ']' after '['"},
  };
  for (const auto& [given, why] : refused) {
    try {
      daemon_base_url(given);
      ADD_FAILURE() << given << " was taken";
    } catch (const std::invalid_argument& error) {
      const std::string text = error.what();
      EXPECT_EQ(text.rfind("is not http://HOST:PORT", 0), 0u) << text;
      EXPECT_NE(text.find(why), std::string::npos) << given << ": " << text;
    }
  }
}

TEST(OptionText, TrimDropsTheBlanksAroundAValueAndKeepsThoseInside) {
  // One trim for magcald's config file and the [acceptance] limits: a CRLF file's '\r' too.
  EXPECT_EQ(trim(" \t good, marginal \r"), "good, marginal");
  EXPECT_EQ(trim("48"), "48");
  EXPECT_EQ(trim(" \t\r"), "");
  EXPECT_EQ(trim(""), "");
}
