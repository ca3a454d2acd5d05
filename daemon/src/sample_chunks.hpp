// The samples of a session in memory, in fixed-size chunks that never move once allocated.
// Growth allocates one new chunk (no copy of what is held, so no stall at 2^21 samples), and a
// reader takes a View under the store's lock — the chunk pointers, not the samples — then
// copies the samples after releasing it: slots below the view's end are never written again,
// and the shared chunks outlive a clear() by the writer.
#pragma once

#include <cstddef>
#include <memory>
#include <vector>

#include <Eigen/Core>

namespace magcal::daemon {

class SampleChunks {
 public:
  using Sample = Eigen::Vector3d;  // raw register counts
  // 2^16 samples (1.5 MiB) a chunk: small enough that the last one's slack is cheap, large
  // enough that the chunk list of 10 M samples is a few hundred pointers.
  static constexpr std::size_t kChunkSamples = std::size_t{1} << 16;

  // Samples [from, to) of the chunks as they were when the view was taken.
  class View {
   public:
    std::size_t size() const { return to_ - from_; }
    std::vector<Sample> copy() const;
    // Sample `index` of the whole (from <= index < to), as SampleChunks' operator[].
    const Sample& operator[](std::size_t index) const {
      return chunks_[index / kChunkSamples - first_chunk_][index % kChunkSamples];
    }
    std::size_t from() const { return from_; }
    std::size_t to() const { return to_; }

   private:
    friend class SampleChunks;
    std::vector<std::shared_ptr<const Sample[]>> chunks_;  // chunk k holds [k, k+1) * kChunk
    std::size_t first_chunk_ = 0;                          // index of chunks_[0]
    std::size_t from_ = 0;
    std::size_t to_ = 0;
  };

  void push_back(const Sample& sample);
  std::size_t size() const { return size_; }
  const Sample& operator[](std::size_t index) const {
    return chunks_[index / kChunkSamples][index % kChunkSamples];
  }
  // Replaces the contents (e.g. with what was read back from disk).
  void assign(const std::vector<Sample>& samples);
  void clear();  // frees the chunks (views taken before keep theirs)
  // [from, to) clamped to what is held.
  View view(std::size_t from, std::size_t to) const;

 private:
  std::vector<std::shared_ptr<Sample[]>> chunks_;
  std::size_t size_ = 0;
};

}  // namespace magcal::daemon
