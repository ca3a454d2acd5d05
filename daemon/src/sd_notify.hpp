// The systemd notification protocol (sd_notify(3)) without libsystemd: one datagram to the
// AF_UNIX socket named by $NOTIFY_SOCKET ('@' = abstract namespace).
#pragma once

#include <chrono>
#include <optional>
#include <string>

namespace magcal::daemon {

// Sends `state` (e.g. "READY=1", "STATUS=...") if $NOTIFY_SOCKET is set. Returns false when not
// running under systemd or the send failed; never throws.
bool sd_notify(const std::string& state);

// The watchdog period systemd expects (from $WATCHDOG_USEC, if $WATCHDOG_PID is unset or ours).
std::optional<std::chrono::microseconds> sd_watchdog_period();

}  // namespace magcal::daemon
