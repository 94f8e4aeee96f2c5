#pragma once
// Transparent huge pages for large arrays that are written once right after allocation (voxel
// arrays, extraction outputs): on a virtual machine one page fault per 4 KiB page was a
// measurable share of those stages (perf: ~5% of an extraction, a quarter of loading a volume).
#include <sys/mman.h>

#include <cstddef>
#include <cstdint>

namespace scanforge::util {

/// Advises the kernel to back the 2 MiB-aligned interior of [data, data + bytes) with huge
/// pages; advice only (ignored where THP is off), a no-op for small ranges.
inline void advise_huge_pages(void* data, std::size_t bytes) {
#ifdef MADV_HUGEPAGE
  constexpr std::uintptr_t kHuge = std::uintptr_t(2) << 20;
  if (bytes < 2 * kHuge) return;
  const auto begin = reinterpret_cast<std::uintptr_t>(data);
  const std::uintptr_t a = (begin + kHuge - 1) & ~(kHuge - 1), e = (begin + bytes) & ~(kHuge - 1);
  if (e > a) (void)::madvise(reinterpret_cast<void*>(a), e - a, MADV_HUGEPAGE);
#else
  (void)data;
  (void)bytes;
#endif
}

}  // namespace scanforge::util
