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
// Below a few huge pages the advice saves little and the rounding up wastes a lot.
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
