// CUDA extraction: the CPU extractor's count / scan / emit (src/extract/marching_cubes.cpp)
// with one CUDA block per active 8^3 cell block and one thread per cell, running the same
// per-thread code (src/extract/mc_blocks.hpp over mc_cell.hpp), so the mesh is the CPU's: the
// same vertices in the same order, the same triangles, the same bits.
//
// The host builds the policy-filled field and picks the active blocks (extract_plan.cpp, shared
// with the CPU path), then, in chunks of blocks:
//   1. gathers the chunk's samples (oneTBB) into one of two pinned staging buffers, while the
//      GPU uploads and counts the previous chunk;
//   2. count_cells: each thread classifies its cell (configuration, face decisions, case) and a
//      block-wide exclusive scan (CUB) gives the cell's vertex and triangle offsets in the
//      block; the block's totals are kept.
// Then a device-wide exclusive scan (CUB) over the block totals gives each block's first vertex
// and triangle, and emit_cells writes vertices (position, normal, flags) and triangles straight
// into their final places: a triangle's vertex owned by a cell of a following block is found
// through that block's rank and per-cell offsets. No welding, no sorting. The mesh is copied
// back and finished on the host like the CPU's (extract_plan.cpp: normal fix-up, small
// components, statistics).
#include <cuda_runtime.h>

#include <cub/block/block_scan.cuh>
#include <cub/device/device_scan.cuh>

#include <algorithm>
#include <limits>
#include <mutex>
#include <vector>

#include "backend/cuda/cuda_check.hpp"
#include "backend/cuda_backend.hpp"
#include "extract/extract_plan.hpp"
#include "extract/mc_blocks.hpp"
#include "scanforge/error.hpp"

namespace scanforge::cuda {
namespace {

using mc::kCB;
using mc::kCells;
using mc::kGS;

static_assert(kCells == 512, "one thread per cell of an 8^3 block");

/// Cooperative load of a block's samples into shared memory.
template <class T>
__device__ void load_block(T* dst, const T* __restrict__ src) {
  for (int i = threadIdx.x; i < kGS; i += kCells) dst[i] = src[i];
}

__global__ void __launch_bounds__(kCells)
    count_cells(const mc::Tables* __restrict__ T, const float* __restrict__ samples, std::size_t first_rank,
                const std::int32_t* __restrict__ coords, int nx, int ny, int nz, std::uint16_t* __restrict__ info,
                std::uint16_t* __restrict__ voff, std::uint16_t* __restrict__ toff,
                unsigned long long* __restrict__ block_v, unsigned long long* __restrict__ block_t,
                unsigned long long* __restrict__ ambiguous) {
  using Scan = cub::BlockScan<std::uint32_t, kCells>;
  __shared__ typename Scan::TempStorage scan_tmp;
  __shared__ float val[kGS];
  const std::size_t r = first_rank + blockIdx.x;
  load_block(val, samples + std::size_t(blockIdx.x) * kGS);
  __syncthreads();
  const int n[3] = {nx, ny, nz};
  int ncell[3];
  for (int a = 0; a < 3; ++a) ncell[a] = min(kCB, n[a] + 1 - coords[3 * r + a] * kCB);
  const int ci = threadIdx.x;
  std::uint16_t inf;
  std::uint32_t counts, offset, total;
  int amb;
  mc::count_cell_thread(*T, val, ci, ncell, inf, counts, amb);
  // vertices | triangles << 16: a block has at most 512 * 7 vertices and 512 * 12 triangles,
  // so the packed sums never carry into each other.
  Scan(scan_tmp).ExclusiveSum(counts, offset, total);
  const std::size_t idx = r * kCells + ci;
  info[idx] = inf;
  voff[idx] = std::uint16_t(offset & 0xFFFFu);
  toff[idx] = std::uint16_t(offset >> 16);
  if (ci == 0) {
    block_v[r] = total & 0xFFFFu;
    block_t[r] = total >> 16;
  }
  if (amb) atomicAdd(ambiguous, (unsigned long long)amb);
}

struct EmitArgs {
  const mc::Tables* T;
  const float* samples;
  const std::uint8_t* unobs;
  const std::int32_t* coords;
  const std::int32_t* active_rank;
  int ncb[3];
  int n[3];
  double origin[3];
  double h;
  bool normals;
  const std::uint16_t* info;
  const std::uint16_t* voff;
  const std::uint16_t* toff;
  const std::uint64_t* vbase;
  const std::uint64_t* tbase;
  mc::MeshOut out;
  unsigned* error;
};

__global__ void __launch_bounds__(kCells) emit_cells(EmitArgs a) {
  __shared__ float val[kGS];
  __shared__ std::uint8_t unobs[kGS];
  const std::uint32_t r = blockIdx.x;
  load_block(val, a.samples + std::size_t(r) * kGS);
  load_block(unobs, a.unobs + std::size_t(r) * kGS);
  __syncthreads();
  const int ci = threadIdx.x;
  const std::size_t idx = std::size_t(r) * kCells + ci;
  const std::uint16_t inf = a.info[idx];
  if (inf == 0) return;
  mc::BlockFrame f;
  f.val = val;
  f.unobs = unobs;
  mc::LayoutResolve res;
  res.active_rank = a.active_rank;
  for (int k = 0; k < 3; ++k) {
    f.b0[k] = a.coords[3 * r + k] * kCB;
    f.n[k] = a.n[k];
    f.origin[k] = a.origin[k];
    res.ncb[k] = a.ncb[k];
    res.block[k] = a.coords[3 * r + k];
  }
  f.h = a.h;
  f.normals = a.normals;
  res.rank = r;
  res.info = a.info;
  res.voff = a.voff;
  res.vbase = a.vbase;
  if (!mc::emit_cell_thread(*a.T, f, ci, inf, a.voff[idx], a.toff[idx], a.vbase[r], a.tbase[r], a.out, res))
    atomicOr(a.error, 1u);
}

/// Blocks gathered and uploaded per chunk (about 8.6 KiB of samples each, with the gradient
/// layer): small enough that the host's gather of one chunk overlaps the upload and count of
/// the previous one.
constexpr std::size_t kChunkBlocks = 256;

/// The pinned staging slots, allocated once per process: pinning tens of megabytes for every
/// extraction (the whole surface in one chunk) cost more than the extraction itself.
struct Staging {
  std::mutex busy;
  PinnedBuffer<float> val[2];
  PinnedBuffer<std::uint8_t> unobs[2];
};
Staging& staging() {
  static Staging s;
  return s;
}

class Stream {
 public:
  Stream() { SF_CUDA(cudaStreamCreateWithFlags(&s_, cudaStreamNonBlocking)); }
  ~Stream() { cudaStreamDestroy(s_); }
  Stream(const Stream&) = delete;
  Stream& operator=(const Stream&) = delete;
  operator cudaStream_t() const { return s_; }

 private:
  cudaStream_t s_{};
};

class Event {
 public:
  Event() { SF_CUDA(cudaEventCreateWithFlags(&e_, cudaEventDisableTiming)); }
  ~Event() { cudaEventDestroy(e_); }
  Event(const Event&) = delete;
  Event& operator=(const Event&) = delete;
  operator cudaEvent_t() const { return e_; }

 private:
  cudaEvent_t e_{};
};

}  // namespace

extract_detail::RawSurface extract_cells(const extract_detail::ExtractPlan& plan, const ExtractParams& params) {
  using extract_detail::RawSurface;
  const std::size_t nact = plan.active_count();
  RawSurface raw;
  if (nact == 0) return raw;
  if (nact > std::size_t(std::numeric_limits<int>::max()))
    throw Error(ErrorKind::limit_exceeded, "extract (CUDA): too many active blocks; use a larger voxel size");
  const bool normals = params.compute_normals;
  Stream stream;

  DeviceBuffer<mc::Tables> tables(1);
  SF_CUDA(cudaMemcpyAsync(tables.get(), plan.tables, sizeof(mc::Tables), cudaMemcpyHostToDevice, stream));
  DeviceBuffer<std::int32_t> coords(plan.coords.size()), active_rank(plan.active_rank.size());
  SF_CUDA(cudaMemcpyAsync(coords.get(), plan.coords.data(), plan.coords.size() * sizeof(std::int32_t),
                          cudaMemcpyHostToDevice, stream));
  SF_CUDA(cudaMemcpyAsync(active_rank.get(), plan.active_rank.data(), plan.active_rank.size() * sizeof(std::int32_t),
                          cudaMemcpyHostToDevice, stream));
  DeviceBuffer<float> samples(nact * kGS);
  DeviceBuffer<std::uint8_t> unobs(nact * kGS);
  DeviceBuffer<std::uint16_t> info(nact * kCells), voff(nact * kCells), toff(nact * kCells);
  DeviceBuffer<unsigned long long> block_v(nact + 1), block_t(nact + 1), counters(1);
  DeviceBuffer<std::uint64_t> vbase(nact + 1), tbase(nact + 1);
  DeviceBuffer<unsigned> error(1);
  SF_CUDA(cudaMemsetAsync(block_v.get(), 0, (nact + 1) * sizeof(unsigned long long), stream));
  SF_CUDA(cudaMemsetAsync(block_t.get(), 0, (nact + 1) * sizeof(unsigned long long), stream));
  SF_CUDA(cudaMemsetAsync(counters.get(), 0, sizeof(unsigned long long), stream));
  SF_CUDA(cudaMemsetAsync(error.get(), 0, sizeof(unsigned), stream));

  // Gather (host) overlapped with upload + count (GPU), two staging slots.
  const std::size_t chunk = std::min(nact, kChunkBlocks);
  Staging& st = staging();
  std::lock_guard<std::mutex> staging_lock(st.busy);  // held until the uploads are done
  PinnedBuffer<float>* hval = st.val;
  PinnedBuffer<std::uint8_t>* hunobs = st.unobs;
  Event slot_free[2];
  for (int s = 0; s < 2; ++s) {
    hval[s].resize(kChunkBlocks * kGS);
    hunobs[s].resize(kChunkBlocks * kGS);
    SF_CUDA(cudaEventRecord(slot_free[s], stream));
  }
  int slot = 0;
  for (std::size_t begin = 0; begin < nact; begin += chunk, slot ^= 1) {
    const std::size_t end = std::min(nact, begin + chunk), m = end - begin;
    SF_CUDA(cudaEventSynchronize(slot_free[slot]));
    extract_detail::gather_samples(plan, begin, end, normals, hval[slot].get(), hunobs[slot].get());
    SF_CUDA(cudaMemcpyAsync(samples.get() + begin * kGS, hval[slot].get(), m * kGS * sizeof(float),
                            cudaMemcpyHostToDevice, stream));
    SF_CUDA(cudaMemcpyAsync(unobs.get() + begin * kGS, hunobs[slot].get(), m * kGS, cudaMemcpyHostToDevice, stream));
    SF_CUDA(cudaEventRecord(slot_free[slot], stream));
    count_cells<<<unsigned(m), kCells, 0, stream>>>(tables.get(), samples.get() + begin * kGS, begin, coords.get(),
                                                    plan.n[0], plan.n[1], plan.n[2], info.get(), voff.get(),
                                                    toff.get(), block_v.get(), block_t.get(), counters.get());
    SF_CUDA_LAUNCH("count_cells");
  }

  // Scan over blocks: one more entry than blocks, so the last output is the total.
  std::size_t tmp_bytes = 0;
  SF_CUDA(cub::DeviceScan::ExclusiveSum(nullptr, tmp_bytes, block_v.get(), vbase.get(), int(nact + 1), stream));
  DeviceBuffer<unsigned char> tmp(tmp_bytes);
  SF_CUDA(cub::DeviceScan::ExclusiveSum(tmp.get(), tmp_bytes, block_v.get(), vbase.get(), int(nact + 1), stream));
  SF_CUDA(cub::DeviceScan::ExclusiveSum(tmp.get(), tmp_bytes, block_t.get(), tbase.get(), int(nact + 1), stream));
  std::uint64_t totals[2] = {0, 0};
  SF_CUDA(cudaMemcpyAsync(&totals[0], vbase.get() + nact, sizeof(std::uint64_t), cudaMemcpyDeviceToHost, stream));
  SF_CUDA(cudaMemcpyAsync(&totals[1], tbase.get() + nact, sizeof(std::uint64_t), cudaMemcpyDeviceToHost, stream));
  SF_CUDA(cudaStreamSynchronize(stream));
  const std::uint64_t nv = totals[0], nt = totals[1];
  if (nv >= std::numeric_limits<std::uint32_t>::max() || nt >= std::numeric_limits<std::uint32_t>::max())
    throw Error(ErrorKind::limit_exceeded,
                "extract: the surface has more than 2^32 vertices or triangles; use a larger voxel size");

  // Emit.
  DeviceBuffer<float> pos(nv * 3), nrm(normals ? nv * 3 : 0);
  DeviceBuffer<std::uint8_t> flags(nv);
  DeviceBuffer<std::uint32_t> tris(nt * 3);
  EmitArgs a{};
  a.T = tables.get();
  a.samples = samples.get();
  a.unobs = unobs.get();
  a.coords = coords.get();
  a.active_rank = active_rank.get();
  for (int k = 0; k < 3; ++k) {
    a.ncb[k] = plan.ncb[k];
    a.n[k] = plan.n[k];
  }
  a.origin[0] = plan.geom->origin_m.x;
  a.origin[1] = plan.geom->origin_m.y;
  a.origin[2] = plan.geom->origin_m.z;
  a.h = plan.geom->voxel_size_m;
  a.normals = normals;
  a.info = info.get();
  a.voff = voff.get();
  a.toff = toff.get();
  a.vbase = vbase.get();
  a.tbase = tbase.get();
  a.out = mc::MeshOut{pos.get(), nrm.get(), flags.get(), tris.get()};
  a.error = error.get();
  emit_cells<<<unsigned(nact), kCells, 0, stream>>>(a);
  SF_CUDA_LAUNCH("emit_cells");

  static_assert(sizeof(Vec3f) == 3 * sizeof(float) && sizeof(std::array<std::uint32_t, 3>) == 3 * sizeof(std::uint32_t),
                "mesh arrays are copied as flat float / uint32 arrays");
  extract_detail::resize_fresh(raw.mesh.positions, nv);
  SF_CUDA(cudaMemcpyAsync(raw.mesh.positions.data(), pos.get(), nv * 3 * sizeof(float), cudaMemcpyDeviceToHost, stream));
  if (normals) {
    extract_detail::resize_fresh(raw.mesh.normals, nv);
    SF_CUDA(cudaMemcpyAsync(raw.mesh.normals.data(), nrm.get(), nv * 3 * sizeof(float), cudaMemcpyDeviceToHost, stream));
  }
  extract_detail::resize_fresh(raw.mesh.triangles, nt);
  SF_CUDA(cudaMemcpyAsync(raw.mesh.triangles.data(), tris.get(), nt * 3 * sizeof(std::uint32_t),
                          cudaMemcpyDeviceToHost, stream));
  extract_detail::resize_fresh(raw.flags, nv);
  SF_CUDA(cudaMemcpyAsync(raw.flags.data(), flags.get(), nv, cudaMemcpyDeviceToHost, stream));
  unsigned long long amb = 0;
  unsigned err = 0;
  SF_CUDA(cudaMemcpyAsync(&amb, counters.get(), sizeof amb, cudaMemcpyDeviceToHost, stream));
  SF_CUDA(cudaMemcpyAsync(&err, error.get(), sizeof err, cudaMemcpyDeviceToHost, stream));
  SF_CUDA(cudaStreamSynchronize(stream));
  if (err) throw Error(ErrorKind::internal, "extract (CUDA): a triangle refers to a vertex no cell created (bug)");
  raw.ambiguous_faces = std::size_t(amb);
  return raw;
}

}  // namespace scanforge::cuda
