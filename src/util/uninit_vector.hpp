#pragma once
// A std::vector whose resize() leaves new elements of trivial types uninitialised (they are
// default-initialised, not value-initialised): for scratch arrays that are written in full
// right after they grow, where zero-filling them first is pure cost.
#include <memory>
#include <new>
#include <type_traits>
#include <utility>
#include <vector>

namespace scanforge::util {

template <class T>
struct DefaultInitAllocator : std::allocator<T> {
  template <class U>
  struct rebind {
    using other = DefaultInitAllocator<U>;
  };
  DefaultInitAllocator() = default;
  template <class U>
  DefaultInitAllocator(const DefaultInitAllocator<U>&) noexcept {}
  /// Called by resize(n) for each new element: default-initialise (no zeroing for PODs).
  template <class U>
  void construct(U* p) noexcept(std::is_nothrow_default_constructible_v<U>) {
    ::new (static_cast<void*>(p)) U;
  }
  template <class U, class... Args>
  void construct(U* p, Args&&... args) {
    std::allocator_traits<std::allocator<T>>::construct(static_cast<std::allocator<T>&>(*this), p,
                                                        std::forward<Args>(args)...);
  }
};

template <class T>
using UninitVector = std::vector<T, DefaultInitAllocator<T>>;

}  // namespace scanforge::util
