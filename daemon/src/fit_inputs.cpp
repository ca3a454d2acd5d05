// What a fit or a verification takes from the store besides the samples: the prior a request
// names, and the identity of the session (which unit, which bridge) written into its result.
#include "api_errors.hpp"
#include "counts_gain.hpp"
#include "daemon_service.hpp"
#include "device_identity.hpp"
#include "magcal/report/report.hpp"
#include "magcal/report/verification.hpp"

namespace magcal::daemon {

using nlohmann::json;
using web::error_reply;
using web::Reply;

std::variant<DaemonService::StoredResult, Reply> DaemonService::stored_result(
    const std::string& source, const char* none_yet) {
  std::optional<json> stored;
  std::string session_id = source;
  if (source == "latest") {
    stored = store_.latest_result();
    const json summary = store_.latest_result_summary();
    if (summary.is_object()) session_id = summary.value("session_id", std::string());
  } else {
    stored = store_.session_result(source);
  }
  if (!stored)
    return api_error(404, ApiError::no_result,
                     source == "latest" ? std::string(none_yet)
                                        : "session '" + source + "' has no fit (or is unknown)");
  return StoredResult{std::move(*stored), std::move(session_id)};
}

namespace {

// How to collect counts a calibration of `calibration`'s gain applies to.
std::string same_gain_advice(const CountsGain& calibration) {
  const std::string code = std::to_string(calibration.gain_code);
  return "set the bridge back to gain code " + code + " (POST /device/config {\"range\": " + code +
         "}) and collect a new session, or collect in uT (--units uT converts each frame by its "
         "own gain)";
}

}  // namespace

std::optional<Reply> DaemonService::request_prior(const std::optional<std::string>& source,
                                                  Unit units, const FitSnapshot& snapshot,
                                                  std::optional<report::StoredPrior>& prior,
                                                  std::string& source_session) {
  if (!source) return std::nullopt;
  auto stored = stored_result(*source, "no fit yet to use as the prior");
  if (auto* refused = std::get_if<Reply>(&stored)) return std::move(*refused);
  source_session = std::get<StoredResult>(stored).session_id;
  try {
    prior = report::prior_from_json(std::get<StoredResult>(stored).result);
  } catch (const std::invalid_argument& error) {
    return error_reply(422, report::to_string(report::InputRefusal::bad_prior),
                       "the prior's result: " + std::string(error.what()));
  }
  // K maps the unit it was fitted in: samples in another unit would fit a scaled field.
  if (prior->units != Unit::unknown && prior->units != units)
    return error_reply(422, report::to_string(report::InputRefusal::prior_units),
                       std::string("the prior was fitted in ") + to_string(prior->units) +
                           " and this fit is in " + to_string(units) + " (ask for \"units\": \"" +
                           to_string(prior->units) + "\")");
  const auto prior_gain = result_counts_gain(std::get<StoredResult>(stored).result);
  if (const auto why = counts_gain_mismatch(
          prior_gain, counts_gain(to_string(units), snapshot.chip, snapshot.gain_code),
          "the samples of session " + snapshot.session_id))
    return error_reply(422, report::to_string(report::InputRefusal::prior_gain),
                       "the prior (session " + source_session + "'s fit) was " + *why +
                           "; fit them without \"prior\", or " + same_gain_advice(*prior_gain));
  return std::nullopt;
}

std::optional<Reply> match_gain(const json& result, const FitSnapshot& snapshot) {
  const auto calibration = result_counts_gain(result);
  const auto why = counts_gain_mismatch(
      calibration, counts_gain(snapshot.units, snapshot.chip, snapshot.gain_code),
      "the samples of session " + snapshot.session_id);
  if (!why) return std::nullopt;
  return error_reply(
      422, report::to_string(report::InputRefusal::gain_mismatch),
      "the calibration was " + *why + "; verify them with a calibration fitted at gain code " +
          std::to_string(*snapshot.gain_code) + ", or " + same_gain_advice(*calibration));
}

std::optional<Reply> DaemonService::match_units(const json& result, FitSnapshot& snapshot) const {
  const Unit from = snapshot.unit_or(device_.sample_units());
  std::optional<Unit> to;
  if (result.contains("units") && result["units"].is_string())
    to = parse_unit(result["units"].get<std::string>());
  if (!to || *to == Unit::unknown || *to == from) return std::nullopt;
  return convert_samples(snapshot.samples, from, *to, snapshot.session_id);
}

std::optional<Reply> convert_samples(std::vector<Eigen::Vector3d>& samples, Unit from, Unit to,
                                     const std::string& session_id) {
  if (from == to) return std::nullopt;
  const auto factor = conversion_factor(from, to);
  if (!factor)
    return error_reply(422, report::to_string(report::InputRefusal::units_mismatch),
                       std::string("the calibration is in ") + to_string(to) +
                           " and the samples of session '" + session_id + "' in " +
                           to_string(from) + ", which cannot be converted");
  if (const auto i = first_unconvertible(samples, *factor))
    return error_reply(422, report::to_string(report::InputRefusal::samples_out_of_range),
                       "sample " + std::to_string(*i) + " of session '" + session_id +
                           "' is too large to convert from " + to_string(from) + " to " +
                           to_string(to) + " (it would be infinite)");
  for (auto& sample : samples) sample *= *factor;
  return std::nullopt;
}

void DaemonService::add_session_identity(json& out, const std::string& session_id) {
  out["session_id"] = session_id;
  const auto session = store_.session_json(session_id);
  if (session && session->contains("label") && (*session)["label"].is_string())
    out["label"] = (*session)["label"];
  if (session && session->contains("bridge") && (*session)["bridge"].is_object()) {
    out["bridge"] = (*session)["bridge"];  // as it was when the samples were collected
  } else {
    // A session saved before sessions recorded their bridge: the bridge of now, said so.
    out["bridge"] = device_identity_json(identify_device(device_.status().path, "/", "/"));
    out["bridge"]["note"] = "identified at the fit; the session did not record its bridge";
  }
}

}  // namespace magcal::daemon
