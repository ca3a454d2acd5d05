// simavr 1.6's TWI master talks to slaves by IRQ messages (avr_twi.h): a START carrying the
// 8-bit address, WRITE with a byte, READ asking for one, STOP. A slave answers synchronously by
// raising TWI_IRQ_INPUT: an ACK message, or a READ message carrying the byte. simavr then
// finishes each byte after a fixed 9 us, whatever TWBR says.
//
// A held SDA line: a real ATmega cannot make a START then, so TWINT never rises. simavr always
// completes a START, so while SDA is held the rig marks the TWI vector pending as each state is
// reached: avr_raise_interrupt() then neither sets TWINT nor queues the interrupt, which is
// exactly a stalled bus to the firmware. Disabling the TWI (what Wire does on a timeout) clears
// the mark.
#include "avr_rig.hpp"

#include <simavr/avr_ioport.h>
#include <simavr/avr_twi.h>
#include <simavr/avr_uart.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>

#include <algorithm>
#include <cstdlib>
#include <stdexcept>

namespace magcal::hil {
namespace {

constexpr int kSdaBit = 4;  // PC4 = A4 = SDA on an Uno/Nano
constexpr int kSclBit = 5;  // PC5 = A5 = SCL

}  // namespace

AvrRig::AvrRig(const std::string& elf_path) {
  elf_firmware_t firmware{};
  if (elf_read_firmware(elf_path.c_str(), &firmware) != 0) {
    throw std::runtime_error("cannot read firmware " + elf_path);
  }
  avr_ = avr_make_mcu_by_name("atmega328p");
  if (avr_ == nullptr) throw std::runtime_error("simavr has no atmega328p");
  avr_init(avr_);
  avr_->frequency = kCpuHz;
  avr_->log = LOG_ERROR;
  avr_load_firmware(avr_, &firmware);
  // avr_load_firmware copied what it needs; the buffers elf_read_firmware allocated are ours.
  std::free(firmware.flash);
  std::free(firmware.eeprom);
  std::free(firmware.fuse);
  std::free(firmware.lockbits);
  for (std::uint32_t i = 0; i < firmware.symbolcount; ++i) std::free(firmware.symbol[i]);
  std::free(firmware.symbol);

  // The UART's bytes come to us, not to simavr's console; no host sleeps while it polls.
  std::uint32_t flags = 0;
  avr_ioctl(avr_, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~static_cast<std::uint32_t>(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
  avr_ioctl(avr_, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  avr_irq_register_notify(avr_io_getirq(avr_, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                          &AvrRig::on_uart, this);
  uart_in_ = avr_io_getirq(avr_, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);

  avr_irq_register_notify(avr_io_getirq(avr_, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT),
                          &AvrRig::on_twi, this);
  avr_irq_register_notify(avr_io_getirq(avr_, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_STATUS),
                          &AvrRig::on_twi_status, this);
  twi_in_ = avr_io_getirq(avr_, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT);
  for (avr_io_t* io = avr_->io_port; io != nullptr; io = io->next) {
    if (std::string(io->kind) == "twi") twi_ = io;  // avr_twi_t starts with its avr_io_t
  }
  if (twi_in_ == nullptr || twi_ == nullptr) throw std::runtime_error("simavr has no TWI");

  // The bus's pull-up resistors: both lines read high unless someone pulls them low.
  set_sda(true);
  avr_irq_register_notify(avr_io_getirq(avr_, AVR_IOCTL_IOPORT_GETIRQ('C'), kSclBit),
                          &AvrRig::on_scl, this);
}

AvrRig::~AvrRig() {
  if (avr_ != nullptr) {
    avr_terminate(avr_);
    std::free(avr_);
  }
}

void AvrRig::run_until_us(std::uint64_t t_us) {
  const std::uint64_t target = t_us * (kCpuHz / 1'000'000);
  while (avr_->cycle < target) {
    const int state = avr_run(avr_);
    if (state == cpu_Done || state == cpu_Crashed) {
      throw std::runtime_error("the firmware stopped (simavr state " + std::to_string(state) + ")");
    }
  }
}

std::uint64_t AvrRig::now_us() const {
  return avr_->cycle / (kCpuHz / 1'000'000);
}

void AvrRig::plug(I2cDevice* device) {
  if (std::find(devices_.begin(), devices_.end(), device) == devices_.end()) {
    devices_.push_back(device);
  }
}

void AvrRig::unplug(I2cDevice* device) {
  devices_.erase(std::remove(devices_.begin(), devices_.end(), device), devices_.end());
  if (current_ == device) current_ = nullptr;
}

void AvrRig::hold_sda_low(unsigned clocks_to_release) {
  sda_clocks_left_ = clocks_to_release;
  if (current_ != nullptr) current_->stop();  // the stuck slave owns the bus now
  current_ = nullptr;
  set_sda(false);
}

std::vector<std::uint8_t> AvrRig::take_uart_bytes() {
  std::vector<std::uint8_t> out;
  out.swap(uart_);
  return out;
}

void AvrRig::send_uart(const std::vector<std::uint8_t>& bytes) {
  // Commands are at most 13 bytes; the FIFO's 64 leave room for several queued at once.
  if (bytes.size() > 48) throw std::runtime_error("more bytes than simavr's UART FIFO holds");
  for (std::uint8_t byte : bytes) avr_raise_irq(uart_in_, byte);
}

void AvrRig::set_sda(bool high) {
  avr_ioport_external_t external{};
  external.name = 'C';
  external.mask = (1u << kSdaBit) | (1u << kSclBit);
  external.value = static_cast<unsigned>((high ? 1u << kSdaBit : 0u) | (1u << kSclBit));
  avr_ioctl(avr_, AVR_IOCTL_IOPORT_SET_EXTERNAL('C'), &external);
  avr_raise_irq(avr_io_getirq(avr_, AVR_IOCTL_IOPORT_GETIRQ('C'), kSdaBit), high ? 1 : 0);
}

void AvrRig::on_uart(avr_irq_t*, std::uint32_t value, void* param) {
  static_cast<AvrRig*>(param)->uart_.push_back(static_cast<std::uint8_t>(value));
}

void AvrRig::on_scl(avr_irq_t*, std::uint32_t value, void* param) {
  auto* rig = static_cast<AvrRig*>(param);
  const bool high = value != 0;
  if (rig->sda_clocks_left_ > 0 && rig->scl_level_ && !high) {  // a falling edge
    if (--rig->sda_clocks_left_ == 0) {
      ++rig->bus_clears_;
      rig->set_sda(true);
    }
  }
  rig->scl_level_ = high;
}

void AvrRig::on_twi_status(avr_irq_t*, std::uint32_t, void* param) {
  auto* rig = static_cast<AvrRig*>(param);
  if (rig->sda_clocks_left_ > 0) static_cast<avr_twi_t*>(rig->twi_)->twi.pending = 1;
}

void AvrRig::on_twi(avr_irq_t*, std::uint32_t value, void* param) {
  static_cast<AvrRig*>(param)->twi_message(value);
}

void AvrRig::reply(std::uint8_t msg, std::uint8_t addr, std::uint8_t data) {
  avr_raise_irq(twi_in_, avr_twi_irq_msg(msg, addr, data));
}

void AvrRig::twi_message(std::uint32_t value) {
  avr_twi_msg_irq_t message;
  message.u.v = value;
  const std::uint8_t msg = message.u.twi.msg;
  const std::uint8_t addr = message.u.twi.addr;
  if (sda_clocks_left_ > 0) return;  // nothing gets through a held bus
  if (msg & TWI_COND_STOP) {
    if (current_ != nullptr) current_->stop();
    current_ = nullptr;
  }
  if (msg & TWI_COND_START) {
    if (current_ != nullptr) current_->stop();  // a repeated START ends the previous part
    current_ = nullptr;
    const bool read = (addr & 1u) != 0;
    for (I2cDevice* device : devices_) {
      if (device->address() == (addr >> 1) && device->start(read)) {
        current_ = device;
        reply(TWI_COND_ACK, addr, 1);
        break;
      }
    }
    return;
  }
  if (current_ == nullptr) return;  // not for a chip that answered: NACK by silence
  if (msg & TWI_COND_WRITE) {
    if (current_->write(message.u.twi.data)) reply(TWI_COND_ACK, addr, 1);
  } else if (msg & TWI_COND_READ) {
    reply(TWI_COND_READ, addr, current_->read());
  }
}

}  // namespace magcal::hil
