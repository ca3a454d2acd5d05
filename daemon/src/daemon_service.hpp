// DaemonService: what the HTTP layer (web::HttpServer) serves, backed by the SessionStore and the
// DeviceReader. Called from HTTP worker threads; a fit runs here, on a snapshot of the samples,
// so the I/O thread never waits for it.
#pragma once

#include <chrono>
#include <string>

#include "device_reader.hpp"
#include "magcal/web/service.hpp"
#include "session_store.hpp"

namespace magcal::daemon {

class DaemonService final : public web::Service {
 public:
  DaemonService(SessionStore& store, const DeviceReader& device, bool auth_required);

  web::Reply start_session(const nlohmann::json& body) override;
  web::Reply stop_session() override;
  web::Reply fit(const nlohmann::json& body) override;
  web::Reply result(const std::optional<std::string>& format) override;
  web::Reply result_with(const std::string& id, const std::optional<std::string>& format,
                         const ExportParams& params) override;
  nlohmann::json status() override;
  web::Reply samples() override;
  web::Reply sessions() override;
  web::Reply session(const std::string& id) override;
  web::Reply session_result(const std::string& id,
                            const std::optional<std::string>& format) override;
  std::string metrics() override;

 private:
  SessionStore& store_;
  const DeviceReader& device_;
  const bool auth_required_;
  const std::chrono::steady_clock::time_point started_;
};

// Reply for a stored result in the requested export format (400 for an unknown format).
// driver/external/orient (web/API.md) shape an autopilot export; a bad one is 400, a
// calibration the target would refuse 422 with the reason.
web::Reply export_reply(const nlohmann::json& result, const std::optional<std::string>& format,
                        const web::Service::ExportParams& params = {});

}  // namespace magcal::daemon
