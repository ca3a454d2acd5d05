// The memory of the sample vector: sized for huge pages and faulted in at once, as advice to the
// kernel (without it nothing changes but speed). Internal to input/.
#pragma once

#include <cstddef>

namespace magcal::input::detail {

// Asks for transparent huge pages under a large buffer about to be filled front to back. On
// this project's VM every first touch of a fresh 4 KiB page costs 5-20 us even after it is
// populated (the host backs the page): a 1e5-sample vector, 586 pages, took 8.5 ms of
// task-clock to fill against 4.2 ms on two huge pages. So from 1 MiB on a buffer is worth
// them. The range is widened to whole 4 KiB pages: when malloc mapped the buffer alone the
// page before it is the mapping's first. malloc has already written its header there, and a
// 2 MiB range holding one small page cannot fault in as a huge page, so that range is collapsed
// into one (MADV_COLLAPSE, Linux 6.1: it copies the one page). Advice only: without THP, or where
// madvise refuses, nothing changes.
void advise_huge_pages(const void* data, std::size_t bytes);

// A capacity of at least `count` elements of `size` bytes whose allocation huge pages cover
// whole: from 1 MiB on, rounded up so that malloc maps a multiple of 2 MiB (glibc maps a large
// block alone, its size plus a 16-byte header rounded to pages), which Linux (6.7 on) places on
// a 2 MiB boundary. Elsewhere the mapping is merely a little larger than needed.
std::size_t huge_page_capacity(std::size_t count, std::size_t size);

// Faults in the first `bytes` of a buffer about to be filled, in one call: in this VM every
// first touch of a page traps (perf of a 1e5-line `magcal fit`: 8 % in the stores into the
// sample vector). The kernel zeroes the same pages either way; only the traps go. Advice only:
// before Linux 5.14 (no MADV_POPULATE_WRITE) or where it is refused, the pages fault as before.
void populate(const void* data, std::size_t bytes);

}  // namespace magcal::input::detail
