// debian/man-page.sh, as debian/rules runs it: the man pages carry every option of every
// program's --help, and magcal's page every command's options (help2man alone reads only the
// top-level --help, which lists the commands and no option of theirs).
#include <unistd.h>

#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "daemon_harness.hpp"
#include "process_run.hpp"

namespace {

using magcal::testing::run;
using magcal::testing::TempDir;

// The long options a --help text lists: lines opening with "  --name" or "  -x, --name".
std::set<std::string> options_of(const std::string& help) {
  std::set<std::string> options;
  const std::regex line(R"(^ {2,}(?:-[A-Za-z], )?(--[a-z][a-z0-9-]*))");
  std::istringstream in(help);
  for (std::string text; std::getline(in, text);) {
    std::smatch match;
    if (std::regex_search(text, match, line)) options.insert(match[1]);
  }
  return options;
}

// The commands `magcal --help` lists under "commands:".
std::vector<std::string> commands_of(const std::string& help) {
  std::vector<std::string> commands;
  std::istringstream in(help);
  bool listing = false;
  for (std::string text; std::getline(in, text);) {
    if (text == "commands:") {
      listing = true;
    } else if (listing && text.empty()) {
      break;
    } else if (listing) {
      std::istringstream words(text);
      std::string word;
      words >> word;
      commands.push_back(word);
    }
  }
  return commands;
}

bool have(const char* path) {
  return ::access(path, X_OK) == 0;
}

// The page as `man` shows it, wide enough that no option is hyphenated across lines.
std::string rendered_page(const std::string& program, const std::string& summary,
                          const TempDir& scratch) {
  const std::string page = (scratch.path() / "page.1").string();
  const auto made =
      run({"/bin/sh", MAGCAL_MAN_PAGE_SH, program, summary, "1.0", page}, scratch.path());
  EXPECT_EQ(made.exit_code, 0) << made.err;
  const auto shown = run(
      {"/usr/bin/env", "MANWIDTH=200", "/usr/bin/man", "--nh", "--nj", "-l", page}, scratch.path());
  EXPECT_EQ(shown.exit_code, 0) << shown.err;
  // Not a terminal, so man overstrikes bold and underlined text ("C\bC", "_\bC"): keep the
  // letters.
  std::string text;
  for (std::size_t i = 0; i < shown.out.size(); ++i) {
    if (i + 1 < shown.out.size() && shown.out[i + 1] == '\b') {
      ++i;
      continue;
    }
    text += shown.out[i];
  }
  return text;
}

class ManPage : public ::testing::Test {
 protected:
  void SetUp() override {
    // A failure, not a skip: scripts/install-deps.sh installs both, and a page nobody checked
    // would pass for one that was.
    if (!have("/usr/bin/help2man") || !have("/usr/bin/man"))
      GTEST_FAIL() << "help2man and man make the pages: run scripts/install-deps.sh";
  }
};

TEST_F(ManPage, MagcalsPageHasASectionPerCommandWithEachOfItsOptions) {
  TempDir scratch("magcal-man");
  const auto help = run({MAGCAL_PATH, "--help"}, scratch.path());
  ASSERT_EQ(help.exit_code, 0) << help.err;
  const std::vector<std::string> commands = commands_of(help.out);
  ASSERT_EQ(commands.size(), 4u) << help.out;  // fit, decode, run, verify
  const std::string page = rendered_page(MAGCAL_PATH, "magcal's summary", scratch);
  EXPECT_NE(page.find("magcal - magcal's summary"), std::string::npos) << page;
  for (std::size_t i = 0; i < commands.size(); ++i) {
    SCOPED_TRACE(commands[i]);
    // The command's section runs from its heading to the next one's.
    const std::size_t from = page.find("\n   magcal " + commands[i] + "\n");
    ASSERT_NE(from, std::string::npos) << page;
    const std::size_t to = i + 1 < commands.size()
                               ? page.find("\n   magcal " + commands[i + 1] + "\n", from)
                               : std::string::npos;
    const std::string section = page.substr(from, to == std::string::npos ? to : to - from);
    const auto own = run({MAGCAL_PATH, commands[i], "--help"}, scratch.path());
    ASSERT_EQ(own.exit_code, 0) << own.err;
    const std::set<std::string> options = options_of(own.out);
    EXPECT_GE(options.size(), 2u) << own.out;  // at least one besides --help
    for (const std::string& option : options)
      EXPECT_NE(section.find(" " + option), std::string::npos) << option << " in\n" << section;
  }
}

TEST_F(ManPage, TheDaemonsAndTheSimulatorsPagesHaveEachOfTheirOptions) {
  for (const char* program : {MAGCALD_BIN, MAGCAL_SIM_PATH}) {
    SCOPED_TRACE(program);
    TempDir scratch("magcal-man");
    const auto help = run({program, "--help"}, scratch.path());
    ASSERT_EQ(help.exit_code, 0) << help.err;
    const std::set<std::string> options = options_of(help.out);
    EXPECT_GE(options.size(), 3u) << help.out;
    const std::string page = rendered_page(program, "summary", scratch);
    for (const std::string& option : options)
      EXPECT_NE(page.find(option), std::string::npos) << option;
  }
}

}  // namespace
