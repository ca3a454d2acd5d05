// The usual first lines of a magcald end-to-end test: a daemon started and healthy, and, when
// it has a device, with that device open.
#pragma once

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "daemon_harness.hpp"

namespace magcal::testing {

// Starts `daemon` and fails the test unless /health answers.
inline void start_healthy(DaemonProcess& daemon) {
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
}

// A daemon reading binary frames from `device` (plus `extra` arguments), healthy and with the
// device open; over `state_dir` (empty: a fresh one), with `env` added to its environment.
inline std::unique_ptr<DaemonProcess> daemon_on(const std::string& device,
                                                const std::vector<std::string>& extra = {},
                                                const std::filesystem::path& state_dir = {},
                                                const std::vector<std::string>& env = {}) {
  DaemonConfig config;
  config.args = {"--device", device, "--format", "binary"};
  config.args.insert(config.args.end(), extra.begin(), extra.end());
  config.state_dir = state_dir;
  config.env = env;
  auto daemon = std::make_unique<DaemonProcess>(config);
  daemon->start();
  EXPECT_TRUE(daemon->wait_healthy()) << daemon->log_text();
  EXPECT_TRUE(wait_until([&] { return connected(*daemon); }, std::chrono::seconds(10)))
      << daemon->log_text();
  return daemon;
}

}  // namespace magcal::testing
