// Huge pages and prefaulting for the sample vector.
#include "sample_memory.hpp"

#include <cstdint>

#include <linux/mman.h>  // MADV_COLLAPSE, which glibc 2.36 does not name
#include <sys/mman.h>
#include <unistd.h>

namespace magcal::input::detail {

namespace {

// 2 MiB, the x86-64 and arm64 (4 KiB pages) transparent huge page.
constexpr std::size_t kHugePageBytes = std::size_t{2} << 20;

}  // namespace

void advise_huge_pages(const void* data, std::size_t bytes) {
  if (bytes < kHugePageBytes / 2) return;
  const auto page = static_cast<std::uintptr_t>(::sysconf(_SC_PAGESIZE));
  const auto first = reinterpret_cast<std::uintptr_t>(data);
  const std::uintptr_t begin = first / page * page;
  const std::uintptr_t end = (first + bytes + page - 1) / page * page;
  if (::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE) != 0) return;
#if defined(MADV_COLLAPSE)
  // Only the first huge page's range holds a page yet; the others would fail (none there).
  if (begin % kHugePageBytes == 0 && end - begin >= kHugePageBytes)
    ::madvise(reinterpret_cast<void*>(begin), kHugePageBytes, MADV_COLLAPSE);
#endif
}

std::size_t huge_page_capacity(std::size_t count, std::size_t size) {
  constexpr std::size_t kMallocHeaderRoom = 64;  // over glibc's 16 bytes and its rounding
  const std::size_t bytes = count * size;
  if (bytes < kHugePageBytes / 2) return count;
  const std::size_t mapped =
      (bytes + kMallocHeaderRoom + kHugePageBytes - 1) / kHugePageBytes * kHugePageBytes;
  return (mapped - kMallocHeaderRoom) / size;
}

void populate(const void* data, std::size_t bytes) {
#if defined(MADV_POPULATE_WRITE)
  const auto page = static_cast<std::uintptr_t>(::sysconf(_SC_PAGESIZE));
  const auto first = reinterpret_cast<std::uintptr_t>(data);
  const std::uintptr_t begin = (first + page - 1) / page * page;
  const std::uintptr_t end = (first + bytes) / page * page;
  if (end > begin) ::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_POPULATE_WRITE);
#else
  (void)data;
  (void)bytes;
#endif
}

}  // namespace magcal::input::detail
