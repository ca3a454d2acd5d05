#include "device_identity.hpp"

#include <fstream>

namespace magcal::daemon {
namespace {

namespace fs = std::filesystem;

// Where `at` (a path inside the tree at `root`) leads; absolute link targets resolve inside the
// tree too.
std::optional<fs::path> resolve(fs::path at, const fs::path& root) {
  std::error_code error;
  for (int hops = 0; hops < 40; ++hops) {  // 40: the kernel's symlink limit
    if (!fs::is_symlink(at, error)) {
      const fs::path canonical = fs::weakly_canonical(at, error);
      if (error) return std::nullopt;
      return canonical;
    }
    const fs::path target = fs::read_symlink(at, error);
    if (error) return std::nullopt;
    at = target.is_absolute() ? root / target.relative_path() : at.parent_path() / target;
    at = fs::weakly_canonical(at, error);
    if (error) return std::nullopt;
  }
  return std::nullopt;
}

std::optional<std::string> first_line(const fs::path& file) {
  std::ifstream in(file);
  std::string line;
  if (!in || !std::getline(in, line)) return std::nullopt;
  while (!line.empty() && (line.back() == '\n' || line.back() == '\r' || line.back() == ' '))
    line.pop_back();
  return line;
}

}  // namespace

DeviceIdentity identify_device(const std::string& path, const fs::path& sysfs_root,
                               const fs::path& dev_root) {
  DeviceIdentity id;
  id.path = path;
  if (path == "sim" || path.rfind("sim:", 0) == 0) {
    id.kind = "sim";
    id.note = "the built-in simulated bridge";
    return id;
  }
  const fs::path configured(path);
  const auto tty = resolve(
      configured.is_absolute() ? dev_root / configured.relative_path() : configured, dev_root);
  if (!tty) {
    id.kind = "other";
    id.note = "the device path does not resolve";
    return id;
  }
  std::error_code error;
  const fs::path by_id_dir = dev_root / "dev/serial/by-id";
  for (fs::directory_iterator it(by_id_dir, error), end; !error && it != end; it.increment(error)) {
    if (resolve(it->path(), dev_root) == tty) {
      id.by_id = it->path().filename().string();
      break;
    }
  }
  const std::string name = tty->filename().string();
  // Pseudo-ttys live under /dev/pts and have no sysfs device.
  if (tty->parent_path().filename() == "pts") {
    id.kind = "pty";
    id.note = "a pseudo-tty: no USB adapter";
    return id;
  }
  const auto device = resolve(sysfs_root / "sys/class/tty" / name / "device", sysfs_root);
  if (!device) {
    id.kind = "other";
    id.note = "sysfs has no device for " + name;
    return id;
  }
  // The USB device is the nearest ancestor of the tty's interface that has idVendor.
  for (fs::path at = *device; at.has_relative_path() && at != sysfs_root; at = at.parent_path()) {
    if (!fs::exists(at / "idVendor", error)) continue;
    id.kind = "usb";
    id.usb_vendor_id = first_line(at / "idVendor");
    id.usb_product_id = first_line(at / "idProduct");
    id.usb_serial = first_line(at / "serial");
    id.usb_manufacturer = first_line(at / "manufacturer");
    id.usb_product = first_line(at / "product");
    return id;
  }
  id.kind = "other";
  id.note = name + " is not on USB (no idVendor above it in sysfs)";
  return id;
}

nlohmann::json device_identity_json(const DeviceIdentity& id) {
  auto optional = [](const std::optional<std::string>& v) {
    return v ? nlohmann::json(*v) : nlohmann::json(nullptr);
  };
  nlohmann::json usb = nullptr;
  if (id.kind == "usb")
    usb = {{"vendor_id", optional(id.usb_vendor_id)},
           {"product_id", optional(id.usb_product_id)},
           {"serial", optional(id.usb_serial)},
           {"manufacturer", optional(id.usb_manufacturer)},
           {"product", optional(id.usb_product)}};
  return {{"path", id.path},
          {"by_id", optional(id.by_id)},
          {"kind", id.kind},
          {"usb", usb},
          {"note", id.note.empty() ? nlohmann::json(nullptr) : nlohmann::json(id.note)}};
}

}  // namespace magcal::daemon
