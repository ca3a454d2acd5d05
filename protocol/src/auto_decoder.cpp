// `auto`: finds out which format a stream carries by running every decoder on it until one
// produces a sample, or binary takes a CRC-valid frame, then hands the stream to that one alone.
//
// Detection is fed one byte at a time so the decision does not depend on how the stream was
// chunked: the first decoder to produce a sample wins, ties going to binary (CRC-checked),
// then motioncal (a fixed "Raw:" prefix), then ascii (the loosest). A frame that carries no
// sample (a heartbeat: a bridge without its sensor; an overflow reading) decides binary as well,
// as does an ack the caller took out (note_ack): a CRC is as good a proof as a sample, and such a
// bridge would else stay undecided, its frames' bytes counted as text's bad lines. Text decoders
// reject any line holding a non-text byte, and every binary frame holds two (the sync 0xA5
// 0x5A), so a binary stream cannot be taken for text.
#include <algorithm>
#include <array>

#include "decoders.hpp"

namespace magcal::protocol::detail {
namespace {

class AutoDecoder final : public Decoder {
 public:
  explicit AutoDecoder(const DecoderOptions& options) {
    DecoderOptions each = options;
    each.format = Format::binary;
    candidates_[0] = make_binary_decoder(each);
    each.format = Format::motioncal;
    candidates_[1] = make_motioncal_decoder(each);
    each.format = Format::ascii;
    candidates_[2] = make_ascii_decoder(each);
  }

  void feed(const std::uint8_t* data, std::size_t size, std::vector<Sample>& out) override {
    std::size_t i = 0;
    for (; i < size && chosen_ == nullptr; ++i) {
      const std::uint64_t frames_before = binary_frames();
      for (auto& candidate : candidates_) {
        scratch_.clear();
        candidate->feed(data + i, 1, scratch_);
        const bool frame = candidate == candidates_[0] && binary_frames() > frames_before;
        if ((frame || !scratch_.empty()) && chosen_ == nullptr) {
          chosen_ = candidate.get();
          out.insert(out.end(), scratch_.begin(), scratch_.end());
        }
      }
    }
    if (chosen_ != nullptr) {
      if (i < size) chosen_->feed(data + i, size - i, out);
      return;
    }
    // Still undecided: report what was seen so far — binary's view of the bytes, and the lines as
    // the text decoder that understands them best (fewest bad lines) counts them, so MotionCal's
    // "Uni:" lines count as ignored, as under motioncal, not as ascii's bad lines.
    merged_ = candidates_[0]->counters();
    const DecoderCounters& motioncal = candidates_[1]->counters();
    const DecoderCounters& ascii = candidates_[2]->counters();
    const DecoderCounters& lines = motioncal.bad_lines <= ascii.bad_lines ? motioncal : ascii;
    merged_.bad_lines = lines.bad_lines;
    merged_.lines_ignored = lines.lines_ignored;
  }

  void note_ack() override {
    if (chosen_ == nullptr) chosen_ = candidates_[0].get();
  }

  const DecoderCounters& counters() const override {
    return chosen_ != nullptr ? chosen_->counters() : merged_;
  }
  // Undecided: the most any candidate holds (binary's cut frame, or a text line).
  std::size_t held_bytes() const override {
    if (chosen_ != nullptr) return chosen_->held_bytes();
    std::size_t held = 0;
    for (const auto& candidate : candidates_) held = std::max(held, candidate->held_bytes());
    return held;
  }
  Format format() const override {
    return chosen_ != nullptr ? chosen_->format() : Format::automatic;
  }
  // Undecided: ascii's reasons, unless motioncal counted fewer bad lines. On a tie (a CSV, say)
  // ascii's say more: how many numbers a line holds, not only that it is no MotionCal line.
  BadLines bad_lines() const override {
    if (chosen_ != nullptr) return chosen_->bad_lines();
    const Decoder& motioncal = *candidates_[1];
    const Decoder& ascii = *candidates_[2];
    return motioncal.counters().bad_lines < ascii.counters().bad_lines ? motioncal.bad_lines()
                                                                       : ascii.bad_lines();
  }

 private:
  // CRC-valid frames the binary candidate took: readings, overflow readings and heartbeats.
  std::uint64_t binary_frames() const {
    const DecoderCounters& binary = candidates_[0]->counters();
    return binary.frames_ok + binary.overflow + binary.heartbeats;
  }

  std::array<std::unique_ptr<Decoder>, 3> candidates_;  // in tie-break order
  Decoder* chosen_ = nullptr;
  std::vector<Sample> scratch_;
  DecoderCounters merged_;
};

}  // namespace

std::unique_ptr<Decoder> make_auto_decoder(const DecoderOptions& options) {
  return std::make_unique<AutoDecoder>(options);
}

}  // namespace magcal::protocol::detail
