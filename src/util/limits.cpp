#include "scanforge/limits.hpp"

#include <unistd.h>

namespace scanforge {

std::size_t physical_memory_bytes() {
  long pages = ::sysconf(_SC_PHYS_PAGES);
  long page = ::sysconf(_SC_PAGE_SIZE);
  if (pages <= 0 || page <= 0) return 0;
  return std::size_t(pages) * std::size_t(page);
}

Limits default_limits() {
  Limits l;
  std::size_t phys = physical_memory_bytes();
  // Half of physical memory for the volume, at least 256 MB, at most 64 GB by default.
  std::size_t half = phys / 2;
  if (half < (std::size_t(256) << 20)) half = std::size_t(256) << 20;
  if (half > (std::size_t(64) << 30)) half = std::size_t(64) << 30;
  l.max_volume_bytes = half;
  return l;
}

}  // namespace scanforge
