#include "live_fit.hpp"

#include <exception>
#include <string>

#include "log.hpp"
#include "magcal/fit/fit.hpp"
#include "magcal/report/report.hpp"
#include "utc_time.hpp"

namespace magcal::daemon {

LiveFit::LiveFit(SessionStore& store, const DeviceReader& device, std::chrono::milliseconds period)
    : store_(store), device_(device), period_(period), thread_([this] { run(); }) {}

LiveFit::~LiveFit() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
  thread_.join();
}

void LiveFit::run() {
  std::unique_lock lock(mutex_);
  while (!wake_.wait_for(lock, period_, [this] { return stopping_; })) {
    lock.unlock();
    try {
      fit_once();
    } catch (const std::exception& error) {
      // A live fit is advice: a failure is logged and the next period tries again.
      log::warning(std::string("live fit failed: ") + error.what());
    }
    lock.lock();
  }
}

namespace {

nlohmann::json check_json(const fit::QualityCheck& check) {
  return {{"code", fit::to_string(check.code)},
          {"value", check.value},
          {"marginal", check.marginal},
          {"poor", check.poor ? nlohmann::json(*check.poor) : nlohmann::json(nullptr)},
          {"smaller_is_worse", check.smaller_is_worse},
          {"pass", check.pass}};
}

}  // namespace

void LiveFit::fit_once() {
  if (store_.state() != SessionState::collecting) return;
  auto snapshot = store_.snapshot();
  if (!snapshot || snapshot->samples.size() < kMinSamples) return;
  if (snapshot->session_id == fitted_session_ && snapshot->samples.size() == fitted_samples_)
    return;  // nothing new since the last fit
  fitted_session_ = snapshot->session_id;
  fitted_samples_ = snapshot->samples.size();

  fit::FitOptions options;  // the defaults of POST /fit: auto model, symmetric, unit sphere
  options.units = snapshot->unit_or(device_.sample_units());
  const auto started = std::chrono::steady_clock::now();
  const fit::FitOutcome outcome = fit::fit_calibration(snapshot->samples, options);
  const double elapsed_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - started).count();
  nlohmann::json live = {{"session_id", snapshot->session_id},
                         {"samples", snapshot->samples.size()},
                         {"fitted_at", utc_iso8601(std::chrono::system_clock::now())},
                         {"fit_ms", elapsed_ms},
                         {"units", to_string(options.units)}};
  if (!outcome.ok()) {
    live["refusal"] = {{"code", fit::to_string(outcome.refusal->code)},
                       {"message", outcome.refusal->message}};
    live["ready_to_stop"] = false;
    store_.publish_live_fit(snapshot->session_id, std::move(live), nullptr);
    return;
  }
  const fit::FitResult& r = *outcome.result;
  // The result JSON's writer checks every number (never a NaN out); take its parts from it.
  report::ResultContext context;
  context.units = options.units;
  const nlohmann::json full = report::result_to_json(r, context);
  nlohmann::json checks = nlohmann::json::array();
  for (const auto& check : r.checks) checks.push_back(check_json(check));
  live["calibration"] = full["calibration"];
  live["verification"] = full["verification"];
  live["noise"] = full["noise"];
  live["coverage"] = full["coverage"];
  live["quality"] = full["quality"];
  live["quality"]["checks"] = std::move(checks);
  live["samples_used"] = r.samples_used;
  // Ready when every rule passes: the coverage and the quality a final fit would call good.
  live["ready_to_stop"] = r.verdict == fit::Verdict::good;
  // Its coverage becomes the session's in the same step (a session stopped meanwhile keeps the
  // figure it stopped on).
  store_.publish_live_fit(snapshot->session_id, std::move(live), &r.coverage.hit);
}

}  // namespace magcal::daemon
