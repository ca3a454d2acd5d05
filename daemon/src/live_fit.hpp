// LiveFit: while a session collects, a fit of a snapshot of its samples at most every period
// (2 s by default), on a thread of its own so neither the serial I/O thread nor an HTTP worker
// waits for it. It publishes each into the store (SessionStore::publish_live_fit), whose /status
// snapshot (and so /events) carries the latest one as "live_fit", so the page shows
// the calibrated cloud, b, the field, σ and every quality figure beside its limit while the
// operator is still turning the device, and says when it is ready to stop.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <mutex>
#include <thread>

#include <nlohmann/json.hpp>

#include "device_reader.hpp"
#include "session_store.hpp"

namespace magcal::daemon {

class LiveFit {
 public:
  // A fit needs this many samples; fewer give no live fit (and /fit would refuse them too).
  static constexpr std::size_t kMinSamples = 50;

  LiveFit(SessionStore& store, const DeviceReader& device,
          std::chrono::milliseconds period = std::chrono::milliseconds(2000));
  ~LiveFit();  // stops the thread and joins it
  LiveFit(const LiveFit&) = delete;
  LiveFit& operator=(const LiveFit&) = delete;

 private:
  void run();
  // One fit of the collecting session's snapshot, published; nothing when there is nothing new.
  void fit_once();

  SessionStore& store_;
  const DeviceReader& device_;
  const std::chrono::milliseconds period_;
  std::mutex mutex_;
  std::condition_variable wake_;
  bool stopping_ = false;
  std::string fitted_session_;
  std::size_t fitted_samples_ = 0;  // samples of the last fit (only its thread touches these)
  std::thread thread_;              // last: started once everything above is ready
};

}  // namespace magcal::daemon
