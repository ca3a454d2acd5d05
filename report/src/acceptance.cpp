// Acceptance limits judged on a result JSON: one table of checks, read by every parser and by
// the evaluation.
#include "magcal/report/acceptance.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <limits>
#include <sstream>

#include "magcal/cli/text.hpp"
#include "magcal/fit/fit.hpp"
#include "magcal/report/report.hpp"
#include "magcal/units.hpp"

namespace magcal::report {
namespace {

using nlohmann::json;

// What a check reads from a result: a number, or why there is none.
struct Reading {
  std::optional<double> value;
  std::string reason;  // set when value is nullopt
};

const json* find(const json& object, std::initializer_list<const char*> path) {
  const json* at = &object;
  for (const char* key : path) {
    if (!at->is_object() || !at->contains(key)) return nullptr;
    at = &(*at)[key];
  }
  return at;
}

Reading number_at(const json& result, std::initializer_list<const char*> path) {
  const json* value = find(result, path);
  if (value == nullptr || !value->is_number()) return {std::nullopt, "not in the result"};
  return {value->get<double>(), {}};
}

Reading verification_center(const json& result) {
  const json* center = find(result, {"verification", "center"});
  if (center == nullptr || !center->is_array() || center->size() != 3)
    return {std::nullopt, "not in the result"};
  double sum = 0;
  for (const json& c : *center) {
    if (!c.is_number()) return {std::nullopt, "not in the result"};
    sum += c.get<double>() * c.get<double>();
  }
  return {std::sqrt(sum), {}};
}

// How many µT one of the result's units is: a limit in µT keeps its meaning whatever unit the
// result was fitted in. A value with a reason for counts or an unknown unit.
Reading ut_per_result_unit(const json& result) {
  // Read through find (json::value draws a false -Wnull-dereference from GCC 12 at -O2 here).
  const json* units = find(result, {"units"});
  const std::string name =
      units != nullptr && units->is_string() ? units->get<std::string>() : std::string("unknown");
  const std::optional<Unit> unit = parse_unit(name);
  const std::optional<double> factor =
      unit ? conversion_factor(*unit, Unit::microtesla) : std::nullopt;
  if (!factor && unit && *unit != Unit::unknown)
    return {std::nullopt, result_units_phrase(*unit) +
                              ", which cannot be converted to µT (fit samples in uT, gauss or mG)"};
  if (!factor) return {std::nullopt, result_units_phrase(Unit::unknown) + " (uT, gauss or mG)"};
  return {*factor, {}};
}

// The largest |b_stddev| component, in µT.
Reading largest_b_stddev_ut(const json& result) {
  const json* b = find(result, {"calibration", "b_stddev"});
  if (b == nullptr || !b->is_array() || b->size() != 3) return {std::nullopt, "not in the result"};
  double largest = 0;
  for (const json& s : *b) {
    if (!s.is_number()) return {std::nullopt, "not in the result"};
    largest = std::max(largest, std::abs(s.get<double>()));
  }
  const Reading ut = ut_per_result_unit(result);
  if (!ut.value) return ut;
  return {largest * *ut.value, {}};
}

// The field magnitude the samples show, in µT: the raw field radius scaled by how far the
// calibrated samples' sphere is from the target (1 for a fit's own samples, by construction
// close to it; a verification's second rotation may differ).
Reading field_ut(const json& result) {
  const Reading radius = number_at(result, {"verification", "radius"});
  const Reading field = number_at(result, {"calibration", "field_radius"});
  const Reading target = number_at(result, {"calibration", "target_field"});
  if (!radius.value || !field.value || !target.value || *target.value <= 0)
    return {std::nullopt, "not in the result"};
  const Reading ut = ut_per_result_unit(result);
  if (!ut.value) return ut;
  return {*field.value * *radius.value / *target.value * *ut.value, {}};
}

// A value of the calibrated samples' sphere as a fraction of the target field, so one limit
// serves fits to a unit sphere and to `field` 48 alike.
Reading of_target_field(const json& result, const Reading& value) {
  if (!value.value) return value;
  // A calibration without target_field is read as the unit sphere's (calibration_from_json).
  const json* given = find(result, {"calibration", "target_field"});
  const Reading target =
      given != nullptr ? number_at(result, {"calibration", "target_field"}) : Reading{1.0, {}};
  if (!target.value || *target.value <= 0) return {std::nullopt, "not in the result"};
  return {*value.value / *target.value, {}};
}

enum class Compare { at_most, at_least };

// The units a check's limit and value are in, as its output row names them.
constexpr const char* kCalibrated = "calibrated";  // a fraction of the target field
constexpr const char* kFraction = "fraction";      // 0..1
constexpr const char* kMicrotesla = "uT";          // converted from the result's unit

// The largest limit a value can meet: a coverage fraction is at most 1, so coverage_min above 1
// fails every unit; the other values have no upper bound.
constexpr double kUnbounded = std::numeric_limits<double>::infinity();

// One row per check: its name (the key in every input and the name in the output), the limit it
// reads, the unit of both, how the result's value is found and compared, the largest limit that
// any value can pass, and, for a lower limit, the upper limit of the same value it must not
// exceed (a unit could pass neither).
struct NumericCheck {
  const char* name;
  std::optional<double> AcceptanceLimits::*limit;
  const char* unit;
  Compare compare;
  Reading (*read)(const json& result);
  double highest = kUnbounded;
  std::optional<double> AcceptanceLimits::*upper = nullptr;
  // The one document the check applies to, when not both.
  std::optional<AcceptanceDocument> only = std::nullopt;
};

const NumericCheck kAcceptanceChecks[] = {
    {"radius_std_max", &AcceptanceLimits::radius_std_max, kCalibrated, Compare::at_most,
     [](const json& r) {
       return of_target_field(r, number_at(r, {"verification", "radius_std"}));
     }},
    {"center_max", &AcceptanceLimits::center_max, kCalibrated, Compare::at_most,
     [](const json& r) { return of_target_field(r, verification_center(r)); }},
    // Against the calibration's own sphere, not a sphere fitted to the samples: a right
    // calibration passes on a small rotation too, where a fitted sphere's centre wanders.
    {"residual_rms_max", &AcceptanceLimits::residual_rms_max, kCalibrated, Compare::at_most,
     [](const json& r) {
       return of_target_field(r, number_at(r, {"residuals", "rms"}));
     },
     kUnbounded, nullptr, AcceptanceDocument::verification},
    {"radius_min", &AcceptanceLimits::radius_min, kCalibrated, Compare::at_least,
     [](const json& r) {
       return of_target_field(r, number_at(r, {"verification", "radius"}));
     },
     kUnbounded, &AcceptanceLimits::radius_max},
    {"radius_max", &AcceptanceLimits::radius_max, kCalibrated, Compare::at_most,
     [](const json& r) {
       return of_target_field(r, number_at(r, {"verification", "radius"}));
     }},
    {"coverage_min", &AcceptanceLimits::coverage_min, kFraction, Compare::at_least,
     [](const json& r) {
       return number_at(r, {"coverage", "fraction"});
     },
     1.0},
    {"b_stddev_max", &AcceptanceLimits::b_stddev_max, kMicrotesla, Compare::at_most,
     largest_b_stddev_ut},
    {"field_ut_min", &AcceptanceLimits::field_ut_min, kMicrotesla, Compare::at_least, field_ut,
     kUnbounded, &AcceptanceLimits::field_ut_max},
    {"field_ut_max", &AcceptanceLimits::field_ut_max, kMicrotesla, Compare::at_most, field_ut},
};
// The one non-numeric check, listed after the table, and the one check a verification cannot
// be judged by: the numeric checks read values both documents have.
constexpr const char* kVerdictsCheck = "verdicts";
constexpr AcceptanceDocument kVerdictsDocument = AcceptanceDocument::fit;
constexpr const char* kVerdictNames[] = {"good", "marginal", "poor"};

// The check a verification's field_mismatch fails, set or not: its value the ratio (mean distance
// or the sphere's radius over the target field) furthest from 1, its reason the verify message.
constexpr const char* kFieldMismatchCheck = "field_mismatch";
std::optional<json> field_mismatch_check(const json& result) {
  const json* mismatch = find(result, {"field_mismatch"});
  if (mismatch == nullptr || !mismatch->is_object()) return std::nullopt;
  json row = {{"name", kFieldMismatchCheck}, {"unit", kCalibrated}, {"value", nullptr}};
  double furthest = 0;
  for (const char* key : {"ratio", "radius_ratio"}) {
    const Reading ratio = number_at(*mismatch, {key});
    if (!ratio.value || !(*ratio.value > 0) || !std::isfinite(*ratio.value)) continue;
    const double off = std::abs(std::log(*ratio.value));
    if (row["value"].is_null() || off > furthest) row["value"] = *ratio.value;
    furthest = std::max(furthest, off);
  }
  const Reading limit = number_at(*mismatch, {"limit"});
  row["limit"] = limit.value ? json(*limit.value) : json(nullptr);
  const json* message = find(*mismatch, {"message"});
  row["reason"] = message != nullptr && message->is_string()
                      ? message->get<std::string>()
                      : std::string("the calibrated field is not the calibration's");
  row["pass"] = false;
  return row;
}

const NumericCheck* find_check(const std::string& name) {
  for (const NumericCheck& check : kAcceptanceChecks)
    if (name == check.name) return &check;
  return nullptr;
}

std::string known_keys() {
  std::string out;
  for (const std::string& name : acceptance_check_names()) out += (out.empty() ? "" : ", ") + name;
  return out;
}

// "a number >= 0" or "a number from 0 to 1": what the check's limit may be.
std::string range_text(const NumericCheck& check) {
  if (check.highest == kUnbounded) return "a number >= 0";
  std::ostringstream out;
  out << "a number from 0 to " << check.highest;
  return out.str();
}

std::string number_text(double value) {
  std::ostringstream out;
  out << value;
  return out.str();
}

// The one range check of a limit, whichever input it came from.
double checked_limit(const NumericCheck& check, double value, const std::string& text) {
  if (!std::isfinite(value) || value < 0)
    throw AcceptanceError(std::string("acceptance ") + check.name + ": '" + text + "' is not " +
                          range_text(check));
  if (value > check.highest)
    throw AcceptanceError(std::string("acceptance ") + check.name + ": " + text + " is not " +
                          range_text(check) + ", so no unit could pass it");
  return value;
}

double parse_limit(const NumericCheck& check, const std::string& text) {
  double value = 0;
  const char* last = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), last, value);
  if (text.empty() || ec != std::errc() || ptr != last)
    throw AcceptanceError(std::string("acceptance ") + check.name + ": '" + text + "' is not " +
                          range_text(check));
  return checked_limit(check, value, text);
}

// A list of `key=value` items or lines: a key given twice is refused, as in magcald's config,
// since which value was meant cannot be known.
void refuse_repeat(std::vector<std::string>& seen, const std::string& key) {
  if (std::find(seen.begin(), seen.end(), key) != seen.end())
    throw AcceptanceError("acceptance " + key + " is set twice");
  seen.push_back(key);
}

std::vector<std::string> checked_verdicts(const std::vector<std::string>& names) {
  if (names.empty()) throw AcceptanceError("acceptance verdicts: name at least one verdict");
  for (const std::string& name : names) {
    if (std::find(std::begin(kVerdictNames), std::end(kVerdictNames), name) ==
        std::end(kVerdictNames))
      throw AcceptanceError("acceptance verdicts: '" + name +
                            "' is not one of good, marginal, poor");
  }
  return names;
}

using cli::trim;

std::vector<std::string> split(const std::string& text, const std::string& separators) {
  std::vector<std::string> out;
  std::string current;
  for (char c : text) {
    if (separators.find(c) != std::string::npos) {
      out.push_back(trim(current));
      current.clear();
    } else {
      current.push_back(c);
    }
  }
  out.push_back(trim(current));
  return out;
}

}  // namespace

bool AcceptanceLimits::empty() const {
  for (const NumericCheck& check : kAcceptanceChecks)
    if ((this->*check.limit).has_value()) return false;
  return !verdicts.has_value();
}

bool limit_applies_to(const std::string& name, AcceptanceDocument document) {
  if (name == kVerdictsCheck) return document == kVerdictsDocument;
  for (const NumericCheck& check : kAcceptanceChecks) {
    if (name == check.name) return !check.only || *check.only == document;
  }
  return true;
}

void check_limits_apply(const AcceptanceLimits& limits, AcceptanceDocument document) {
  if (limits.verdicts && !limit_applies_to(kVerdictsCheck, document))
    throw AcceptanceError(std::string("acceptance ") + kVerdictsCheck +
                          " applies to fits only: a verification has no verdict (its "
                          "calibration's was judged at the fit)");
  for (const NumericCheck& check : kAcceptanceChecks) {
    if ((limits.*check.limit).has_value() && !limit_applies_to(check.name, document))
      throw AcceptanceError(std::string("acceptance ") + check.name +
                            " applies to verifications only: a fit's result has no stored "
                            "calibration to measure the samples against (use radius_std_max)");
  }
}

AcceptanceLimits limits_for(AcceptanceLimits limits, AcceptanceDocument document) {
  if (!limit_applies_to(kVerdictsCheck, document)) limits.verdicts.reset();
  for (const NumericCheck& check : kAcceptanceChecks) {
    if (!limit_applies_to(check.name, document)) (limits.*check.limit).reset();
  }
  return limits;
}

std::vector<std::string> acceptance_check_names() {
  std::vector<std::string> names;
  for (const NumericCheck& check : kAcceptanceChecks) names.emplace_back(check.name);
  names.emplace_back(kVerdictsCheck);
  return names;
}

void set_acceptance_limit(AcceptanceLimits& limits, const std::string& key,
                          const std::string& value) {
  if (key == kVerdictsCheck) {
    limits.verdicts = checked_verdicts(split(value, "|,"));
    return;
  }
  const NumericCheck* check = find_check(key);
  if (check == nullptr)
    throw AcceptanceError("unknown acceptance key '" + key + "' (known: " + known_keys() + ")");
  limits.*check->limit = parse_limit(*check, value);
}

void check_acceptance_limits(const AcceptanceLimits& limits) {
  for (const NumericCheck& check : kAcceptanceChecks) {
    if (check.upper == nullptr) continue;
    const std::optional<double>& lower = limits.*check.limit;
    const std::optional<double>& upper = limits.*check.upper;
    if (!lower || !upper || *lower <= *upper) continue;
    const NumericCheck* upper_check = nullptr;
    for (const NumericCheck& other : kAcceptanceChecks)
      if (other.limit == check.upper) upper_check = &other;
    throw AcceptanceError(std::string("acceptance ") + check.name + " " + number_text(*lower) +
                          " is above " + upper_check->name + " " + number_text(*upper) +
                          ", so no unit could pass both");
  }
}

AcceptanceLimits merge_acceptance_json(AcceptanceLimits base, const json& object) {
  if (!object.is_object()) throw AcceptanceError("acceptance must be a JSON object");
  for (const auto& [key, value] : object.items()) {
    if (key == kVerdictsCheck) {
      if (value.is_null()) {
        base.verdicts.reset();
        continue;
      }
      std::vector<std::string> names;
      if (value.is_array()) {
        for (const json& name : value) {
          if (!name.is_string())
            throw AcceptanceError("acceptance verdicts must be an array of strings");
          names.push_back(name.get<std::string>());
        }
      } else {
        throw AcceptanceError("acceptance verdicts must be an array of strings");
      }
      base.verdicts = checked_verdicts(names);
      continue;
    }
    const NumericCheck* check = find_check(key);
    if (check == nullptr)
      throw AcceptanceError("unknown acceptance key '" + key + "' (known: " + known_keys() + ")");
    if (value.is_null()) {
      (base.*check->limit).reset();
    } else if (value.is_number()) {
      base.*check->limit = checked_limit(*check, value.get<double>(), value.dump());
    } else {
      throw AcceptanceError("acceptance " + key + " must be " + range_text(*check) + " (or null)");
    }
  }
  check_acceptance_limits(base);
  return base;
}

AcceptanceLimits parse_acceptance_list(const std::string& text) {
  AcceptanceLimits limits;
  std::vector<std::string> seen;
  for (const std::string& item : split(text, ",")) {
    if (item.empty()) continue;
    const auto equals = item.find('=');
    if (equals == std::string::npos)
      throw AcceptanceError("acceptance: expected key=value, got '" + item + "'");
    const std::string key = trim(item.substr(0, equals));
    refuse_repeat(seen, key);
    set_acceptance_limit(limits, key, trim(item.substr(equals + 1)));
  }
  check_acceptance_limits(limits);
  return limits;
}

AcceptanceLimits parse_acceptance_text(const std::string& text) {
  AcceptanceLimits limits;
  std::istringstream in(text);
  const bool has_sections = text.find('[') != std::string::npos;
  bool in_acceptance = !has_sections;
  std::string line;
  std::vector<std::string> seen;
  for (int number = 1; std::getline(in, line); ++number) {
    const auto hash = line.find('#');
    const std::string content = trim(hash == std::string::npos ? line : line.substr(0, hash));
    if (content.empty()) continue;
    if (content.front() == '[') {
      in_acceptance = content == "[acceptance]";
      continue;
    }
    if (!in_acceptance) continue;
    const auto equals = content.find('=');
    try {
      if (equals == std::string::npos)
        throw AcceptanceError("expected 'key = value', got '" + content + "'");
      const std::string key = trim(content.substr(0, equals));
      refuse_repeat(seen, key);
      set_acceptance_limit(limits, key, trim(content.substr(equals + 1)));
    } catch (const AcceptanceError& error) {
      throw AcceptanceError("line " + std::to_string(number) + ": " + error.what());
    }
  }
  check_acceptance_limits(limits);
  return limits;
}

AcceptanceLimits default_verification_limits() {
  AcceptanceLimits limits;
  limits.residual_rms_max = fit::kResidualPoor;
  limits.radius_std_max = fit::kResidualPoor;
  return limits;
}

json acceptance_limits_json(const AcceptanceLimits& limits) {
  json out = json::object();
  for (const NumericCheck& check : kAcceptanceChecks)
    if (const auto& limit = limits.*check.limit) out[check.name] = *limit;
  if (limits.verdicts) out[kVerdictsCheck] = *limits.verdicts;
  return out;
}

json evaluate_acceptance(const json& result, const AcceptanceLimits& limits) {
  json checks = json::array();
  bool all_pass = true;
  for (const NumericCheck& check : kAcceptanceChecks) {
    const std::optional<double>& limit = limits.*check.limit;
    if (!limit) continue;
    Reading reading = check.read(result);
    if (reading.value && !std::isfinite(*reading.value)) {
      reading.value.reset();
      reading.reason = "not a finite number";
    }
    json row = {{"name", check.name}, {"limit", *limit}, {"unit", check.unit}};
    bool pass = false;
    if (reading.value) {
      row["value"] = *reading.value;
      pass =
          check.compare == Compare::at_most ? *reading.value <= *limit : *reading.value >= *limit;
    } else {
      row["value"] = nullptr;
      row["reason"] = reading.reason;
    }
    row["pass"] = pass;
    all_pass = all_pass && pass;
    checks.push_back(std::move(row));
  }
  // A result without a verdict fails the limit, as a numeric limit without its value does: a
  // limit left out of the checks would pass unseen (callers keep verdicts off a verification).
  if (limits.verdicts) {
    const json* verdict = find(result, {"quality", "verdict"});
    json row = {{"name", kVerdictsCheck}, {"limit", *limits.verdicts}, {"unit", nullptr}};
    bool pass = false;
    if (verdict != nullptr && verdict->is_string()) {
      row["value"] = *verdict;
      pass = std::find(limits.verdicts->begin(), limits.verdicts->end(),
                       verdict->get<std::string>()) != limits.verdicts->end();
    } else {
      row["value"] = nullptr;
      row["reason"] = "not in the result (verdicts applies to fits only)";
    }
    row["pass"] = pass;
    all_pass = all_pass && pass;
    checks.push_back(std::move(row));
  }
  // A field mismatch fails whatever the limits: the residuals then measure a unit mix-up.
  if (auto row = field_mismatch_check(result)) {
    all_pass = false;
    checks.push_back(std::move(*row));
  }
  return {{"pass", all_pass}, {"checks", std::move(checks)}};
}

AcceptanceLimits verification_limits(const AcceptanceLimits& given) {
  AcceptanceLimits limits = default_verification_limits();
  for (const NumericCheck& check : kAcceptanceChecks)
    if (const auto& limit = given.*check.limit) limits.*check.limit = *limit;
  limits.verdicts = given.verdicts;
  return limits;
}

json evaluate_verification_acceptance(const json& verification, const AcceptanceLimits& given) {
  // With a field mismatch the residuals measure the unit mix-up, which its own check names.
  if (verification.contains("field_mismatch")) return evaluate_acceptance(verification, given);
  json acceptance = evaluate_acceptance(verification, verification_limits(given));
  // The rows a station did not set, so a client can tell its own limits from these.
  for (json& row : acceptance["checks"]) {
    const NumericCheck* check = find_check(row["name"].get<std::string>());
    if (check != nullptr && !(given.*check->limit).has_value()) row["default"] = true;
  }
  if (given.empty()) acceptance["default_limits"] = true;
  return acceptance;
}

bool fails_default_limit(const json& acceptance) {
  const json* checks = find(acceptance, {"checks"});
  if (checks == nullptr || !checks->is_array()) return false;
  // Through find(), not json::value(): GCC 12 at -O2 calls the inlined value() of a bool a
  // potential null dereference (-Wnull-dereference, a false positive in nlohmann's header).
  const auto is = [](const json& row, const char* key, bool wanted) {
    const json* flag = find(row, {key});
    return flag != nullptr && flag->is_boolean() && flag->get<bool>() == wanted;
  };
  return std::any_of(checks->begin(), checks->end(), [&is](const json& row) {
    return is(row, "default", true) && is(row, "pass", false);
  });
}

}  // namespace magcal::report
