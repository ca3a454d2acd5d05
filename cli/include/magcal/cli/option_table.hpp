// One option table per program, in the spirit of gpsd's JSON attribute tables: each row names
// an option once (name, value name, default, one-line help, the setter that stores it), and
// both the command-line parser and the --help text are derived from the table, so the two
// cannot disagree.
//
// Accepted forms: `--name value` (a value beginning with `--` only as `--name=value`: in
// `--name --other` the value was forgotten), `--name=value`, `--name` for a flag, `-h` for
// --help, `--` ending the options, and operands (anything else, `-` included). A problem is a
// UsageError whose message names the option; a program prints it with its usage line and exits 2.
#pragma once

#include <cstddef>
#include <cstdio>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace magcal::cli {

// A command line the program cannot take: unknown option, missing or bad value, stray operand.
class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// What --help shows of one option, and what the parser needs to know about it.
struct OptionText {
  std::string_view name;          // "model" is --model; "help" also answers to -h
  std::string_view value_name;    // "M" in "--model M"; empty for a flag, which takes no value
  std::string_view default_text;  // shown as "(default: ...)"; empty when there is none
  std::string_view help;          // one line: what the option does
};

// A text built at run time from a names table (e.g. "one of " + chip_names()), kept for the life
// of the program, since rows hold views: so help lists what the parser takes, not a copy.
std::string_view lasting_text(std::string text);

// A row of a program's table. `set` stores the value in the program's options; it throws
// std::invalid_argument with a phrase that completes "--name 'value' ..." (e.g. "is not one of
// a, b"), or UsageError with a whole message. A flag's setter is called with "".
template <class Target>
struct Option : OptionText {
  void (*set)(Target&, const std::string& value) = nullptr;
};

// An option found on the command line: its row and its value ("" for a flag).
struct Given {
  std::size_t row = 0;
  std::string value;
};

struct Tokens {
  std::vector<Given> given;           // in command-line order
  std::vector<std::string> operands;  // the arguments that are no option
};

// Splits `args` (argv without the program name) by the table's names. Nothing is stored, so a
// program can order what it applies (magcald reads --config first). Throws UsageError.
Tokens tokenize(const std::vector<std::string>& args, const std::vector<const OptionText*>& rows);

// The "options:" block of --help: one entry per row, in table order, help wrapped to fit.
std::string options_help(const std::vector<const OptionText*>& rows);

// "--name 'value' what" for a value its setter refused.
std::string bad_value(const OptionText& row, const std::string& value, const char* what);

// Prints "PROGRAM: message", the usage line and where the options are listed, on `out`.
void print_usage_error(std::FILE* out, std::string_view program, std::string_view usage_line,
                       std::string_view message);

template <class Target>
std::vector<const OptionText*> rows_of(const std::vector<Option<Target>>& table) {
  std::vector<const OptionText*> rows;
  rows.reserve(table.size());
  for (const Option<Target>& option : table) rows.push_back(&option);
  return rows;
}

// Stores one given value through its row's setter; throws UsageError naming the option.
template <class Target>
void apply(const Option<Target>& option, const std::string& value, Target& target) {
  try {
    option.set(target, value);
  } catch (const std::invalid_argument& error) {
    throw UsageError(bad_value(option, value, error.what()));
  }
}

// Tokenizes `args`, applies every option in command-line order, returns the operands.
template <class Target>
std::vector<std::string> parse(const std::vector<Option<Target>>& table,
                               const std::vector<std::string>& args, Target& target) {
  Tokens tokens = tokenize(args, rows_of(table));
  for (const Given& given : tokens.given) apply(table[given.row], given.value, target);
  return std::move(tokens.operands);
}

template <class Target>
std::vector<std::string> parse(const std::vector<Option<Target>>& table, int argc, char** argv,
                               Target& target) {
  // argv[0] is the program (or the subcommand's name).
  return parse(table, std::vector<std::string>(argv + (argc > 0 ? 1 : 0), argv + argc), target);
}

template <class Target>
std::string options_help(const std::vector<Option<Target>>& table) {
  return options_help(rows_of(table));
}

}  // namespace magcal::cli
