// session.json as the writers before the three-way chip_source wrote it, with what each reads
// as: the fixtures of the loader's tests (Session::from_json alone, and the daemon end to end).
#pragma once

#include <string>
#include <vector>

namespace magcal::testing {

// Every member but "id" of a session.json by the writer before the three-way chip_source,
// without its "chip_source" and "format_version" (each case adds its own).
inline std::string old_writer_session_keys() {
  return R"("label": null, "state": "stopped", "started_at": "2026-12-01T12:00:00Z",
         "stopped_at": "2026-12-01T12:01:00Z", "samples": 600, "rate_hz": 10.0,
         "stop_reason": "requested", "coverage": {"fraction": 0.0, "regions_total": 100,
         "regions_hit": 0, "hit": ")" +
         std::string(100, '0') + R"("}, "has_result": false, "max_samples": 5000000,
         "duration_s": null, "auto_stop_coverage": null, "bridge": null, "chip": "hmc5883l",
         "units": "uT")";
}

struct OldChipSourceCase {
  std::string saved;  // session.json's members after id and old_writer_session_keys()
  const char* shown;  // the chip_source it is loaded and served with
};

// Before "default" existed magcald wrote "configured" for its default chip too, and before that
// no chip_source at all: "unrecorded". A file written since (format_version 2, or a version 1
// file with result_acceptance, a later key) keeps its exact value; "device" and "default" were
// always exact.
inline std::vector<OldChipSourceCase> old_chip_source_cases() {
  return {
      {R"(, "chip_source": "configured", "format_version": 1)", "unrecorded"},
      {R"(, "format_version": 1)", "unrecorded"},
      {R"(, "chip_source": "configured", "result_acceptance": null, "format_version": 1)",
       "configured"},
      {R"(, "chip_source": "configured", "result_acceptance": null, "format_version": 2)",
       "configured"},
      {R"(, "chip_source": "default", "format_version": 1)", "default"},
      {R"(, "chip_source": "device", "format_version": 1)", "device"},
  };
}

}  // namespace magcal::testing
