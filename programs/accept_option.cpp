#include "accept_option.hpp"

#include <cstdio>
#include <filesystem>
#include <string>
#include <utility>

#include "input_error.hpp"
#include "magcal/cli/option_table.hpp"

namespace magcal::programs {
namespace {

std::string known_limit_names() {
  std::string out;
  for (const std::string& name : report::acceptance_check_names())
    out += (out.empty() ? "" : ", ") + name;
  return out;
}

}  // namespace

report::AcceptanceLimits read_accept_option(const std::string& text) {
  std::error_code error;
  if (std::filesystem::exists(text, error)) {
    // A file's trouble is the file's (InputError, one line), not the command line's.
    const std::string content = read_side_file("--accept", text);
    try {
      return report::parse_acceptance_text(content);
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
  report::AcceptanceLimits limits;
  try {
    limits = read_accept_option(text);
  } catch (const report::AcceptanceError& error) {
    throw cli::UsageError(error.what());
  }
  // No limit would judge nothing: an acceptance of no checks that passes every unit.
  if (limits.empty())
    throw cli::UsageError("--accept " + text + " sets no limit (known: " + known_limit_names() +
                          ")");
  return limits;
}

report::AcceptanceLimits verification_accept_argument(const std::string& text) {
  constexpr auto verification = report::AcceptanceDocument::verification;
  const report::AcceptanceLimits limits = accept_argument(text);
  std::error_code error;
  if (std::filesystem::exists(text, error)) {
    // A file holds a station's limits for fits and verifications alike, as magcald's config.
    const report::AcceptanceLimits kept = report::limits_for(limits, verification);
    if (kept.empty())
      throw cli::UsageError("--accept " + text + " sets no limit a verification is judged by");
    return kept;
  }
  try {
    report::check_limits_apply(limits, verification);
  } catch (const report::AcceptanceError& refused) {
    throw cli::UsageError(std::string("--accept: ") + refused.what());
  }
  return limits;
}

bool report_acceptance(nlohmann::json& result, const report::AcceptanceLimits& limits,
                       const char* tool) {
  return report_acceptance(result, report::evaluate_acceptance(result, limits), tool);
}

bool report_acceptance(nlohmann::json& result, nlohmann::json acceptance, const char* tool) {
  result["acceptance"] = std::move(acceptance);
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

std::string default_verification_limits_text() {
  // Named: a range-for over a temporary's items() would dangle.
  const nlohmann::json limits =
      report::acceptance_limits_json(report::default_verification_limits());
  std::string out;
  for (const auto& [name, limit] : limits.items())
    out += (out.empty() ? "" : ",") + name + "=" + limit.dump();
  return out;
}

std::string default_limits_failed_text() {
  return "the calibrated samples are off the calibration's unit sphere by more than the default "
         "limits (" +
         default_verification_limits_text() +
         ", fractions of the target field): the calibration is another unit's, or this unit's "
         "hard or soft iron changed since; check --calibration, or calibrate again from a full "
         "rotation (--accept residual_rms_max=... or radius_std_max=... overrides a default)";
}

}  // namespace magcal::programs
