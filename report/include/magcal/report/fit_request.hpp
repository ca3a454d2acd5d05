// What a POST /fit body asks for, read once for both sides: magcald parses the request with it,
// `magcal run` checks its --fit-body with it before any session starts, so a body the daemon
// would refuse is refused under the option's name rather than after a whole rotation. No I/O.
#pragma once

#include <optional>
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

#include "magcal/fit/fit.hpp"
#include "magcal/units.hpp"

namespace magcal::report {

// Range of a target field magnitude (`field`, `magcal fit --field`), in the user's unit: K scales
// with 1/field, and outside this its entries leave what a float (the C export) or the result's
// 9 significant digits can carry.
inline constexpr double kMinTargetField = 1e-3;
inline constexpr double kMaxTargetField = 1e6;
bool valid_target_field(double field);
// What a target field must be, completing "field must be ...".
std::string target_field_rule();

// Why a model or a form is no option beside a prior, completing "... does not apply with a
// prior: ...": the prior's K is kept, so the result has the prior's model and form.
std::string prior_keeps_shape_reason();

// A body's fields; each nullopt when absent or null.
struct FitRequest {
  std::optional<fit::Model> model;
  std::optional<fit::Form> form;
  std::optional<double> field;
  std::optional<Unit> units;         // never Unit::unknown
  std::optional<std::string> prior;  // a session id or "latest"
  nlohmann::json acceptance;         // as given (null when absent): merged over the config's
};

// A body the route refuses (400); the message names the field and what it takes.
class FitRequestError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

// The request of a /fit body: null is the empty request. Throws FitRequestError for a body that
// is not an object, an unknown key (a typo must not silently mean the default), a bad value, or a
// model other than auto or a form beside a prior. The acceptance limits are read by acceptance.hpp,
// against the config's.
FitRequest parse_fit_request(const nlohmann::json& body);

}  // namespace magcal::report
