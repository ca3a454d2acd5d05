// DaemonService: what the HTTP layer (web::HttpServer) serves, backed by the SessionStore and the
// DeviceReader. Called from HTTP worker threads; a fit runs here, on a snapshot of the samples,
// so the I/O thread never waits for it.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <variant>

#include <filesystem>
#include "device_reader.hpp"
#include "device_routes.hpp"

#include "magcal/fit/fit.hpp"
#include "magcal/report/acceptance.hpp"
#include "magcal/report/fit_request.hpp"
#include "magcal/report/verification.hpp"
#include "magcal/units.hpp"
#include "magcal/web/service.hpp"
#include "result_hook.hpp"
#include "samples_reader.hpp"
#include "session_store.hpp"

namespace magcal::daemon {

using magcal::Unit;

class DaemonService final : public web::Service {
 public:
  DaemonService(SessionStore& store, const DeviceReader& device, bool auth_required);

  web::Reply start_session(const nlohmann::json& body) override;
  web::Reply stop_session() override;
  web::Reply fit(const nlohmann::json& body) override;
  // Applies a stored calibration ({"calibration": "<session id>"|"latest"}) unchanged to the
  // current session's samples, or those of {"session": "<id>"} (a second rotation), judged by
  // the acceptance limits.
  web::Reply verify(const nlohmann::json& body) override;
  web::Reply result(const std::optional<std::string>& format) override;
  web::Reply result_with(const std::string& id, const std::optional<std::string>& format,
                         const ExportParams& params) override;
  nlohmann::json status() override;
  web::Reply samples(std::size_t from) override;
  web::Reply session_samples(const std::string& id) override;
  web::Reply sessions() override;
  web::Reply session(const std::string& id) override;
  web::Reply session_result(const std::string& id,
                            const std::optional<std::string>& format) override;
  std::string metrics() override;
  // GET /results?since= (results_route.cpp).
  web::Reply results(const std::optional<std::string>& since) override;
  web::Reply device() override;
  web::Reply device_config(const nlohmann::json& body) override;
  web::Reply selftest() override;

  // The bridge's command routes; call before the server starts. Without: 501 for them.
  void set_device_routes(DeviceRoutes* routes) { device_routes_ = routes; }

  // The config's [acceptance] limits; at start and by a reload (the next request judges by them).
  void set_acceptance(report::AcceptanceLimits limits);
  // The fleet hook handed each stored fit and verification (ResultHook::configured says whether
  // one runs); call before the server starts. The hook must outlive the service.
  void set_result_hook(ResultHook* hook) { hook_ = hook; }

 private:
  // The current session's rows [from, …) as /samples sends them; `path` names the route in the
  // log. A session that stops being the newest mid-reply goes on from its samples.csv.
  web::Reply memory_samples(std::size_t from, const std::string& path);
  // Session `id`'s samples.csv, checked and placed at row `next`, for the rows [next, end)
  // memory_samples could not take from memory; nullopt, logged, when the file lacks some.
  std::optional<SessionStore::SamplesFile> rest_from_file(const std::string& id, std::size_t next,
                                                          std::size_t end, const std::string& path);
  // The unit to fit samples stored in `stored` in: the requested one (409 UNITS_UNAVAILABLE if
  // no factor leads there; its advice names an option only when the stored unit is the daemon's
  // own, not for session `session_id` stored in another), else the daemon's, else the stored one.
  std::optional<web::Reply> fit_units(const std::string& session_id, Unit stored,
                                      std::optional<Unit> requested, Unit& units) const;
  // The limits of a request for `document`: the config's that apply to it, overridden by the
  // body's "acceptance" (400 if bad, or if it asks for a limit `document` has no value for).
  std::optional<web::Reply> request_acceptance(const nlohmann::json& body,
                                               report::AcceptanceDocument document,
                                               report::AcceptanceLimits& limits) const;

  // POST /fit of `snapshot`, its session's samples, once the request is read.
  web::Reply fit_snapshot(const report::FitRequest& request, fit::FitOptions options,
                          const report::AcceptanceLimits& limits, FitSnapshot& snapshot);
  // A stored result and the session it belongs to.
  struct StoredResult {
    nlohmann::json result;
    std::string session_id;
  };
  // "latest" (the newest fit) or a session id -> its stored result; 404 NO_RESULT when there is
  // none, `none_yet` the message for "latest" without any fit (fit_inputs.cpp).
  std::variant<StoredResult, web::Reply> stored_result(const std::string& source,
                                                       const char* none_yet);
  // The prior a /fit body names (report::FitRequest::prior, a session id or "latest"; none when
  // nullopt): 404 for no such result, 422 for a result that is no prior for a fit of
  // `snapshot` in `units`: PRIOR_UNITS, or PRIOR_GAIN for counts of another gain
  // (fit_inputs.cpp).
  std::optional<web::Reply> request_prior(const std::optional<std::string>& source, Unit units,
                                          const FitSnapshot& snapshot,
                                          std::optional<report::StoredPrior>& prior,
                                          std::string& source_session);
  // Converts a session's samples to the unit of the calibration to apply (`result`'s "units");
  // 422 UNITS_MISMATCH when no factor relates the two (counts and a physical unit).
  std::optional<web::Reply> match_units(const nlohmann::json& result, FitSnapshot& snapshot) const;
  // Hands a stored fit or verification (`document`, as the reply gives it) to the hook, with
  // its kind and result_seq, as on-result/<result_seq>.json.
  void hand_to_hook(const nlohmann::json& document, const char* kind, std::uint64_t result_seq);
  // A reply's "not_saved": why a fit or verification of `session_id` is kept in memory only
  // (its directory was removed), so a client does not take it for stored.
  void note_not_saved(nlohmann::json& reply, const std::string& session_id);
  // session_id, label and the session's bridge, into a result or verification JSON.
  void add_session_identity(nlohmann::json& out, const std::string& session_id);

  SessionStore& store_;
  const DeviceReader& device_;
  const bool auth_required_;
  const std::chrono::steady_clock::time_point started_;
  mutable std::mutex acceptance_mutex_;
  report::AcceptanceLimits acceptance_;  // under acceptance_mutex_
  ResultHook* hook_ = nullptr;
  // Judged fits and verifications since start-up, by outcome (/metrics).
  std::atomic<std::uint64_t> acceptance_passed_{0};
  std::atomic<std::uint64_t> acceptance_failed_{0};
  DeviceRoutes* device_routes_ = nullptr;
};

// Reply for a stored result in the requested export format (400 for an unknown format).
// driver/external/orient (web/API.md) shape an autopilot export; a bad one is 400, a
// calibration the target would refuse 422 with the reason.
web::Reply export_reply(const nlohmann::json& result, const std::optional<std::string>& format,
                        const web::Service::ExportParams& params = {});

// 422 GAIN_MISMATCH when `result`, a calibration in counts, was fitted at another gain than
// `snapshot`'s counts were taken at (counts_gain.hpp); nullopt when either gain is unknown.
std::optional<web::Reply> match_gain(const nlohmann::json& result, const FitSnapshot& snapshot);

// Takes session `session_id`'s samples from unit `from` to `to` (fit_inputs.cpp). 422
// UNITS_MISMATCH when no factor relates the two (counts and a physical unit), 422
// SAMPLES_OUT_OF_RANGE, the samples unchanged, when a finite sample would leave the doubles
// (inf) in `to`: a fit must never be handed an infinity.
std::optional<web::Reply> convert_samples(std::vector<Eigen::Vector3d>& samples, Unit from, Unit to,
                                          const std::string& session_id);

}  // namespace magcal::daemon
