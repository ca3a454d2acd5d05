#include "accept_option.hpp"

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "magcal/cli/option_table.hpp"

namespace magcal::programs {

report::AcceptanceLimits read_accept_option(const std::string& text) {
  std::error_code error;
  if (std::filesystem::exists(text, error)) {
    std::ifstream in(text);
    if (!in)
      throw report::AcceptanceError("--accept: cannot read '" + text +
                                    "': " + std::strerror(errno));
    std::ostringstream content;
    content << in.rdbuf();
    try {
      return report::parse_acceptance_text(content.str());
    } catch (const report::AcceptanceError& e) {
      throw report::AcceptanceError("--accept " + text + ": " + e.what());
    }
  }
  if (text.find('=') == std::string::npos)
    throw report::AcceptanceError("--accept '" + text +
                                  "': no such file, and not a key=value list");
  try {
    return report::parse_acceptance_list(text);
  } catch (const report::AcceptanceError& e) {
    throw report::AcceptanceError(std::string("--accept: ") + e.what());
  }
}

report::AcceptanceLimits accept_argument(const std::string& text) {
  try {
    return read_accept_option(text);
  } catch (const report::AcceptanceError& error) {
    throw cli::UsageError(error.what());
  }
}

bool report_acceptance(nlohmann::json& result, const report::AcceptanceLimits& limits,
                       const char* tool) {
  result["acceptance"] = report::evaluate_acceptance(result, limits);
  for (const nlohmann::json& check : result["acceptance"]["checks"]) {
    if (check["pass"].get<bool>()) continue;
    const std::string why = check.contains("reason")
                                ? check["reason"].get<std::string>()
                                : check["value"].dump() + " against limit " + check["limit"].dump();
    std::fprintf(stderr, "%s: acceptance failed: %s: %s\n", tool,
                 check["name"].get<std::string>().c_str(), why.c_str());
  }
  return result["acceptance"]["pass"].get<bool>();
}

}  // namespace magcal::programs
