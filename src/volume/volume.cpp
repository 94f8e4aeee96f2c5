// The dense TSDF volume: storage, geometry from a box, and the memory budget check that runs
// before any allocation.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <new>
#include <string>

#include "scanforge/error.hpp"
#include "scanforge/volume.hpp"
#include "util/huge_pages.hpp"

namespace scanforge {

Box3d VolumeGeometry::bounds() const {
  Vec3d hi = origin_m + Vec3d{(nx - 1) * voxel_size_m, (ny - 1) * voxel_size_m, (nz - 1) * voxel_size_m};
  return {origin_m, hi};
}

static std::string fmt_bytes(double b) {
  char buf[64];
  if (b >= 1e9) std::snprintf(buf, sizeof buf, "%.2f GB", b / 1e9);
  else std::snprintf(buf, sizeof buf, "%.1f MB", b / 1e6);
  return buf;
}

VolumeGeometry geometry_for_box(const Box3d& box, double voxel_size_m, std::size_t max_bytes) {
  if (!(voxel_size_m > 0) || !std::isfinite(voxel_size_m))
    throw Error(ErrorKind::invalid_input, "voxel size must be a positive number of metres");
  for (int a = 0; a < 3; ++a)
    if (!std::isfinite(box.min[a]) || !std::isfinite(box.max[a]) || !(box.max[a] > box.min[a]))
      throw Error(ErrorKind::invalid_input,
                  "the volume box is empty or not finite: give --box xmin,ymin,zmin,xmax,ymax,zmax with "
                  "max > min on every axis");
  Vec3d size = box.size();
  double n[3];
  for (int a = 0; a < 3; ++a) n[a] = std::ceil(size[a] / voxel_size_m - 1e-9) + 1;
  const double voxels = n[0] * n[1] * n[2];
  const double bytes = voxels * double(sizeof(Voxel));
  if (n[0] > 1e6 || n[1] > 1e6 || n[2] > 1e6 || bytes > double(max_bytes)) {
    // The voxel size at which the same box fits the budget (volume ~ size^3 / v^3).
    double fit = voxel_size_m * std::cbrt(bytes / double(max_bytes)) * 1.02;
    char buf[512];
    std::snprintf(buf, sizeof buf,
                  "the volume would need %.0f x %.0f x %.0f voxels = %s, over the memory budget of %s; "
                  "use --voxel %.4g or larger, a smaller --box, or raise --max-memory",
                  n[0], n[1], n[2], fmt_bytes(bytes).c_str(), fmt_bytes(double(max_bytes)).c_str(), fit);
    throw Error(ErrorKind::limit_exceeded, buf);
  }
  VolumeGeometry g;
  g.voxel_size_m = voxel_size_m;
  g.nx = int(n[0]);
  g.ny = int(n[1]);
  g.nz = int(n[2]);
  // Centre the grid on the box.
  Vec3d span{(g.nx - 1) * voxel_size_m, (g.ny - 1) * voxel_size_m, (g.nz - 1) * voxel_size_m};
  g.origin_m = box.min - (span - size) * 0.5;
  return g;
}

TsdfVolume::TsdfVolume(const VolumeGeometry& g) : TsdfVolume(g, Uninitialized{}) {
  std::fill(voxels_.begin(), voxels_.end(), Voxel{});
}

TsdfVolume::TsdfVolume(const VolumeGeometry& g, Uninitialized) : geom_(g) {
  if (g.nx <= 0 || g.ny <= 0 || g.nz <= 0 || !(g.voxel_size_m > 0))
    throw Error(ErrorKind::invalid_input, "invalid volume geometry");
  voxels_.resize(g.voxel_count());  // VoxelAllocator: no per-voxel initialisation
  touched_.assign(g.block_count(), 0);
  free_.assign(g.block_count(), 0);
}

namespace volume_detail {

void* allocate_voxel_bytes(std::size_t bytes) {
  void* p = ::operator new(bytes, std::align_val_t(64));
  util::advise_huge_pages(p, bytes);
  return p;
}

void free_voxel_bytes(void* p, std::size_t) { ::operator delete(p, std::align_val_t(64)); }

}  // namespace volume_detail

void TsdfVolume::mark_all_touched() { touched_.assign(geom_.block_count(), 1); }

}  // namespace scanforge
