// Which bridge a session came from: the device path, its /dev/serial/by-id name and the USB
// adapter's vendor/product/serial from sysfs. Reads files only (no ioctl), so a test can point
// it at a faked sysfs and /dev tree.
#pragma once

#include <filesystem>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

namespace magcal::daemon {

struct DeviceIdentity {
  std::string path;                  // as configured, e.g. /dev/serial/by-id/usb-...
  std::optional<std::string> by_id;  // the /dev/serial/by-id name pointing at the same tty
  std::string kind;                  // "usb", "pty", "sim" or "other" (a tty sysfs knows, not USB)
  // From the USB device above the tty in sysfs (hex ids as sysfs writes them, e.g. "1a86").
  std::optional<std::string> usb_vendor_id, usb_product_id, usb_serial, usb_manufacturer,
      usb_product;
  std::string note;  // why there is no USB identity, when there is none
};

// Roots are parameters for tests; the daemon uses "/" for both.
DeviceIdentity identify_device(const std::string& path, const std::filesystem::path& sysfs_root,
                               const std::filesystem::path& dev_root);

// {"path", "by_id", "kind", "usb": {"vendor_id", "product_id", "serial", "manufacturer",
// "product"} | null, "note"}
nlohmann::json device_identity_json(const DeviceIdentity& identity);

}  // namespace magcal::daemon
