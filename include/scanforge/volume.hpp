#pragma once
/// \file volume.hpp
/// Dense TSDF voxel volume as the white paper specifies: 8-byte voxels (normalised tsdf in
/// [-1, 1], weight in [0, max_weight]), initialised to (1, 0) = "outside, unobserved".
/// Storage is x fastest, then y, then z (index = x + nx * (y + ny * z)), the layout of the
/// saved .npy volumes. Voxel (i, j, k) has its centre at origin_m + voxel_size_m * (i, j, k).
/// A coarse map of 8^3 blocks records which blocks any integration touched, so that later
/// stages can skip untouched space.
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <vector>

#include "scanforge/geometry.hpp"
#include "scanforge/limits.hpp"

namespace scanforge {

struct Voxel {
  float tsdf = 1.0f;
  float weight = 0.0f;
};
static_assert(sizeof(Voxel) == 8, "voxels are 8 bytes");

constexpr int kBlockSide = 8;  ///< voxels per block side

namespace volume_detail {
/// Allocator of the voxel array: asks the kernel for transparent huge pages on large arrays
/// (a 156^3 volume is 7,400 page faults in 4 KiB pages, 15 in 2 MiB ones) and leaves
/// default construction to the owner, so that a loader can read voxels straight into fresh
/// memory instead of writing every voxel twice. TsdfVolume always writes every voxel.
template <class T>
struct VoxelAllocator {
  using value_type = T;
  VoxelAllocator() = default;
  template <class U>
  VoxelAllocator(const VoxelAllocator<U>&) {}
  T* allocate(std::size_t n);
  void deallocate(T* p, std::size_t n);
  template <class U>
  void construct(U*) {}  // no value initialisation: see TsdfVolume's constructors
  template <class U, class... A>
  void construct(U* p, A&&... a) {
    ::new (static_cast<void*>(p)) U(static_cast<A&&>(a)...);
  }
  template <class U>
  bool operator==(const VoxelAllocator<U>&) const { return true; }
};
void* allocate_voxel_bytes(std::size_t bytes);
void free_voxel_bytes(void* p, std::size_t bytes);
template <class T>
T* VoxelAllocator<T>::allocate(std::size_t n) {
  return static_cast<T*>(allocate_voxel_bytes(n * sizeof(T)));
}
template <class T>
void VoxelAllocator<T>::deallocate(T* p, std::size_t n) {
  free_voxel_bytes(p, n * sizeof(T));
}
}  // namespace volume_detail

struct VolumeGeometry {
  Vec3d origin_m;            ///< world position of voxel (0,0,0)'s centre
  double voxel_size_m = 0.002;
  int nx = 0, ny = 0, nz = 0;
  std::size_t voxel_count() const { return std::size_t(nx) * ny * nz; }
  std::size_t bytes() const { return voxel_count() * sizeof(Voxel); }
  int bx() const { return (nx + kBlockSide - 1) / kBlockSide; }
  int by() const { return (ny + kBlockSide - 1) / kBlockSide; }
  int bz() const { return (nz + kBlockSide - 1) / kBlockSide; }
  std::size_t block_count() const { return std::size_t(bx()) * by() * bz(); }
  /// World box spanned by the voxel centres.
  Box3d bounds() const;
};

/// Geometry whose voxel centres cover `box` (metres) at `voxel_size_m`. Throws
/// Error(invalid_input) for an empty box or non-positive voxel size and
/// Error(limit_exceeded) when the volume would exceed `max_bytes`, giving the voxel size
/// that would fit.
VolumeGeometry geometry_for_box(const Box3d& box, double voxel_size_m, std::size_t max_bytes);

class TsdfVolume {
 public:
  TsdfVolume() = default;
  /// Every voxel (1, 0), no block touched or seen empty.
  explicit TsdfVolume(const VolumeGeometry& g);
  struct Uninitialized {};
  /// Voxel values unspecified (blocks as above): for a loader that writes every voxel before
  /// anything reads one.
  TsdfVolume(const VolumeGeometry& g, Uninitialized);
  const VolumeGeometry& geometry() const { return geom_; }
  std::size_t index(int x, int y, int z) const {
    return std::size_t(x) + std::size_t(geom_.nx) * (std::size_t(y) + std::size_t(geom_.ny) * z);
  }
  Voxel& at(int x, int y, int z) { return voxels_[index(x, y, z)]; }
  const Voxel& at(int x, int y, int z) const { return voxels_[index(x, y, z)]; }
  Voxel* data() { return voxels_.data(); }
  const Voxel* data() const { return voxels_.data(); }
  std::size_t size() const { return voxels_.size(); }
  /// One byte per 8^3 block: nonzero when some integration may have changed a voxel in it.
  std::vector<std::uint8_t>& touched_blocks() { return touched_; }
  const std::vector<std::uint8_t>& touched_blocks() const { return touched_; }
  /// Marks every block touched (used after loading a volume from disk).
  void mark_all_touched();
  /// One byte per 8^3 block: nonzero when some frame saw the whole block as empty space (every
  /// voxel centre at least mu in front of the measured surface): space carving at block
  /// resolution, so the extraction knows seen-empty space from never-seen space without the
  /// integration visiting every voxel of the frustum.
  std::vector<std::uint8_t>& free_blocks() { return free_; }
  const std::vector<std::uint8_t>& free_blocks() const { return free_; }

 private:
  VolumeGeometry geom_;
  std::vector<Voxel, volume_detail::VoxelAllocator<Voxel>> voxels_;
  std::vector<std::uint8_t> touched_;
  std::vector<std::uint8_t> free_;
};

/// Saved volumes: NumPy .npy, float32, C order, shape (nz, ny, nx, 2) = (tsdf, weight), with a
/// sidecar JSON (same path, extension .json) holding "origin_m" [x,y,z] and "voxel_size_m".
/// save_volume writes both atomically. load_volume throws Error(invalid_input) naming the
/// file for a malformed header, wrong dtype/shape, truncated data or a bad sidecar, and
/// Error(limit_exceeded) for a shape over limits.max_volume_bytes.
void save_volume(const std::filesystem::path& npy_path, const TsdfVolume& volume);
TsdfVolume load_volume(const std::filesystem::path& npy_path, const Limits& limits = default_limits());

}  // namespace scanforge
