// debian/man-page.sh, as debian/rules runs it: the man pages carry every option of every
// program's --help, and magcal's page every command's options (help2man alone reads only the
// top-level --help, which lists the commands and no option of theirs).
#include <unistd.h>

#include <algorithm>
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

// An option as --help lists it: its heading ("--linger SECONDS", "-h, --help") and the first
// word of its description (on the heading's line, or the next one when the heading is long).
struct HelpEntry {
  std::string heading;
  std::string first_word;
};

std::vector<HelpEntry> entries_of(const std::string& help) {
  std::vector<HelpEntry> entries;
  // Two spaces, the heading (single spaces inside: `--on-result "PROGRAM ARGS"`), then two or
  // more spaces before the description.
  const std::regex line(R"(^  (-[^ ].*?)(?: {2,}(\S+).*)?$)");
  std::istringstream in(help);
  for (std::string text; std::getline(in, text);) {
    std::smatch match;
    if (std::regex_match(text, match, line)) {
      entries.push_back({match[1], match[2]});
    } else if (!entries.empty() && entries.back().first_word.empty()) {
      std::istringstream words(text);
      words >> entries.back().first_word;
    }
  }
  return entries;
}

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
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

// help2man takes a line of --help that opens with a dash for an option's heading and a
// description's lines for one paragraph: a description opening with "--pty:" ran into its
// heading's line, and a usage line with no blank line after it ran into the description.
TEST_F(ManPage, EachOptionIsAnEntryOfItsOwnAndTheUsageLineAParagraph) {
  for (const char* program : {MAGCALD_BIN, MAGCAL_SIM_PATH}) {
    SCOPED_TRACE(program);
    TempDir scratch("magcal-man");
    const auto help = run({program, "--help"}, scratch.path());
    ASSERT_EQ(help.exit_code, 0) << help.err;
    const std::vector<HelpEntry> entries = entries_of(help.out);
    EXPECT_GE(entries.size(), 3u) << help.out;
    const std::vector<std::string> page = lines_of(rendered_page(program, "summary", scratch));

    const std::string usage = help.out.substr(0, help.out.find('\n'));
    const auto description = std::find(page.begin(), page.end(), "DESCRIPTION");
    ASSERT_TRUE(description != page.end() && page.end() - description > 3);
    EXPECT_EQ(description[1], "       " + usage);
    EXPECT_EQ(description[2], "");

    // An entry is its heading at the page's option indent, then its description indented
    // further (on the heading's line when the heading is short), starting as --help's does.
    // (help2man's entries: the heading at 7 columns, the description at 14.)
    const std::string indent(7, ' ');
    for (const HelpEntry& entry : entries) {
      SCOPED_TRACE(entry.heading);
      const auto heading = std::find_if(page.begin(), page.end(), [&](const std::string& line) {
        return line.rfind(indent + entry.heading, 0) == 0 &&
               (line.size() == indent.size() + entry.heading.size() ||
                line[indent.size() + entry.heading.size()] == ' ');
      });
      ASSERT_NE(heading, page.end()) << entry.heading << " has no entry";
      const std::string rest = heading->substr(indent.size() + entry.heading.size());
      std::string first_word;
      if (rest.empty()) {
        ASSERT_NE(heading + 1, page.end());
        const std::string& next = heading[1];
        EXPECT_EQ(next.rfind(indent + "       ", 0), 0u) << "not indented under it: " << next;
        std::istringstream(next) >> first_word;
      } else {
        // A short heading shares its line with the description, which starts in the same
        // column as the longer headings' descriptions below them.
        EXPECT_EQ(heading->find_first_not_of(' ', indent.size() + entry.heading.size()),
                  2 * indent.size())
            << *heading;
        std::istringstream(rest) >> first_word;
      }
      EXPECT_EQ(first_word, entry.first_word) << *heading;
      // The description's lines stay indented under the heading up to the blank line.
      for (auto line = heading + 1; line != page.end() && !line->empty(); ++line)
        EXPECT_EQ(line->rfind(indent + "       ", 0), 0u) << "out of its entry: " << *line;
    }
  }
}

}  // namespace
