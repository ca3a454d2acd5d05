// ScratchBuffer: uninitialised doubles, on 2 MiB pages when there are several of them.
#include "scratch_buffer.hpp"

#include <cstdint>
#include <cstdlib>
#include <new>

#if defined(__linux__)
#include <sys/mman.h>
#include <unistd.h>
#endif

namespace magcal::fit::detail {
namespace {

constexpr std::size_t kHugePage = std::size_t{2} << 20;
// From 4 MiB (half a million samples), where input/'s sample vector asks from 1 MiB
// (sample_file.cpp, advise_huge_pages: measured 8.5 against 4.2 ms to fill 2.4 MB). The two
// differ on purpose: this buffer is one per model fitted (three under the automatic model, and
// magcald's live fit every 2 s), each rounded up to whole huge pages of its own, so below 4 MiB
// up to half of what it maps is rounding; it is populated in one call either way
// (MADV_POPULATE_WRITE below). No header holds one value for both: fit/ links only Eigen and
// units/, input/ reads files, and no library below both is about memory.
constexpr std::size_t kWorthHugePages = std::size_t{4} << 20;

}  // namespace

ScratchBuffer::ScratchBuffer(std::size_t count) : count_(count) {
  const std::size_t bytes = count * sizeof(double);
  if (count == 0) return;
  void* memory = nullptr;
  if (bytes >= kWorthHugePages) {
    // aligned_alloc wants a size that is a multiple of the alignment.
    memory = std::aligned_alloc(kHugePage, (bytes + kHugePage - 1) / kHugePage * kHugePage);
#if defined(__linux__)
    // Advice only: without THP, or where it is refused, the pages are ordinary ones.
    if (memory != nullptr) ::madvise(memory, bytes, MADV_HUGEPAGE);
#endif
  } else {
    memory = std::malloc(bytes);
  }
  if (memory == nullptr) throw std::bad_alloc();
  data_.reset(static_cast<double*>(memory));
#if defined(__linux__) && defined(MADV_POPULATE_WRITE)
  // The pages faulted in by one call, not one trap per 4 KiB page as the first pass writes
  // them (dear in this VM). Advice only; the range is the whole pages inside the buffer.
  const auto page = static_cast<std::uintptr_t>(::sysconf(_SC_PAGESIZE));
  const auto first = reinterpret_cast<std::uintptr_t>(memory);
  const std::uintptr_t begin = (first + page - 1) / page * page;
  const std::uintptr_t end = (first + bytes) / page * page;
  if (end > begin) ::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_POPULATE_WRITE);
#endif
}

void ScratchBuffer::Free::operator()(double* p) const {
  std::free(p);
}

}  // namespace magcal::fit::detail
