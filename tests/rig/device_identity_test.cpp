// identify_device on a faked sysfs and /dev tree laid out as the kernel does for a CH340 on
// USB (usb-serial: /sys/class/tty/ttyUSB0/device -> the port under the USB interface), and on
// a real pseudo-tty.
#include "device_identity.hpp"

#include <gtest/gtest.h>

#include <fstream>

#include "daemon_harness.hpp"

namespace fs = std::filesystem;
using magcal::daemon::identify_device;

namespace {
void write(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  std::ofstream(path) << text;
}
}  // namespace

TEST(DeviceIdentity, AUsbAdapterIsNamedByItsByIdLinkAndItsSysfsIds) {
  magcal::testing::TempDir root("magcal-sysfs");
  const fs::path t = root.path();
  const fs::path usb = t / "sys/devices/pci0000:00/0000:00:14.0/usb1/1-2";
  write(usb / "idVendor", "1a86\n");
  write(usb / "idProduct", "7523\n");
  write(usb / "serial", "BRIDGE-0042\n");
  write(usb / "manufacturer", "QinHeng Electronics\n");
  write(usb / "product", "USB Serial\n");
  fs::create_directories(usb / "1-2:1.0/ttyUSB0/tty/ttyUSB0");
  fs::create_directories(t / "sys/class/tty/ttyUSB0");
  fs::create_directory_symlink("../../../devices/pci0000:00/0000:00:14.0/usb1/1-2/1-2:1.0/ttyUSB0",
                               t / "sys/class/tty/ttyUSB0/device");
  write(t / "dev/ttyUSB0", "");
  fs::create_directories(t / "dev/serial/by-id");
  fs::create_symlink("../../ttyUSB0", t / "dev/serial/by-id/usb-1a86_USB_Serial-if00-port0");

  for (const std::string path :
       {"/dev/ttyUSB0", "/dev/serial/by-id/usb-1a86_USB_Serial-if00-port0"}) {
    const auto id = identify_device(path, t, t);
    EXPECT_EQ(id.path, path);
    EXPECT_EQ(id.kind, "usb") << id.note;
    EXPECT_EQ(id.by_id, "usb-1a86_USB_Serial-if00-port0");
    EXPECT_EQ(id.usb_vendor_id, "1a86");
    EXPECT_EQ(id.usb_product_id, "7523");
    EXPECT_EQ(id.usb_serial, "BRIDGE-0042");
    EXPECT_EQ(id.usb_manufacturer, "QinHeng Electronics");
  }
  const nlohmann::json j =
      magcal::daemon::device_identity_json(identify_device("/dev/ttyUSB0", t, t));
  EXPECT_EQ(j["usb"]["serial"], "BRIDGE-0042");
  EXPECT_TRUE(j["note"].is_null());
}

TEST(DeviceIdentity, ATtyNotOnUsbAndAMissingPathSaySo) {
  magcal::testing::TempDir root("magcal-sysfs");
  const fs::path t = root.path();
  fs::create_directories(t / "sys/devices/platform/serial8250/tty/ttyS0");
  fs::create_directories(t / "sys/class/tty/ttyS0");
  fs::create_directory_symlink("../../../devices/platform/serial8250/tty/ttyS0",
                               t / "sys/class/tty/ttyS0/device");
  write(t / "dev/ttyS0", "");
  const auto serial = identify_device("/dev/ttyS0", t, t);
  EXPECT_EQ(serial.kind, "other");
  EXPECT_NE(serial.note.find("not on USB"), std::string::npos);
  EXPECT_FALSE(serial.usb_vendor_id.has_value());
  const auto gone = identify_device("/dev/ttyUSB9/x", t, t);
  EXPECT_EQ(gone.kind, "other");
  EXPECT_FALSE(gone.note.empty());
  EXPECT_EQ(identify_device("sim:rate=10", t, t).kind, "sim");
}

TEST(DeviceIdentity, APseudoTtySaysItIsOne) {
  magcal::testing::PtyPair pty;
  const auto id = identify_device(pty.slave_path(), "/", "/");
  EXPECT_EQ(id.kind, "pty");
  EXPECT_FALSE(id.by_id.has_value());
  EXPECT_NE(id.note.find("pseudo-tty"), std::string::npos);
}
