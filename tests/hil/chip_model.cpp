#include "chip_model.hpp"

namespace magcal::hil {

bool ChipModel::start(bool read) {
  const std::uint64_t t = now_us();
  if (frozen_) return false;
  if (nacks_left_ > 0 || (t >= outage_from_us_ && t < outage_to_us_)) {
    if (nacks_left_ > 0) --nacks_left_;
    ++nacks_given_;
    return false;
  }
  begin(read);
  return true;
}

}  // namespace magcal::hil
