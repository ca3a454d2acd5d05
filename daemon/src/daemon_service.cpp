#include "daemon_service.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <sstream>
#include <variant>

#include "api_errors.hpp"
#include "body_numbers.hpp"
#include "device_identity.hpp"
#include "log.hpp"
#include "magcal/fit/fit.hpp"
#include "magcal/fit/verify.hpp"
#include "magcal/input/sample_file.hpp"
#include "magcal/report/fit_request.hpp"
#include "magcal/report/report.hpp"
#include "magcal/report/start_request.hpp"
#include "magcal/report/verification.hpp"
#include "magcal/units.hpp"
#include "magcal/web/prometheus.hpp"
#include "storage.hpp"

namespace magcal::daemon {

using magcal::conversion_factor;
using magcal::parse_unit;
using magcal::to_string;
using magcal::Unit;
using magcal::UnitInfo;
using nlohmann::json;
using web::error_reply;
using web::Reply;

namespace {

// The page's unit table: every unit of units.hpp but unknown, in its order (the page's choice of
// units follows it), with the symbol it shows and its size. Built once, sent in every /status.
const json& unit_table_json() {
  static const json table = [] {
    json rows = json::array();
    for (const UnitInfo& info : kUnits) {
      if (info.unit == Unit::unknown) continue;
      rows.push_back({{"name", info.name}, {"symbol", info.symbol}, {"per_gauss", info.per_gauss}});
    }
    return rows;
  }();
  return table;
}

// 409 SAMPLES_UNAVAILABLE: session `id`'s samples file does not hold its samples, `why`.
Reply samples_unavailable(const std::string& id, const std::string& why) {
  return api_error(409, ApiError::samples_unavailable,
                   "the samples of session '" + id + "' cannot be read: " + why);
}

// Rejects keys the endpoint does not know: a typo must not silently mean "default".
std::optional<Reply> unknown_key(const json& body, std::initializer_list<const char*> known) {
  for (const auto& [key, value] : body.items()) {
    bool found = false;
    for (const char* name : known) found = found || key == name;
    if (!found) return api_error(400, ApiError::bad_request, "unknown field '" + key + "'");
  }
  return std::nullopt;
}

bool positive_finite(const json& value) {
  return value.is_number() && std::isfinite(value.get<double>()) && value.get<double>() > 0;
}

}  // namespace

DaemonService::DaemonService(SessionStore& store, const DeviceReader& device, bool auth_required)
    : store_(store),
      device_(device),
      auth_required_(auth_required),
      started_(std::chrono::steady_clock::now()) {}

Reply DaemonService::start_session(const json& body) {
  StartRequest request;
  if (!body.is_null()) {
    if (!body.is_object())
      return api_error(400, ApiError::bad_request, "the body must be a JSON object");
    if (auto error =
            unknown_key(body, {"label", "max_samples", "duration_s", "auto_stop_coverage"}))
      return *error;
    if (body.contains("label") && !body["label"].is_null()) {
      if (!body["label"].is_string() || !report::valid_label(body["label"].get<std::string>()))
        return api_error(400, ApiError::bad_request, "label must be " + report::label_rule());
      request.label = body["label"].get<std::string>();
    }
    if (body.contains("max_samples") && !body["max_samples"].is_null()) {
      const json& value = body["max_samples"];
      if (!is_whole_number(value) || value.get<double>() < 1 || value.get<double>() > 100'000'000)
        return api_error(
            400, ApiError::bad_request,
            "max_samples must be a whole number from 1 to 100000000, not " + value.dump());
      request.max_samples = static_cast<std::uint64_t>(value.get<double>());
    }
    if (body.contains("duration_s") && !body["duration_s"].is_null()) {
      const json& value = body["duration_s"];
      if (!positive_finite(value) || value.get<double>() > report::kMaxSessionDurationS)
        return api_error(400, ApiError::bad_request,
                         "duration_s must be a number of seconds in (0, " +
                             std::to_string(static_cast<long>(report::kMaxSessionDurationS)) + "]");
      request.duration_s = value.get<double>();
    }
    if (body.contains("auto_stop_coverage") && !body["auto_stop_coverage"].is_null()) {
      const json& value = body["auto_stop_coverage"];
      if (!value.is_number() || !report::valid_auto_stop_coverage(value.get<double>()))
        return api_error(400, ApiError::bad_request,
                         "auto_stop_coverage must be " + report::auto_stop_coverage_rule());
      request.auto_stop_coverage = value.get<double>();
    }
  }
  // Which bridge, read when the session starts: the adapter could be swapped between sessions.
  request.bridge = device_identity_json(identify_device(device_.status().path, "/", "/"));
  const ChipInUse chip = device_.sample_chip();
  request.chip = protocol::to_string(chip.chip);
  request.chip_source = chip.source;
  request.units = to_string(device_.sample_units());
  auto session = store_.start(request);
  if (!session) {
    const json current = store_.current_session_json();
    return api_error(409, ApiError::already_collecting,
                     "session " + (current.is_object() ? current["id"].get<std::string>() : "?") +
                         " is collecting; POST /stop first");
  }
  // A self-test run before the start tested this unit: the session takes it.
  if (device_routes_) device_routes_->session_started(*session);
  return json_reply(201, std::move(*session));
}

Reply DaemonService::stop_session() {
  auto session = store_.stop();
  if (!session) return api_error(409, ApiError::not_collecting, "no session is collecting");
  return json_reply(200, std::move(*session));
}

std::optional<Reply> DaemonService::fit_units(const std::string& session_id, Unit stored,
                                              std::optional<Unit> requested, Unit& units) const {
  if (!requested) {
    // The daemon's unit, which the stored samples may lack (a session in counts).
    units = conversion_factor(stored, device_.sample_units()) ? device_.sample_units() : stored;
    return std::nullopt;
  }
  units = *requested;
  if (conversion_factor(stored, *requested)) return std::nullopt;
  const std::string wanted = to_string(*requested);
  std::string advice;
  if (stored != device_.sample_units()) {
    // Stored under another run or device, or the device is away (its format unknown): which
    // option made the unit is not known here, and none changes a stored session.
    advice = "session " + session_id + " was stored in " + to_string(stored) + " (" +
             protocol::units_option(protocol::Format::ascii) + " for ascii lines, " +
             protocol::units_option(protocol::Format::binary) +
             " for frames, when it was recorded), which no restart changes; a session recorded "
             "with that option set to " +
             wanted + " can be";
  } else {
    // The option output_units follows for this format: --units for frames, --input-units for
    // ascii lines, which only the user can say the unit of.
    const protocol::Format format = device_.sample_format();
    const std::string option = protocol::units_option(format);
    advice = format == protocol::Format::ascii
                 ? "the device sends ascii lines, in " + std::string(to_string(stored)) + " by " +
                       option + ": start magcald with " + option + " " + wanted +
                       " if they carry " + wanted
                 : "start magcald with " + option + " " + wanted;
  }
  return api_error(409, ApiError::units_unavailable,
                   std::string("the samples are stored in ") + to_string(stored) +
                       " and cannot be converted to " + wanted + " (" + advice + ")");
}

Reply DaemonService::fit(const json& body) {
  report::FitRequest request;
  try {
    request = report::parse_fit_request(body);
  } catch (const report::FitRequestError& error) {
    return api_error(400, ApiError::bad_request, error.what());
  }
  fit::FitOptions options;
  if (request.model) options.model = *request.model;
  if (request.form) options.form = *request.form;
  options.field = request.field;
  report::AcceptanceLimits limits;
  if (auto error = request_acceptance(body, report::AcceptanceDocument::fit, limits)) return *error;
  auto snapshot = store_.snapshot();
  if (!snapshot)
    return api_error(409, ApiError::no_session, "there is no session to fit; POST /start first");
  if (snapshot->unavailable)
    return samples_unavailable(snapshot->session_id, *snapshot->unavailable);
  Reply reply = fit_snapshot(request, options, limits, *snapshot);
  // GET /result says why the newest session has no fit rather than serve an older one's.
  if (reply.status != 200 && reply.body.contains("error"))
    store_.note_refused_fit(snapshot->session_id, reply.body["error"].value("code", ""),
                            reply.body["error"].value("message", ""));
  return reply;
}

Reply DaemonService::fit_snapshot(const report::FitRequest& request, fit::FitOptions options,
                                  const report::AcceptanceLimits& limits, FitSnapshot& snapshot) {
  const Unit stored_units = snapshot.unit_or(device_.sample_units());
  if (auto error = fit_units(snapshot.session_id, stored_units, request.units, options.units))
    return *error;
  std::optional<report::StoredPrior> prior;
  std::string prior_session;
  if (auto error = request_prior(request.prior, options.units, snapshot, prior, prior_session))
    return *error;
  if (auto refused =
          convert_samples(snapshot.samples, stored_units, options.units, snapshot.session_id))
    return *refused;
  const fit::FitOutcome outcome = prior
                                      ? fit::fit_with_prior(snapshot.samples, prior->prior, options)
                                      : fit::fit_calibration(snapshot.samples, options);
  if (!outcome.ok()) return json_reply(422, report::refusal_to_json(*outcome.refusal));
  report::ResultContext context;
  context.units = options.units;
  // The session's chip decides an export's frame: the device may have changed since.
  if (snapshot.chip.empty()) {
    const ChipInUse chip = device_.sample_chip();
    context.chip = protocol::to_string(chip.chip);
    context.chip_source = chip.source;
  } else {
    context.chip = snapshot.chip;
    context.chip_source = snapshot.chip_source;
  }
  context.gain_code = snapshot.gain_code;
  json result = report::result_to_json(*outcome.result, context);
  if (!limits.empty()) {
    result["acceptance"] = report::evaluate_acceptance(result, limits);
    ++(result["acceptance"]["pass"].get<bool>() ? acceptance_passed_ : acceptance_failed_);
  }
  if (prior) result["prior"] = {{"session_id", prior_session}};
  add_session_identity(result, snapshot.session_id);
  const std::uint64_t seq =
      store_.store_result(snapshot.session_id, result, fit::to_string(outcome.result->verdict));
  if (seq != 0) hand_to_hook(result, "fit", seq);
  note_not_saved(result, snapshot.session_id);
  return json_reply(200, std::move(result));
}

void DaemonService::set_acceptance(report::AcceptanceLimits limits) {
  const std::lock_guard lock(acceptance_mutex_);
  acceptance_ = std::move(limits);
}

std::optional<Reply> DaemonService::request_acceptance(const json& body,
                                                       report::AcceptanceDocument document,
                                                       report::AcceptanceLimits& limits) const {
  {
    const std::lock_guard lock(acceptance_mutex_);
    limits = report::limits_for(acceptance_, document);
  }
  if (!body.is_object() || !body.contains("acceptance") || body["acceptance"].is_null())
    return std::nullopt;
  try {
    // The request's own limits must all apply; the config's apply where they can.
    report::check_limits_apply(report::merge_acceptance_json({}, body["acceptance"]), document);
    limits = report::merge_acceptance_json(limits, body["acceptance"]);
  } catch (const report::AcceptanceError& error) {
    return api_error(400, ApiError::bad_request, error.what());
  }
  return std::nullopt;
}

void DaemonService::note_not_saved(json& reply, const std::string& session_id) {
  if (!store_.folder_removed(session_id)) return;
  reply["not_saved"] = "the directory of session " + session_id +
                       " was removed from the state dir, which deletes the session: this is "
                       "kept in memory only, until magcald restarts";
}

void DaemonService::hand_to_hook(const json& document, const char* kind, std::uint64_t result_seq) {
  if (hook_ == nullptr) return;
  json file = document;
  file["kind"] = kind;
  file["result_seq"] = result_seq;
  hook_->submit(std::to_string(result_seq) + ".json", file.dump(2) + "\n");
}

Reply DaemonService::verify(const json& body) {
  if (!body.is_object())
    return api_error(400, ApiError::bad_request,
                     R"(the body must be a JSON object, e.g. {"calibration": "latest"})");
  if (auto error = unknown_key(body, {"calibration", "acceptance", "session"})) return *error;
  if (body.contains("session") && !body["session"].is_null() && !body["session"].is_string())
    return api_error(400, ApiError::bad_request,
                     "session must be the id of the session to verify (default: the current)");
  if (!body.contains("calibration") || !body["calibration"].is_string())
    return api_error(400, ApiError::bad_request,
                     "calibration must be a session id or \"latest\" (the newest fit)");
  report::AcceptanceLimits limits;
  if (auto error = request_acceptance(body, report::AcceptanceDocument::verification, limits))
    return *error;
  auto found = stored_result(body["calibration"].get<std::string>(), "no fit yet; POST /fit first");
  if (auto* refused = std::get_if<Reply>(&found)) return std::move(*refused);
  const auto& [stored, source_session] = std::get<StoredResult>(found);
  report::AppliedCalibration calibration;
  try {
    calibration = report::calibration_from_json(stored);
  } catch (const std::invalid_argument& error) {
    return error_reply(422, report::to_string(report::InputRefusal::bad_calibration), error.what());
  }
  std::optional<FitSnapshot> snapshot;
  if (body.contains("session") && body["session"].is_string()) {
    const std::string id = body["session"].get<std::string>();
    if (!store_.session_json(id))
      return api_error(404, ApiError::no_such_session, "no session '" + id + "'");
    auto loaded = store_.session_samples(id);
    if (const auto* why = std::get_if<std::string>(&loaded)) return samples_unavailable(id, *why);
    snapshot = std::move(std::get<FitSnapshot>(loaded));
  } else {
    snapshot = store_.snapshot();
    if (!snapshot)
      return api_error(409, ApiError::no_session,
                       "there is no session to verify; POST /start first");
    if (snapshot->unavailable)
      return samples_unavailable(snapshot->session_id, *snapshot->unavailable);
  }
  if (auto error = match_units(stored, *snapshot)) return *error;
  if (auto error = match_gain(stored, *snapshot)) return *error;
  const fit::VerificationOutcome outcome = fit::verify_calibration(
      snapshot->samples, calibration.K, calibration.b, calibration.target_field);
  if (!outcome.ok()) return json_reply(422, report::verification_refusal_to_json(*outcome.refusal));
  json verification = report::verification_to_json(*outcome.result, stored);
  verification["session_id"] = snapshot->session_id;
  verification["calibration_source"] = {{"session_id", source_session}};
  add_session_identity(verification, snapshot->session_id);
  // Always judged, by magcal verify's default limits with these over them: a hook reading
  // .acceptance.pass must not miss another unit's calibration or a unit mix-up, whatever limits
  // a station sets.
  verification["acceptance"] = report::evaluate_verification_acceptance(verification, limits);
  ++(verification["acceptance"]["pass"].get<bool>() ? acceptance_passed_ : acceptance_failed_);
  const std::uint64_t seq = store_.store_verification(snapshot->session_id, verification);
  if (seq != 0) hand_to_hook(verification, "verification", seq);
  note_not_saved(verification, snapshot->session_id);
  return json_reply(200, std::move(verification));
}

Reply export_reply(const json& result, const std::optional<std::string>& format,
                   const web::Service::ExportParams& params) {
  report::ExportOptions options;
  options.caller = report::ExportCaller::daemon;  // a refusal's advice: magcald's options
  for (const auto& [name, value] : params) {
    try {
      if (!report::set_export_option(options, name, value))
        return api_error(400, ApiError::bad_request, "'" + name + "' is not an export option");
    } catch (const std::invalid_argument& error) {
      return api_error(400, ApiError::bad_request, error.what());
    }
  }
  const auto export_format = format ? report::parse_export_format(*format) : std::nullopt;
  if (format && !export_format)
    return api_error(400, ApiError::bad_format,
                     "format must be one of " + report::export_format_names());
  // An option the reply would not use is refused, not dropped: `?driver=qmc5883l` without a
  // format, or with format=c, would otherwise answer as if the driver had been taken.
  // No format is the JSON, which takes none (value_or: GCC 12 warns of a deref here).
  const bool takes_options =
      report::export_takes_options(export_format.value_or(report::ExportFormat::json));
  if (!params.empty() && !takes_options) {
    std::string names;
    for (const auto& [name, value] : params) names += (names.empty() ? "" : ", ") + name;
    const std::string formats = report::export_formats_taking_options();
    return api_error(400, ApiError::bad_request,
                     names + (params.size() == 1 ? " is an option" : " are options") + " of the " +
                         formats + " exports only; " +
                         (format ? "format=" + *format + " takes none"
                                 : "without format=, the reply is the result JSON"));
  }
  if (!export_format || *export_format == report::ExportFormat::json)
    return json_reply(200, result);
  if (const std::string why = report::export_options_problem(*export_format, options); !why.empty())
    return api_error(400, ApiError::bad_request, why);
  Reply reply;
  try {
    reply.text = report::render_export(result, *export_format, options);
  } catch (const report::ExportRefused& refused) {
    return error_reply(422, refused.code(), refused.what());
  }
  reply.content_type = *export_format == report::ExportFormat::c ? "text/x-c; charset=utf-8"
                                                                 : "text/plain; charset=utf-8";
  return reply;
}

// GET /result when the newest session has no fit: which session that is, why, and where an
// older session's fit is, rather than that fit (it calibrates another unit).
namespace {
Reply no_newest_result(const SessionStore::NewestResult& newest) {
  if (newest.session_id.empty())
    return api_error(404, ApiError::no_result, "no fit yet; POST /start, then POST /fit");
  std::string message = "the newest session, " + newest.session_id + ", has no fit";
  if (newest.refused)
    message += ": its last fit was refused (" + newest.refused->first + ": " +
               newest.refused->second + ")";
  else
    message += newest.collecting ? " yet (it is collecting); POST /fit fits what has arrived"
                                 : " yet; POST /fit first";
  if (!newest.older_fitted.empty())
    message += "; GET /sessions/" + newest.older_fitted + "/result serves the older session " +
               newest.older_fitted + "'s fit";
  return api_error(404, ApiError::no_result, message);
}
}  // namespace

Reply DaemonService::result_with(const std::string& id, const std::optional<std::string>& format,
                                 const ExportParams& params) {
  std::optional<json> stored;
  if (id.empty()) {
    auto newest = store_.newest_result();
    if (!newest.result) return no_newest_result(newest);
    stored = std::move(newest.result);
  } else {
    if (!store_.session_json(id))
      return api_error(404, ApiError::no_such_session, "no session '" + id + "'");
    stored = store_.session_result(id);
    if (!stored) return api_error(404, ApiError::no_result, "session '" + id + "' has no fit yet");
  }
  return export_reply(*stored, format, params);
}

Reply DaemonService::result(const std::optional<std::string>& format) {
  return result_with({}, format, {});
}

json DaemonService::status() {
  const DeviceStatus device = device_.status();
  json counters = json::object();
  for (const auto& field : protocol::kCounterFields)
    counters[field.name] = device.counters.*field.member;
  const double uptime =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count();
  json store = store_.status_json();  // one snapshot: state and session.state agree
  const auto no_commands =
      device_routes_ ? device_routes_->commands_unavailable_reason() : std::nullopt;
  json acceptance;
  {
    const std::lock_guard lock(acceptance_mutex_);
    acceptance = report::acceptance_limits_json(acceptance_);
  }
  return {
      {"state", std::move(store["state"])},
      {"version", MAGCAL_VERSION},
      {"uptime_s", std::round(uptime * 10) / 10},
      // The unit of /samples, /fit's default and the live fit: the page labels its units by it.
      {"units", to_string(device_.sample_units())},
      // What the page converts and names its figures by, from the tables the code uses.
      {"unit_table", unit_table_json()},
      {"earth_field_ut",
       {{"min", fit::kEarthFieldMicrotesla.min_ut}, {"max", fit::kEarthFieldMicrotesla.max_ut}}},
      {"device",
       {{"path", device.path},
        {"connected", device.connected},
        {"format", device.format},
        {"chip", device.chip},
        {"last_frame_age_s", device.last_frame_age_s
                                 ? json(std::round(*device.last_frame_age_s * 1000) / 1000)
                                 : json(nullptr)},
        {"stale", device.stale},
        {"reconnects", device.reconnects},
        {"sensor", to_string(device.sensor)},
        {"bridge",
         device_routes_ ? device_routes_->status_json(no_commands.has_value()) : json(nullptr)},
        {"commands_unavailable", no_commands ? json(*no_commands) : json(nullptr)},
        {"self_test", device_routes_ ? device_routes_->self_test_status_json()
                                     : json{{"running", false}, {"latest", nullptr}}},
        {"error", device.error ? json(*device.error) : json(nullptr)}}},
      {"session", std::move(store["session"])},
      {"counters", counters},
      {"storage", std::move(store["storage"])},
      {"latest_result", std::move(store["latest_result"])},
      {"fit_refusal", std::move(store["fit_refusal"])},
      // From the store's snapshot: session.coverage and live_fit.coverage are read together.
      {"live_fit", std::move(store["live_fit"])},
      {"auth_required", auth_required_},
      // The config's limits a fit is judged by: the page holds "ready to stop" to coverage_min.
      {"acceptance_limits", std::move(acceptance)},
  };
}

namespace {

// The lines before /samples' rows. The header names the session's unit, "x_uT,y_uT,z_uT", as
// its samples.csv does: a session stored under another --units keeps its own. A comment line
// before it names the chip, so an offline export of the file writes its frame, and says who
// named it unless the device did ("(configured)" for --chip, "(default)" for nobody).
std::string samples_reply_header(const std::string& chip, ChipSource chip_source,
                                 const std::string& units) {
  return (chip.empty() ? "" : input::chip_comment_line(chip, chip_source)) +
         storage::samples_header(units);
}

// The next sample of `file` as the check pass counted it (a header or malformed line is passed
// over, as it was there); false at the file's end, a torn line or a read error.
bool next_file_sample(storage::SamplesReader& file, Eigen::Vector3d& sample) {
  for (;;) {
    switch (file.next(sample)) {
      case storage::SamplesReader::Line::sample:
        return true;
      case storage::SamplesReader::Line::header:
      case storage::SamplesReader::Line::bad:
        break;
      case storage::SamplesReader::Line::torn:
      case storage::SamplesReader::Line::end:
      case storage::SamplesReader::Line::error:
        return false;
    }
  }
}

// Up to kFileSliceSamples (or, sent as the file holds them, kFileSliceBytes) of the `left` rows
// still to send, from `found`'s file into `piece`. False, logged, when the file no longer holds
// them: the reply is then cut (no final chunk), never shorter.
constexpr std::size_t kFileSliceSamples = 8192;
constexpr std::size_t kFileSliceBytes = std::size_t{256} << 10;
bool file_rows(SessionStore::SamplesFile& found, std::size_t& left, std::string& piece,
               const std::string& path) {
  storage::SamplesReader& file = *found.file;
  const auto unsent = [&](const std::string& why) {
    log::warning("GET " + path + " cut short with " + std::to_string(left) +
                 " of its samples unsent: " + file.error().value_or(why));
    return false;
  };
  if (left == 0) {  // the final chunk is next: only if every row came from one version
    if (const auto why = file.changed()) {
      log::warning("GET " + path + " cut short at its end: " + *why);
      return false;
    }
    return true;
  }
  if (auto& rows = found.rows) {
    // Checked line by line before the reply, and unchanged since unless changed() says so at
    // the end: its bytes are its rows, in pieces that may end inside a line.
    const std::size_t size = std::min(rows->end - rows->begin, kFileSliceBytes);
    if (size == 0 || !file.read_at(rows->begin, size, piece))
      return unsent("its samples.csv is shorter than when it was checked");
    rows->begin += size;
    const auto lines = static_cast<std::size_t>(std::count(piece.begin(), piece.end(), '\n'));
    left -= std::min(left, lines);
    return true;
  }
  piece.reserve(std::min(left, kFileSliceSamples) * 24);
  Eigen::Vector3d sample;
  for (std::size_t made = 0; left > 0 && made < kFileSliceSamples; ++made, --left) {
    if (!next_file_sample(file, sample)) return unsent("its samples.csv changed while it was sent");
    storage::append_sample_line(piece, sample);
  }
  return true;
}

}  // namespace

Reply DaemonService::samples(std::size_t from) {
  return memory_samples(from, "/samples");
}

Reply DaemonService::memory_samples(std::size_t from, const std::string& path) {
  const auto extent = store_.sample_extent();
  if (!extent) return api_error(404, ApiError::no_session, "there is no session yet");
  if (extent->unavailable) return samples_unavailable(extent->session_id, *extent->unavailable);
  // The rows are those the session held when the request came; a collecting session's later
  // samples are for the next request, from X-Magcal-Samples-Next on.
  const std::size_t end = extent->samples;
  std::string header = samples_reply_header(extent->chip, extent->chip_source, extent->units);
  Reply reply;
  reply.content_type = "text/csv; charset=utf-8";
  reply.headers = {{"X-Magcal-Session", extent->session_id},
                   {"X-Magcal-Samples-Next", std::to_string(end)}};
  // Copied and formatted a slice at a time, so a reply holds ~0.4 MB whatever the session's size.
  constexpr std::size_t kSliceSamples = 8192;
  reply.stream = [this, id = extent->session_id, next = std::min(from, end), end, path,
                  header = std::move(header),
                  file = std::optional<SessionStore::SamplesFile>()](std::string& piece) mutable {
    piece.clear();
    if (!header.empty()) {
      piece.swap(header);  // the header goes alone, so an empty range is the header only
      return true;
    }
    // Empty: the body is complete; from a file, once file_rows found it unchanged.
    if (next >= end && !file) return true;
    if (!file) {
      const auto slice = store_.copy_samples(next, std::min(next + kSliceSamples, end));
      if (slice && slice->session_id == id && !slice->samples.empty()) {
        piece.reserve(slice->samples.size() * 24);
        for (const auto& sample : slice->samples) storage::append_sample_line(piece, sample);
        next += slice->samples.size();
        return true;
      }
      // Another session started meanwhile and memory holds its rows now. The stop wrote this
      // one's to its samples.csv (a disk error may keep some pending: refused below), so the
      // rest comes from there rather than being kept in memory beside the next session's.
      file = rest_from_file(id, next, end, path);
      if (!file) return false;
    }
    std::size_t left = end - next;
    const bool more = file_rows(*file, left, piece, path);
    next = end - left;
    return more;
  };
  return reply;
}

std::optional<SessionStore::SamplesFile> DaemonService::rest_from_file(const std::string& id,
                                                                       std::size_t next,
                                                                       std::size_t end,
                                                                       const std::string& path) {
  const auto cut = [&](const std::string& why) -> std::optional<SessionStore::SamplesFile> {
    log::warning("GET " + path + " cut short with " + std::to_string(end - next) +
                 " of its samples unsent: session '" + id + "' is no longer the newest and " + why);
    return std::nullopt;
  };
  auto checked = store_.session_samples_file(id, next, end);
  if (const auto* why = std::get_if<std::string>(&checked)) return cut(*why);
  SessionStore::SamplesFile& found = std::get<SessionStore::SamplesFile>(checked);
  if (!found.file) return cut("its samples in memory changed");
  if (found.samples < end)
    return cut("its samples.csv holds " + std::to_string(found.samples) + " of the " +
               std::to_string(end) + " samples announced");
  Eigen::Vector3d sample;  // the rows to parse again start at the file's first
  for (std::size_t skipped = 0; !found.rows && skipped < next; ++skipped)
    if (!next_file_sample(*found.file, sample))
      return cut(found.file->error().value_or("its samples.csv changed while it was read"));
  log::info("GET " + path + ": session '" + id + "' is no longer the newest; its samples from " +
            std::to_string(next) + " on are sent from its samples.csv");
  return found;
}

Reply DaemonService::session_samples(const std::string& id) {
  if (!store_.session_json(id))
    return api_error(404, ApiError::no_such_session, "no session '" + id + "'");
  const std::string path = "/sessions/" + id + "/samples";
  // The newest session is in memory: served as /samples serves it, a slice at a time.
  // Unless they were not all there at start-up: then its file, checked as an older one's.
  if (const auto extent = store_.sample_extent();
      extent && extent->session_id == id && !extent->unavailable)
    return memory_samples(0, path);
  auto checked = store_.session_samples_file(id);
  if (const auto* why = std::get_if<std::string>(&checked)) return samples_unavailable(id, *why);
  SessionStore::SamplesFile& found = std::get<SessionStore::SamplesFile>(checked);
  if (!found.file) return memory_samples(0, path);  // it is the current session
  Reply reply;
  reply.content_type = "text/csv; charset=utf-8";
  reply.headers = {{"X-Magcal-Session", id},
                   {"X-Magcal-Samples-Next", std::to_string(found.samples)}};
  // The file was read through before the first byte, so a cut one is refused with 409; the
  // rows are then the bytes that check parsed, read a slice at a time, so a reply holds one
  // slice whatever the file's length. A file that no longer holds them (cut, rewritten in place)
  // cuts the reply short: the client sees no final chunk, never a shorter CSV.
  // Taken before `found` moves: a lambda's captures are made in no set order.
  std::string header = samples_reply_header(found.chip, found.chip_source, found.units);
  const std::size_t rows = found.samples;
  reply.stream = [left = rows, header = std::move(header), found = std::move(found),
                  path](std::string& piece) mutable {
    piece.clear();
    if (!header.empty()) {
      piece.swap(header);
      return true;
    }
    return file_rows(found, left, piece, path);  // an empty piece, once every row is out, ends it
  };
  return reply;
}

Reply DaemonService::sessions() {
  return json_reply(200, store_.sessions_json());
}

Reply DaemonService::session(const std::string& id) {
  auto session = store_.session_json(id);
  if (!session) return api_error(404, ApiError::no_such_session, "no session '" + id + "'");
  return json_reply(200, std::move(*session));
}

Reply DaemonService::session_result(const std::string& id,
                                    const std::optional<std::string>& format) {
  if (!store_.session_json(id))
    return api_error(404, ApiError::no_such_session, "no session '" + id + "'");
  const auto result = store_.session_result(id);
  if (!result) return api_error(404, ApiError::no_result, "session '" + id + "' has no fit yet");
  return export_reply(*result, format);
}

Reply DaemonService::device() {
  return device_routes_ ? device_routes_->device() : web::Service::device();
}
Reply DaemonService::device_config(const json& body) {
  return device_routes_ ? device_routes_->configure(body) : web::Service::device_config(body);
}
Reply DaemonService::selftest() {
  return device_routes_ ? device_routes_->self_test() : web::Service::selftest();
}

namespace {

// What one scrape reads, taken once so every row sees the same moment.
struct MetricInputs {
  const DeviceStatus& device;
  const StoreFigures& store;
  const ResultHookFigures& hook;
  std::uint64_t acceptance_passed;
  std::uint64_t acceptance_failed;
  double uptime_s;
};

// A count, or a measure in seconds: each written as the stream writes its type ("400", "-1",
// "0.0133"), as /metrics always has.
using MetricValue = std::variant<std::uint64_t, double>;

// When a row is shown: the hook's only while a hook is configured, or once one left figures.
enum class MetricShown { always, with_hook };

struct MetricRow {
  const char* name;  // after "magcal_"
  const char* type;  // "counter" or "gauge"
  const char* help;
  MetricValue (*value)(const MetricInputs&);
  MetricShown shown = MetricShown::always;
};

std::uint64_t flag(bool on) {
  return on ? 1 : 0;
}

// The daemon's metrics after the decoder counters (protocol::kCounterFields), one row each, in
// the order /metrics writes them.
const MetricRow kMetrics[] = {
    {"device_connected", "gauge", "1 when the device is open.",
     [](const MetricInputs& in) -> MetricValue { return flag(in.device.connected); }},
    {"device_stale", "gauge",
     "1 when connected but no reading (without a sensor: no heartbeat) for --stale-after.",
     [](const MetricInputs& in) -> MetricValue { return flag(in.device.stale); }},
    {"device_no_sensor", "gauge",
     "1 while the bridge sends heartbeats in place of readings: alive, no sensor answers it.",
     [](const MetricInputs& in) -> MetricValue {
       return flag(in.device.connected && in.device.sensor == SensorState::none);
     }},
    {"device_reconnects_total", "counter", "Reopens of the device after a disconnect.",
     [](const MetricInputs& in) -> MetricValue { return in.device.reconnects; }},
    {"last_frame_age_seconds", "gauge", "Seconds since the last sample (-1 before any).",
     [](const MetricInputs& in) -> MetricValue {
       return in.device.last_frame_age_s.value_or(-1.0);
     }},
    {"session_collecting", "gauge", "1 while a session is collecting.",
     [](const MetricInputs& in) -> MetricValue { return flag(in.store.collecting); }},
    {"session_samples", "gauge", "Samples of the current (or latest) session.",
     [](const MetricInputs& in) -> MetricValue { return in.store.session_samples; }},
    {"samples_total", "counter", "Samples collected into sessions since start-up.",
     [](const MetricInputs& in) -> MetricValue { return in.store.samples_total; }},
    {"sessions", "gauge", "Sessions known (history).",
     [](const MetricInputs& in) -> MetricValue { return std::uint64_t{in.store.sessions}; }},
    {"result_seq", "counter", "Fits and verifications stored (grows with each).",
     [](const MetricInputs& in) -> MetricValue { return in.store.result_seq; }},
    {"storage_ok", "gauge", "1 when the last write to the state dir succeeded.",
     [](const MetricInputs& in) -> MetricValue { return flag(in.store.storage_ok); }},
    {"torn_lines_dropped_total", "counter", "Unterminated last sample lines dropped at start-up.",
     [](const MetricInputs& in) -> MetricValue { return in.store.torn_lines_dropped; }},
    {"files_set_aside_total", "counter", "Damaged state files renamed *.corrupt-*.",
     [](const MetricInputs& in) -> MetricValue { return std::uint64_t{in.store.files_set_aside}; }},
    {"samples_files_rewritten_total", "counter",
     "Samples files deleted under the daemon and rewritten from memory.",
     [](const MetricInputs& in) -> MetricValue {
       return std::uint64_t{in.store.samples_files_rewritten};
     }},
    {"acceptance_passed_total", "counter", "Fits and verifications that passed their limits.",
     [](const MetricInputs& in) -> MetricValue { return in.acceptance_passed; }},
    {"acceptance_failed_total", "counter", "Fits and verifications that failed their limits.",
     [](const MetricInputs& in) -> MetricValue { return in.acceptance_failed; }},
    {"result_hook_runs_total", "counter", "Runs of the on_result hook.",
     [](const MetricInputs& in) -> MetricValue { return in.hook.runs; }, MetricShown::with_hook},
    {"result_hook_failures_total", "counter",
     "on_result runs that failed (non-zero exit, signal, timeout, not started).",
     [](const MetricInputs& in) -> MetricValue { return in.hook.failures; },
     MetricShown::with_hook},
    {"result_hook_timeouts_total", "counter", "on_result runs killed at the timeout.",
     [](const MetricInputs& in) -> MetricValue { return in.hook.timeouts; },
     MetricShown::with_hook},
    {"result_hook_dropped_total", "counter", "Results not handed to a hook far behind.",
     [](const MetricInputs& in) -> MetricValue { return in.hook.dropped; }, MetricShown::with_hook},
    {"result_hook_unsent_total", "counter",
     "Results queued or running when magcald stopped or a reload removed the hook.",
     [](const MetricInputs& in) -> MetricValue { return in.hook.unsent; }, MetricShown::with_hook},
    {"uptime_seconds", "gauge", "Seconds since start-up.",
     [](const MetricInputs& in) -> MetricValue { return in.uptime_s; }},
};

}  // namespace

std::string DaemonService::metrics() {
  const DeviceStatus device = device_.status();
  const StoreFigures figures = store_.figures();
  const ResultHookFigures hook = hook_ != nullptr ? hook_->figures() : ResultHookFigures{};
  const MetricInputs inputs{
      device,
      figures,
      hook,
      acceptance_passed_.load(),
      acceptance_failed_.load(),
      std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count()};
  // Still shown after a reload removed the hook, so the results it left unsent are seen.
  const bool hook_shown =
      hook_ != nullptr && (hook_->configured() || hook.runs + hook.dropped + hook.unsent > 0);
  web::PrometheusText out;
  for (const auto& field : protocol::kCounterFields)
    out.metric(std::string(field.name) + "_total", "counter", field.help,
               device.counters.*field.member);
  for (const MetricRow& row : kMetrics) {
    if (row.shown == MetricShown::with_hook && !hook_shown) continue;
    std::visit([&](auto value) { out.metric(row.name, row.type, row.help, value); },
               row.value(inputs));
  }
  return out.str();
}

}  // namespace magcal::daemon
