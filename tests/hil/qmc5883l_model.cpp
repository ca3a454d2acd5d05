#include "qmc5883l_model.hpp"

#include <simavr/sim_avr.h>
#include <simavr/sim_cycle_timers.h>
#include <simavr/sim_time.h>

#include <cmath>

#include "field.hpp"

namespace magcal::hil {
namespace {

constexpr std::uint8_t kRegStatus = 0x06, kRegControl1 = 0x09, kRegControl2 = 0x0A;
constexpr std::uint8_t kRegSetReset = 0x0B, kRegChipId = 0x0D;
constexpr std::uint8_t kDrdy = 0x01, kOvl = 0x02, kDor = 0x04;
constexpr std::uint8_t kSoftReset = 0x80, kRollOver = 0x40;
constexpr std::array<unsigned, 4> kOdrHz = {10, 50, 100, 200};
// CR1 RNG -> LSB per gauss: 00 = +-2 G, 12000; 01 = +-8 G, 3000 (10, 11 reserved).
constexpr std::array<double, 4> kLsbPerGauss = {12000, 3000, 3000, 3000};

std::int16_t to_counts(double gauss, double lsb_per_gauss, bool& overflow) {
  const double counts = std::round(gauss * lsb_per_gauss);
  if (counts < -32768 || counts > 32767) {
    overflow = true;
    return counts < 0 ? INT16_MIN : INT16_MAX;
  }
  return static_cast<std::int16_t>(counts);
}

}  // namespace

Qmc5883lModel::Qmc5883lModel(avr_t* avr) : avr_(avr) {
  reg_[kRegChipId] = 0xFF;
}

Qmc5883lModel::~Qmc5883lModel() {
  avr_cycle_timer_cancel(avr_, &Qmc5883lModel::on_period, this);
}

std::uint64_t Qmc5883lModel::now_us() const {
  return avr_->cycle / (avr_->frequency / 1000000);
}

unsigned Qmc5883lModel::odr_hz() const {
  return kOdrHz[(reg_[kRegControl1] >> 2) & 0x03];
}

void Qmc5883lModel::begin(bool read) {
  pointer_pending_ = !read;
  in_transaction_ = true;
}

bool Qmc5883lModel::write(std::uint8_t byte) {
  if (pointer_pending_) {
    pointer_ = byte;
    pointer_pending_ = false;
    return true;
  }
  write_register(pointer_, byte);
  pointer_ = static_cast<std::uint8_t>((pointer_ + 1) % reg_.size());
  return true;
}

void Qmc5883lModel::write_register(std::uint8_t reg, std::uint8_t value) {
  if (reg == kRegControl2 && (value & kSoftReset) != 0) {
    reg_.fill(0);
    reg_[kRegChipId] = 0xFF;
    set_reset_ok_ = false;
    start_or_stop_measuring();
    return;
  }
  if (reg == kRegControl1 || reg == kRegControl2 || reg == kRegSetReset) {
    reg_[reg] = value;
    if (reg == kRegControl1) start_or_stop_measuring();
  }
}

void Qmc5883lModel::start_or_stop_measuring() {
  avr_cycle_timer_cancel(avr_, &Qmc5883lModel::on_period, this);
  measuring_ = (reg_[kRegControl1] & 0x03) == 0x01;
  if (!measuring_) return;
  set_reset_ok_ = reg_[kRegSetReset] == 0x01;
  avr_cycle_timer_register_usec(avr_, 1000000u / odr_hz(), &Qmc5883lModel::on_period, this);
}

std::uint64_t Qmc5883lModel::on_period(avr_t* avr, std::uint64_t when, void* param) {
  auto* self = static_cast<Qmc5883lModel*>(param);
  if (self->in_transaction_) {
    self->result_due_ = true;
  } else {
    self->place_result();
  }
  return when + avr_usec_to_cycles(avr, 1000000u / self->odr_hz());
}

void Qmc5883lModel::place_result() {
  result_due_ = false;
  std::uint8_t status = reg_[kRegStatus];
  if ((status & kDrdy) != 0) {  // the previous result was never read: overwritten
    status |= kDor;
    ++lost_to_overrun_;
  }
  const std::uint64_t t = now_us();
  const Gauss3 b = field_at(t);
  const double scale = field_scale(t);
  const double lsb = kLsbPerGauss[(reg_[kRegControl1] >> 4) & 0x03];
  Measurement m;
  m.t_us = t;
  m.gain_code = static_cast<std::uint8_t>((reg_[kRegControl1] >> 4) & 0x03);
  bool overflow = false;
  m.x = to_counts(b[0] * scale, lsb, overflow);
  m.y = to_counts(b[1] * scale, lsb, overflow);
  m.z = to_counts(b[2] * scale, lsb, overflow);
  m.overflow = overflow;
  const std::int16_t order[3] = {m.x, m.y, m.z};
  for (std::size_t i = 0; i < 3; ++i) {
    const auto u = static_cast<std::uint16_t>(order[i]);
    reg_[2 * i] = static_cast<std::uint8_t>(u & 0xFF);
    reg_[2 * i + 1] = static_cast<std::uint8_t>(u >> 8);
  }
  status = static_cast<std::uint8_t>((status & ~kOvl) | kDrdy | (overflow ? kOvl : 0));
  reg_[kRegStatus] = status;
  if (!frozen()) measurements_.push_back(m);
}

std::uint8_t Qmc5883lModel::read() {
  const std::uint8_t reg = pointer_;
  const std::uint8_t value = reg_[reg];
  if (reg <= 0x05) {
    reg_[kRegStatus] = static_cast<std::uint8_t>(reg_[kRegStatus] & ~(kDrdy | kDor));
    // Reading the last data register completes the read of the result.
    if (reg == 0x05 && !measurements_.empty()) measurements_.back().read = true;
  }
  if (reg == kRegStatus && (reg_[kRegControl2] & kRollOver) != 0) {
    pointer_ = 0;
  } else {
    pointer_ = static_cast<std::uint8_t>((pointer_ + 1) % reg_.size());
  }
  return value;
}

void Qmc5883lModel::stop() {
  in_transaction_ = false;
  if (result_due_) place_result();
}

}  // namespace magcal::hil
