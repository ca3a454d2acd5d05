#include "sample_chunks.hpp"

#include <algorithm>

namespace magcal::daemon {

void SampleChunks::push_back(const Sample& sample) {
  if (size_ == chunks_.size() * kChunkSamples)
    chunks_.push_back(std::make_shared_for_overwrite<Sample[]>(kChunkSamples));
  chunks_[size_ / kChunkSamples][size_ % kChunkSamples] = sample;
  ++size_;
}

void SampleChunks::assign(const std::vector<Sample>& samples) {
  clear();
  for (const auto& sample : samples) push_back(sample);
}

void SampleChunks::clear() {
  chunks_.clear();
  chunks_.shrink_to_fit();
  size_ = 0;
}

SampleChunks::View SampleChunks::view(std::size_t from, std::size_t to) const {
  View view;
  view.to_ = std::min(to, size_);
  view.from_ = std::min(from, view.to_);
  if (view.from_ == view.to_) return view;
  view.first_chunk_ = view.from_ / kChunkSamples;
  const std::size_t last_chunk = (view.to_ - 1) / kChunkSamples;
  for (std::size_t k = view.first_chunk_; k <= last_chunk; ++k) view.chunks_.push_back(chunks_[k]);
  return view;
}

std::vector<SampleChunks::Sample> SampleChunks::View::copy() const {
  std::vector<Sample> out;
  out.reserve(size());
  for (std::size_t index = from_; index < to_;) {
    const std::size_t chunk = index / kChunkSamples;
    const std::size_t offset = index % kChunkSamples;
    const std::size_t count = std::min(kChunkSamples - offset, to_ - index);
    const Sample* begin = chunks_[chunk - first_chunk_].get() + offset;
    out.insert(out.end(), begin, begin + count);
    index += count;
  }
  return out;
}

}  // namespace magcal::daemon
