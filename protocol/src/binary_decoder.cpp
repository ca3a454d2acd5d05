// The `binary` frame decoder (FORMAT.md, frame.h): an incremental state machine over a
// 16-byte frame, with a fast path that checks whole frames in place when the caller's chunk
// holds them.
//
// Resync policy: on anything unexpected -- a wrong second sync byte, version or length, a bad
// CRC, an unknown chip id or gain code -- drop ONE byte (the first sync byte held) and rescan
// the bytes after it. A frame's claimed length is never used to skip ahead, so one corrupted
// byte loses at most the frame it hit; the frames after it still decode.
#include <array>
#include <cstring>

#include "decoders.hpp"
#include "magcal/protocol/frame.h"

namespace magcal::protocol::detail {
namespace {

constexpr std::size_t kFrameSize = MAGCAL_FRAME_SIZE;

// CRC-16/CCITT-FALSE, table-driven (same result as magcal_crc16_ccitt_false in frame.h).
struct CrcTable {
  std::array<std::uint16_t, 256> entries{};
  constexpr CrcTable() {
    for (unsigned byte = 0; byte < 256; ++byte) {
      auto crc = static_cast<std::uint16_t>(byte << 8u);
      for (int bit = 0; bit < 8; ++bit) {
        const unsigned shifted = static_cast<unsigned>(crc) << 1u;
        crc = static_cast<std::uint16_t>((crc & 0x8000u) ? (shifted ^ 0x1021u) : shifted);
      }
      entries[byte] = crc;
    }
  }
};
constexpr CrcTable kCrcTable;

std::uint16_t crc16(const std::uint8_t* data, std::size_t size) {
  std::uint16_t crc = 0xFFFF;
  for (std::size_t i = 0; i < size; ++i) {
    crc =
        static_cast<std::uint16_t>((crc << 8) ^ kCrcTable.entries[((crc >> 8) ^ data[i]) & 0xFFu]);
  }
  return crc;
}

std::int16_t int16_be(const std::uint8_t* p) {
  return static_cast<std::int16_t>(static_cast<std::uint16_t>((p[0] << 8) | p[1]));
}
std::int16_t int16_le(const std::uint8_t* p) {
  return static_cast<std::int16_t>(static_cast<std::uint16_t>((p[1] << 8) | p[0]));
}

class BinaryDecoder final : public Decoder {
 public:
  explicit BinaryDecoder(const DecoderOptions& options) : units_(options.units) {}

  void feed(const std::uint8_t* data, std::size_t size, std::vector<Sample>& out) override {
    counters_.bytes_in += size;
    std::size_t i = 0;
    while (i < size) {
      if (state_ == State::hunting) {
        // Fast path: nothing held, so frames can be checked in place in the caller's buffer.
        const void* found = std::memchr(data + i, MAGCAL_FRAME_SYNC0, size - i);
        if (found == nullptr) {
          counters_.bytes_discarded += size - i;
          return;
        }
        const auto at = static_cast<std::size_t>(static_cast<const std::uint8_t*>(found) - data);
        counters_.bytes_discarded += at - i;
        i = at;
        if (size - i >= kFrameSize) {
          if (check_header(data + i) && accept_frame(data + i, out)) {
            i += kFrameSize;
          } else {
            ++counters_.bytes_discarded;  // drop one byte, rescan
            ++i;
          }
          continue;
        }
      }
      push(data[i++], out);
    }
  }

  const DecoderCounters& counters() const override { return counters_; }
  std::size_t held_bytes() const override { return held_size_; }
  Format format() const override { return Format::binary; }

 private:
  // What the decoder holds of a frame (held_size_ bytes in held_).
  enum class State {
    hunting,  // nothing held: scanning for the first sync byte 0xA5
    sync0,    // holding 0xA5: expecting the second sync byte 0x5A
    sync1,    // holding both sync bytes: expecting the version byte
    version,  // holding sync and version 1: expecting the length byte
    body,     // holding a valid 4-byte header: collecting sequence, chip, gain, data and CRC
  };

  // Checks the 4 header bytes of a frame in place; counts a bad version/length.
  bool check_header(const std::uint8_t* frame) {
    if (frame[1] != MAGCAL_FRAME_SYNC1) return false;
    if (frame[2] != MAGCAL_FRAME_VERSION || frame[3] != MAGCAL_FRAME_LENGTH_V1) {
      ++counters_.bad_header;
      return false;
    }
    return true;
  }

  // Checks CRC and payload of a frame with a valid header. Returns true when the frame is
  // consumed whole (a sample, or an overflow reading dropped and counted); false (counted) when
  // it must be resynced over.
  bool accept_frame(const std::uint8_t* frame, std::vector<Sample>& out) {
    const std::uint16_t sent_crc = static_cast<std::uint16_t>(
        (frame[MAGCAL_FRAME_CRC_OFFSET] << 8) | frame[MAGCAL_FRAME_CRC_OFFSET + 1]);
    if (crc16(frame + 2, MAGCAL_FRAME_CRC_OFFSET - 2) != sent_crc) {
      ++counters_.bad_crc;
      return false;
    }
    const std::uint8_t chip_byte = frame[6];
    const std::uint8_t gain_code = frame[7];
    if (chip_byte == MAGCAL_CHIP_NONE) {
      // A heartbeat carries no reading: its sequence is the next measurement's, so it takes no
      // part in gap counting.
      ++counters_.heartbeats;
      return true;
    }
    if (chip_byte != MAGCAL_CHIP_HMC5883L && chip_byte != MAGCAL_CHIP_QMC5883L) {
      ++counters_.bad_header;
      return false;
    }
    const Chip chip = chip_byte == MAGCAL_CHIP_QMC5883L ? Chip::qmc5883l : Chip::hmc5883l;
    const std::optional<double> lsb_per_g = lsb_per_gauss(chip, gain_code);
    if (!lsb_per_g) {
      ++counters_.bad_header;
      return false;
    }
    track_sequence(static_cast<std::uint16_t>((frame[4] << 8) | frame[5]));

    const std::uint8_t* reg = frame + MAGCAL_FRAME_DATA_OFFSET;
    std::int16_t x, y, z;
    if (chip == Chip::hmc5883l) {  // registers X, Z, Y, big-endian
      x = int16_be(reg);
      z = int16_be(reg + 2);
      y = int16_be(reg + 4);
    } else {  // registers X, Y, Z, little-endian
      x = int16_le(reg);
      y = int16_le(reg + 2);
      z = int16_le(reg + 4);
    }
    const bool overflow =
        is_overflow_count(chip, x) || is_overflow_count(chip, y) || is_overflow_count(chip, z);
    if (overflow) {
      ++counters_.overflow;
      return true;
    }
    Sample sample;
    // This frame's own gain: a gain change mid-stream converts correctly from the next frame.
    const double scale = counts_factor(*lsb_per_g, units_).value_or(1.0);
    sample.x = x * scale;
    sample.y = y * scale;
    sample.z = z * scale;
    sample.sequence = static_cast<std::uint32_t>((frame[4] << 8) | frame[5]);
    sample.chip = chip;
    sample.gain_code = gain_code;
    out.push_back(sample);
    ++counters_.frames_ok;
    return true;
  }

  void track_sequence(std::uint16_t sequence) {
    if (have_sequence_) {
      const auto lost = static_cast<std::uint16_t>(sequence - last_sequence_ - 1);
      // A forward jump of less than half the sequence space is frames lost; anything else
      // (a repeat or a step back) is the bridge restarting its count.
      if (lost < 0x8000u) {
        counters_.sequence_gaps += lost;
      } else {
        ++counters_.sequence_restarts;
      }
    }
    have_sequence_ = true;
    last_sequence_ = sequence;
  }

  // Slow path: one byte at a time through the state machine, holding a partial frame.
  void push(std::uint8_t byte, std::vector<Sample>& out) {
    // Bytes still to be scanned: after a rejection the held bytes minus the first come back here.
    std::array<std::uint8_t, 2 * kFrameSize> pending{};
    std::size_t head = 0, tail = 0;
    pending[tail++] = byte;
    while (head < tail) {
      const std::uint8_t b = pending[head++];
      if (step(b, out)) continue;
      // Rejected: drop the first held byte; rescan the rest of held_ (+ b unless already held).
      ++counters_.bytes_discarded;
      std::array<std::uint8_t, 2 * kFrameSize> rescan{};
      std::size_t n = 0;
      for (std::size_t k = 1; k < held_size_; ++k) rescan[n++] = held_[k];
      if (!byte_held_) rescan[n++] = b;
      for (std::size_t k = head; k < tail; ++k) rescan[n++] = pending[k];
      pending = rescan;
      head = 0;
      tail = n;
      held_size_ = 0;
      state_ = State::hunting;
    }
  }

  // Advances the state machine by one byte. Returns false when the held bytes (plus `byte`
  // unless byte_held_) must be rejected; a lone non-sync byte in `hunting` is discarded here.
  bool step(std::uint8_t byte, std::vector<Sample>& out) {
    byte_held_ = false;
    switch (state_) {
      case State::hunting:
        if (byte == MAGCAL_FRAME_SYNC0) {
          hold(byte);
          state_ = State::sync0;
        } else {
          ++counters_.bytes_discarded;
        }
        return true;
      case State::sync0:
        if (byte != MAGCAL_FRAME_SYNC1) return false;
        hold(byte);
        state_ = State::sync1;
        return true;
      case State::sync1:
        if (byte != MAGCAL_FRAME_VERSION) {
          ++counters_.bad_header;
          return false;
        }
        hold(byte);
        state_ = State::version;
        return true;
      case State::version:
        if (byte != MAGCAL_FRAME_LENGTH_V1) {
          ++counters_.bad_header;
          return false;
        }
        hold(byte);
        state_ = State::body;
        return true;
      case State::body:
        hold(byte);
        byte_held_ = true;
        if (held_size_ < kFrameSize) return true;
        if (!accept_frame(held_.data(), out)) return false;
        held_size_ = 0;
        state_ = State::hunting;
        return true;
    }
    return true;
  }

  void hold(std::uint8_t byte) { held_[held_size_++] = byte; }

  Units units_;
  DecoderCounters counters_;
  State state_ = State::hunting;
  std::array<std::uint8_t, kFrameSize> held_{};
  std::size_t held_size_ = 0;
  bool byte_held_ = false;  // the byte step() rejected is already in held_ (a full frame)
  bool have_sequence_ = false;
  std::uint16_t last_sequence_ = 0;
};

}  // namespace

std::unique_ptr<Decoder> make_binary_decoder(const DecoderOptions& options) {
  return std::make_unique<BinaryDecoder>(options);
}

}  // namespace magcal::protocol::detail
