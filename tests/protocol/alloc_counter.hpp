// Live heap bytes allocated through operator new (alloc_counter.cpp replaces it).
#pragma once

#include <cstddef>

namespace magcal::protocol::testing {
std::size_t live_heap_bytes();
}  // namespace magcal::protocol::testing
