// Replaces the global operator new/delete to count live heap bytes, so the hostile tests can
// see whether a decoder's memory grows with its input. In its own file so the compiler cannot
// inline these into the tests (and mistake the malloc/free pairing for a new/free mismatch).
#include <malloc.h>

#include <atomic>
#include <cstdlib>
#include <new>

#include "alloc_counter.hpp"

namespace {
std::atomic<std::size_t> g_live_bytes{0};
}  // namespace

namespace magcal::protocol::testing {
std::size_t live_heap_bytes() {
  return g_live_bytes.load();
}
}  // namespace magcal::protocol::testing

void* operator new(std::size_t size) {
  void* p = std::malloc(size == 0 ? 1 : size);
  if (p == nullptr) throw std::bad_alloc();
  g_live_bytes += malloc_usable_size(p);
  return p;
}
void operator delete(void* p) noexcept {
  if (p == nullptr) return;
  g_live_bytes -= malloc_usable_size(p);
  std::free(p);
}
void operator delete(void* p, std::size_t) noexcept {
  operator delete(p);
}
