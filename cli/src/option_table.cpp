#include "magcal/cli/option_table.hpp"

#include <algorithm>
#include <deque>
#include <mutex>

namespace magcal::cli {
namespace {

// Help lines are wrapped to this width (a terminal's 100 columns, the repository's line length).
constexpr std::size_t kHelpWidth = 100;
// Names longer than this put their help on the next line, so the help column stays narrow.
constexpr std::size_t kNameColumn = 26;

std::string display_name(const OptionText& row) {
  std::string text = row.name == "help" ? "-h, --help" : "--" + std::string(row.name);
  if (!row.value_name.empty()) text += " " + std::string(row.value_name);
  return text;
}

const OptionText* find(const std::vector<const OptionText*>& rows, std::string_view name,
                       std::size_t& index) {
  for (index = 0; index < rows.size(); ++index)
    if (rows[index]->name == name) return rows[index];
  return nullptr;
}

// Appends `words` to `out`, wrapped to kHelpWidth, continuation lines indented by `indent`.
void append_wrapped(std::string& out, std::string_view words, std::size_t column,
                    std::size_t indent) {
  while (!words.empty()) {
    const std::size_t room = kHelpWidth > column ? kHelpWidth - column : 1;
    std::size_t cut = words.size();
    if (cut > room) {
      cut = words.rfind(' ', room);
      if (cut == std::string_view::npos || cut == 0) cut = std::min(words.find(' '), words.size());
    }
    out.append(words.substr(0, cut));
    words.remove_prefix(cut);
    while (!words.empty() && words.front() == ' ') words.remove_prefix(1);
    if (!words.empty()) {
      out += '\n';
      out.append(indent, ' ');
      column = indent;
    }
  }
}

}  // namespace

std::string_view lasting_text(std::string text) {
  static std::mutex mutex;               // tables of several programs' threads may be built at once
  static std::deque<std::string> texts;  // push_back keeps the earlier ones where they are
  const std::lock_guard lock(mutex);
  texts.push_back(std::move(text));
  return texts.back();
}

Tokens tokenize(const std::vector<std::string>& args, const std::vector<const OptionText*>& rows) {
  Tokens tokens;
  bool options_ended = false;
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& arg = args[i];
    if (options_ended || arg == "-" || arg.empty() || arg.front() != '-') {
      tokens.operands.push_back(arg);
      continue;
    }
    if (arg == "--") {
      options_ended = true;
      continue;
    }
    std::string name;
    std::optional<std::string> inline_value;
    if (arg == "-h") {
      name = "help";
    } else if (arg.rfind("--", 0) == 0) {
      name = arg.substr(2);
      if (const auto equals = name.find('='); equals != std::string::npos) {
        inline_value = name.substr(equals + 1);
        name.resize(equals);
      }
    } else {
      throw UsageError("unknown option '" + arg + "'");
    }
    std::size_t row = 0;
    const OptionText* option = find(rows, name, row);
    if (option == nullptr) throw UsageError("unknown option '--" + name + "'");
    if (option->value_name.empty()) {
      if (inline_value) throw UsageError("--" + name + " takes no value");
      tokens.given.push_back({row, std::string()});
    } else if (inline_value) {
      tokens.given.push_back({row, *inline_value});
    } else {
      const std::string needs =
          "--" + name + " needs a value (" + std::string(option->value_name) + ")";
      if (i + 1 >= args.size()) throw UsageError(needs);
      // "--device --state-dir X" forgot --device's value: taking --state-dir for it would blame
      // X instead. A value that begins with "--" is given inline, --name=VALUE.
      const std::string& next = args[i + 1];
      if (next.rfind("--", 0) == 0) {
        throw UsageError(needs + ", not the option '" + next + "' (a value beginning with -- is " +
                         "given as --" + name + "=VALUE)");
      }
      tokens.given.push_back({row, args[++i]});
    }
  }
  return tokens;
}

std::string options_help(const std::vector<const OptionText*>& rows) {
  std::string out;
  for (const OptionText* row : rows) {
    const std::string name = display_name(*row);
    out += "  " + name;
    std::size_t column = 2 + name.size();
    if (name.size() + 2 > kNameColumn) {
      out += '\n';
      column = 0;
    }
    out.append(2 + kNameColumn - column, ' ');
    std::string help(row->help);
    if (!row->default_text.empty()) help += " (default: " + std::string(row->default_text) + ")";
    append_wrapped(out, help, 2 + kNameColumn, 2 + kNameColumn);
    out += '\n';
  }
  return out;
}

std::string bad_value(const OptionText& row, const std::string& value, const char* what) {
  return "--" + std::string(row.name) + " '" + value + "' " + what;
}

void print_usage_error(std::FILE* out, std::string_view program, std::string_view usage_line,
                       std::string_view message) {
  std::fprintf(out, "%.*s: %.*s\n%.*s\n`%.*s --help` lists the options.\n",
               static_cast<int>(program.size()), program.data(), static_cast<int>(message.size()),
               message.data(), static_cast<int>(usage_line.size()), usage_line.data(),
               static_cast<int>(program.size()), program.data());
}

}  // namespace magcal::cli
