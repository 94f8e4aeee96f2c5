#pragma once
// Chebyshev (8-neighbour) distance transform of an image, in place: two chamfer passes with
// unit steps give the exact distance, in pixels, to the nearest pixel holding 0. Pixels start
// at 0 (a seed) or at a cap larger than any distance of interest.
#include <algorithm>
#include <cstddef>
#include <vector>

namespace scanforge::util {

inline void chebyshev_distance(std::vector<int>& dist, int w, int h) {
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      int& d = dist[std::size_t(y) * w + x];
      if (x > 0) d = std::min(d, dist[std::size_t(y) * w + x - 1] + 1);
      if (y > 0) {
        const std::size_t up = std::size_t(y - 1) * w + x;
        d = std::min(d, dist[up] + 1);
        if (x > 0) d = std::min(d, dist[up - 1] + 1);
        if (x + 1 < w) d = std::min(d, dist[up + 1] + 1);
      }
    }
  for (int y = h - 1; y >= 0; --y)
    for (int x = w - 1; x >= 0; --x) {
      int& d = dist[std::size_t(y) * w + x];
      if (x + 1 < w) d = std::min(d, dist[std::size_t(y) * w + x + 1] + 1);
      if (y + 1 < h) {
        const std::size_t dn = std::size_t(y + 1) * w + x;
        d = std::min(d, dist[dn] + 1);
        if (x > 0) d = std::min(d, dist[dn - 1] + 1);
        if (x + 1 < w) d = std::min(d, dist[dn + 1] + 1);
      }
    }
}

}  // namespace scanforge::util
