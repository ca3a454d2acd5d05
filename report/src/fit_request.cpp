#include "magcal/report/fit_request.hpp"

#include <cmath>

namespace magcal::report {

using nlohmann::json;

namespace {

// The keys a /fit body takes, each read below.
constexpr const char* kFitKeys[] = {"model", "form", "field", "units", "acceptance", "prior"};

bool given(const json& body, const char* key) {
  return body.contains(key) && !body[key].is_null();
}

std::optional<std::string> string_of(const json& value) {
  if (!value.is_string()) return std::nullopt;
  return value.get<std::string>();
}

}  // namespace

bool valid_target_field(double field) {
  return std::isfinite(field) && field >= kMinTargetField && field <= kMaxTargetField;
}

std::string target_field_rule() {
  return "a number from 0.001 to 1000000";
}

std::string prior_keeps_shape_reason() {
  return "the prior's K is kept and only b and the field scale are fitted, so the result has the "
         "prior's model and form";
}

FitRequest parse_fit_request(const json& body) {
  FitRequest request;
  if (body.is_null()) return request;
  if (!body.is_object()) throw FitRequestError("the body must be a JSON object");
  for (const auto& [key, value] : body.items()) {
    bool known = false;
    for (const char* name : kFitKeys) known = known || key == name;
    if (!known) throw FitRequestError("unknown field '" + key + "'");
  }
  if (given(body, "units")) {
    const auto text = string_of(body["units"]);
    const auto units = text ? parse_unit(*text) : std::nullopt;
    if (!units || *units == Unit::unknown)
      throw FitRequestError("units must be one of " + unit_names());
    request.units = *units;
  }
  if (given(body, "model")) {
    const auto text = string_of(body["model"]);
    request.model = text ? fit::parse_model(*text) : std::nullopt;
    if (!request.model) throw FitRequestError("model must be one of " + fit::model_names());
  }
  if (given(body, "form")) {
    const auto text = string_of(body["form"]);
    request.form = text ? fit::parse_form(*text) : std::nullopt;
    if (!request.form) throw FitRequestError("form must be one of " + fit::form_names());
  }
  if (given(body, "field")) {
    if (!body["field"].is_number() || !valid_target_field(body["field"].get<double>()))
      throw FitRequestError("field must be " + target_field_rule());
    request.field = body["field"].get<double>();
  }
  if (given(body, "prior")) {
    request.prior = string_of(body["prior"]);
    if (!request.prior)
      throw FitRequestError("prior must be a session id or \"latest\" (the newest fit)");
    // "auto" asks for what a prior does anyway: the model chosen for the samples.
    const bool model_decided = request.model && *request.model != fit::Model::automatic;
    for (const char* key : {"model", "form"})
      if (std::string(key) == "model" ? model_decided : given(body, key))
        throw FitRequestError(std::string(key) +
                              " does not apply with a prior: " + prior_keeps_shape_reason());
  }
  if (body.contains("acceptance")) request.acceptance = body["acceptance"];
  return request;
}

}  // namespace magcal::report
