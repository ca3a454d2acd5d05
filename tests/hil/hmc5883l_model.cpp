#include "hmc5883l_model.hpp"

#include <simavr/sim_avr.h>
#include <simavr/sim_cycle_timers.h>

#include <cmath>

#include "field.hpp"

namespace magcal::hil {
namespace {

constexpr std::uint8_t kRegConfigA = 0x00, kRegConfigB = 0x01, kRegMode = 0x02;
constexpr std::uint8_t kRegDataFirst = 0x03, kRegDataLast = 0x08, kRegStatus = 0x09;
constexpr std::uint8_t kRegLast = 0x0C;
constexpr std::uint8_t kModeSingle = 0x01, kModeIdle = 0x03;
// Datasheet: a single measurement takes 6 ms; RDY is low for 250 us while the result is written.
constexpr std::uint32_t kMeasurementUs = 6000;
constexpr std::uint32_t kRdyLowUs = 250;
// CRB gain code GN -> LSB per gauss (datasheet, "Gain Settings").
constexpr std::array<double, 8> kLsbPerGauss = {1370, 1090, 820, 660, 440, 390, 330, 230};
constexpr std::int16_t kOverflow = -4096;
// Self-test bias field in gauss, X, Y, Z (datasheet, "Self Test Operation": 1.16 Ga on X and Y,
// 1.08 Ga on Z, e.g. 452 and 421 counts at gain 5).
constexpr std::array<double, 3> kBiasGauss = {1.16, 1.16, 1.08};
constexpr std::uint8_t kBiasPositive = 0x01, kBiasNegative = 0x02;

std::int16_t to_counts(double gauss, double lsb_per_gauss) {
  const double counts = std::round(gauss * lsb_per_gauss);
  if (counts < -2048 || counts > 2047) return kOverflow;
  return static_cast<std::int16_t>(counts);
}

}  // namespace

Hmc5883lModel::Hmc5883lModel(avr_t* avr) : avr_(avr) {
  // Power-on values (datasheet register list): CRA 0x10, CRB 0x20, mode 0x01 (idle after the
  // power-on single measurement is not modelled: start idle), ID "H43".
  reg_[kRegConfigA] = 0x10;
  reg_[kRegConfigB] = 0x20;
  reg_[kRegMode] = kModeIdle;
  reg_[0x0A] = 'H';
  reg_[0x0B] = '4';
  reg_[0x0C] = '3';
}

std::uint64_t Hmc5883lModel::now_us() const {
  return avr_->cycle / (avr_->frequency / 1000000);
}

void Hmc5883lModel::begin(bool read) {
  pointer_pending_ = !read;
}

bool Hmc5883lModel::write(std::uint8_t byte) {
  if (pointer_pending_) {
    pointer_ = byte;
    pointer_pending_ = false;
    return true;
  }
  write_register(pointer_, byte);
  pointer_ = pointer_ >= kRegLast ? 0 : static_cast<std::uint8_t>(pointer_ + 1);
  return true;
}

void Hmc5883lModel::write_register(std::uint8_t reg, std::uint8_t value) {
  if (reg == kRegConfigA || reg == kRegConfigB) {
    reg_[reg] = value;
    if (reg == kRegConfigA) lock_ = false;
    if (reg == kRegConfigB) gain_written_ = true;
    return;
  }
  if (reg != kRegMode) return;  // the rest is read-only
  lock_ = false;
  data_read_mask_ = 0;
  const std::uint8_t mode = value & 0x03;
  reg_[kRegMode] = value;
  if (mode == kModeSingle) {
    if (measuring_) return;  // already measuring: the running measurement goes on
    measuring_ = true;
    ++triggers_;
    // The first measurement after a gain write is made at the previous gain.
    measuring_gain_ = effective_gain_;
    measuring_settles_ = gain_written_;
    if (gain_written_) effective_gain_ = static_cast<std::uint8_t>((reg_[kRegConfigB] >> 5) & 0x07);
    gain_written_ = false;
    avr_cycle_timer_register_usec(avr_, kMeasurementUs - kRdyLowUs, &Hmc5883lModel::on_rdy_low,
                                  this);
  } else if (mode == 0x00) {
    ++unsupported_modes_;
  }
}

std::uint64_t Hmc5883lModel::on_rdy_low(avr_t* avr, std::uint64_t, void* param) {
  auto* self = static_cast<Hmc5883lModel*>(param);
  self->ready_ = false;
  avr_cycle_timer_register_usec(avr, kRdyLowUs, &Hmc5883lModel::on_result, self);
  return 0;
}

std::uint64_t Hmc5883lModel::on_result(avr_t*, std::uint64_t, void* param) {
  static_cast<Hmc5883lModel*>(param)->place_result();
  return 0;
}

void Hmc5883lModel::place_result() {
  measuring_ = false;
  reg_[kRegMode] = kModeIdle;
  ready_ = true;
  if (lock_) {  // the datasheet's LOCK: the new result is not placed
    ++lost_to_lock_;
    return;
  }
  const std::uint64_t t = now_us();
  Gauss3 b = field_at(t);
  const double scale = field_scale(t);
  const std::uint8_t bias = reg_[kRegConfigA] & 0x03;
  if (bias == kBiasPositive || bias == kBiasNegative) {
    for (std::size_t i = 0; i < 3; ++i)
      b[i] = bias == kBiasPositive ? kBiasGauss[i] : -kBiasGauss[i];
  } else {
    for (double& axis : b) axis *= scale;
  }
  const double lsb = kLsbPerGauss[measuring_gain_];
  Measurement m;
  m.t_us = t;
  m.gain_code = measuring_gain_;
  m.for_frame = !measuring_settles_ && bias != kBiasPositive && bias != kBiasNegative;
  m.x = to_counts(b[0], lsb);
  m.y = to_counts(b[1], lsb);
  m.z = to_counts(b[2], lsb);
  if (broken_axis_ == 0) m.x = broken_counts_;
  if (broken_axis_ == 1) m.y = broken_counts_;
  if (broken_axis_ == 2) m.z = broken_counts_;
  m.overflow = m.x == kOverflow || m.y == kOverflow || m.z == kOverflow;
  if (bias == kBiasPositive || bias == kBiasNegative)
    last_bias_[bias == kBiasPositive ? 0 : 1] = {m.x, m.y, m.z};
  const std::int16_t order[3] = {m.x, m.z, m.y};  // the chip's register order: X, Z, Y
  for (std::size_t i = 0; i < 3; ++i) {
    const auto u = static_cast<std::uint16_t>(order[i]);
    reg_[kRegDataFirst + 2 * i] = static_cast<std::uint8_t>(u >> 8);
    reg_[kRegDataFirst + 2 * i + 1] = static_cast<std::uint8_t>(u & 0xFF);
  }
  if (!frozen()) measurements_.push_back(m);
  data_read_mask_ = 0;
  current_counted_ = false;
}

std::uint8_t Hmc5883lModel::read() {
  const std::uint8_t reg = pointer_;
  std::uint8_t value = 0;
  if (reg == kRegStatus) {
    value = static_cast<std::uint8_t>((ready_ ? 0x01 : 0) | (lock_ ? 0x02 : 0));
  } else if (reg <= kRegLast) {
    value = reg_[reg];
  }
  if (reg >= kRegDataFirst && reg <= kRegDataLast) {
    data_read_mask_ = static_cast<std::uint8_t>(data_read_mask_ | (1u << (reg - kRegDataFirst)));
    if (data_read_mask_ == 0x3F) {
      lock_ = false;
      data_read_mask_ = 0;
      if (!measurements_.empty() && !current_counted_) {
        measurements_.back().read = true;
        current_counted_ = true;
      }
    } else {
      lock_ = true;
    }
  } else if (reg == kRegMode) {
    lock_ = true;
  }
  if (reg == kRegDataLast) {
    pointer_ = kRegDataFirst;
  } else if (reg >= kRegLast) {
    pointer_ = 0;
  } else {
    ++pointer_;
  }
  return value;
}

void Hmc5883lModel::stop() {}

}  // namespace magcal::hil
