// AvrRig: an ATmega328P at 16 MHz in simavr running a compiled .elf, with chip models on its
// TWI bus, its UART output collected, and the I2C lines' levels under the test's control.
// Time is the simulated CPU's: cycles / 16 MHz, never the wall clock.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "i2c_device.hpp"

struct avr_t;
struct avr_irq_t;

namespace magcal::hil {

class AvrRig {
 public:
  static constexpr std::uint64_t kCpuHz = 16'000'000;

  // Loads the .elf; throws std::runtime_error when it cannot.
  explicit AvrRig(const std::string& elf_path);
  ~AvrRig();
  AvrRig(const AvrRig&) = delete;
  AvrRig& operator=(const AvrRig&) = delete;

  // Runs the CPU until the simulated time reaches `t_us`; throws if the firmware crashed.
  void run_until_us(std::uint64_t t_us);
  std::uint64_t now_us() const;
  avr_t* avr() { return avr_; }

  // Plugs a model onto the bus (it answers from now on) or pulls it off.
  void plug(I2cDevice* device);
  void unplug(I2cDevice* device);

  // A slave stuck mid-byte holds SDA low: every TWI operation stalls (no START can be made)
  // until the master clocks SCL `clocks_to_release` times by hand, as a bus clear does.
  void hold_sda_low(unsigned clocks_to_release);
  bool sda_held() const { return sda_clocks_left_ > 0; }
  unsigned bus_clears() const { return bus_clears_; }

  // Bytes the UART has sent since the last call.
  std::vector<std::uint8_t> take_uart_bytes();
  // Bytes for the UART to receive (the host's side of the line), in order at the line's rate.
  // simavr's receive FIFO holds 64; more at once is the caller's mistake (throws).
  void send_uart(const std::vector<std::uint8_t>& bytes);

 private:
  static void on_twi(avr_irq_t* irq, std::uint32_t value, void* param);
  static void on_twi_status(avr_irq_t* irq, std::uint32_t value, void* param);
  static void on_uart(avr_irq_t* irq, std::uint32_t value, void* param);
  static void on_scl(avr_irq_t* irq, std::uint32_t value, void* param);
  void set_sda(bool high);
  void twi_message(std::uint32_t value);
  void reply(std::uint8_t msg, std::uint8_t addr, std::uint8_t data);

  avr_t* avr_ = nullptr;
  avr_irq_t* twi_in_ = nullptr;
  avr_irq_t* uart_in_ = nullptr;
  void* twi_ = nullptr;  // simavr's avr_twi_t, for stalling it while SDA is held
  std::vector<I2cDevice*> devices_;
  I2cDevice* current_ = nullptr;  // addressed in the open transaction
  std::vector<std::uint8_t> uart_;
  unsigned sda_clocks_left_ = 0;
  unsigned bus_clears_ = 0;
  bool scl_level_ = true;
};

}  // namespace magcal::hil
