#pragma once
// A lock-free union-find over a plain uint32 parent array, for unions run concurrently by
// several threads. Links always point from the larger root to the smaller one, so once every
// union is done each set's root is its smallest element, whatever the order of the unions or
// the number of threads: callers get the same result as a sequential union-find that keeps the
// smaller root.
#include <cstdint>
#include <utility>

namespace scanforge::util {

inline std::uint32_t uf_load(const std::uint32_t* p) { return __atomic_load_n(p, __ATOMIC_RELAXED); }

/// Root of x, halving the path on the way: each parent is replaced by its grandparent, which is
/// still an ancestor. A plain (atomic, relaxed) store is enough: x is no root, so no thread
/// links it, and a concurrent halving of x also writes one of its ancestors.
inline std::uint32_t uf_find(std::uint32_t* parent, std::uint32_t x) {
  for (;;) {
    const std::uint32_t p = uf_load(parent + x);
    if (p == x) return x;
    const std::uint32_t g = uf_load(parent + p);
    if (g != p) __atomic_store_n(parent + x, g, __ATOMIC_RELAXED);
    x = g;
  }
}

/// Joins the sets of a and b: the larger root is linked under the smaller one, by a
/// compare-and-swap that fails (and is retried) when another thread linked it first.
inline void uf_unite(std::uint32_t* parent, std::uint32_t a, std::uint32_t b) {
  for (;;) {
    a = uf_find(parent, a);
    b = uf_find(parent, b);
    if (a == b) return;
    if (a < b) std::swap(a, b);
    std::uint32_t expected = a;
    if (__atomic_compare_exchange_n(parent + a, &expected, b, false, __ATOMIC_RELAXED, __ATOMIC_RELAXED)) return;
  }
}

}  // namespace scanforge::util
