// CPU integration that touches only what a frame sees.
//
// Pass 1 walks the depth image: for every valid pixel the segment [d - mu, d + mu + behind]
// along its ray (the truncation band and the occupied band behind it) is sampled (at most
// half a block apart) and the 8^3 blocks it passes through are collected, each block once per
// frame (an atomic frame stamp per block). Pass 2 runs the shared per-voxel update
// (core/tsdf_math.hpp) over the voxels of those blocks only, in parallel over blocks. Each
// voxel is written by exactly one task and frames are applied in order, so the result is
// identical for any thread count. Pass 3 carves, at block resolution, the blocks that at
// least carve_frames frames have seen entirely empty (one frame is not enough: a heavy-tailed
// depth that reads centimetres too far would carve the object's inside); it reads only the
// frame and writes only the carving arrays, so it runs alongside pass 2.
//
// On x86-64 CPUs with AVX2 each pass also runs eight at a time in vector lanes (pixels in pass
// 1, the voxels of a block row in pass 2, two rows interleaved, blocks in pass 3), with the
// shared functions' float operations in the same order and no FMA, so both paths give
// bitwise the same volume (tests/integrate checks each against the per-voxel and per-block
// functions, on both paths; SCANFORGE_NO_AVX2=1 forces the portable one).
#include "integrate/cpu_integrator.hpp"

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <string_view>
#include <vector>

#include "core/tsdf_math.hpp"
#include "integrate/frame_blocks.hpp"
#include "integrate/frame_params.hpp"
#include "scanforge/error.hpp"

namespace scanforge {
namespace {

/// What pass 2 needs to update the voxels of one block for one frame.
struct BlockJob {
  const core::CameraF* cam;
  const core::GridInCameraF* gc;
  const float* depth;
  const std::uint8_t* conf;   // or nullptr
  const float* depth_weight;  // with conf, per pixel (depth, weight), 0 for a depth out of range (AVX2), or nullptr
  const core::IntegrateParamsF* p;
  Voxel* vox;
  int nx, ny, nz;
  int nbx, nby;  // blocks along x and y

  /// Voxel ranges [x0, x1) x [y0, y1) x [z0, z1) of block b (the grid's last blocks are partial).
  void extent(std::uint32_t b, int& x0, int& y0, int& z0, int& x1, int& y1, int& z1) const {
    x0 = int(b % unsigned(nbx)) * kBlockSide;
    y0 = int((b / unsigned(nbx)) % unsigned(nby)) * kBlockSide;
    z0 = int(b / (unsigned(nbx) * unsigned(nby))) * kBlockSide;
    x1 = std::min(x0 + kBlockSide, nx);
    y1 = std::min(y0 + kBlockSide, ny);
    z1 = std::min(z0 + kBlockSide, nz);
  }
};

/// The voxels of the block a worker updates next, asked for one plane (8 row pieces) at a
/// time while the planes of the current block are updated: the 8 planes of a block lie far
/// apart in the grid, a pattern no hardware prefetcher follows. A row piece (8 voxels of 8
/// bytes) spans two cache lines unless nx is a multiple of 8, so both ends are asked for. All
/// 64 pieces asked for at once before the block gained little where the volume does not fit
/// in the cache; spread over the planes they hide most of the misses (BENCHMARKS.md,
/// "Integration on a Zen 1").
struct NextBlock {
  const Voxel* first = nullptr;  // its first voxel, or nullptr for none
  int planes = 0, rows = 0, last = 0;
  std::size_t row_stride = 0, plane_stride = 0;

  NextBlock(const BlockJob& j, const std::uint32_t* b) {
    if (!b) return;
    int x0, y0, z0, x1, y1, z1;
    j.extent(*b, x0, y0, z0, x1, y1, z1);
    row_stride = std::size_t(j.nx);
    plane_stride = std::size_t(j.nx) * std::size_t(j.ny);
    first = j.vox + (std::size_t(x0) + row_stride * std::size_t(y0) + plane_stride * std::size_t(z0));
    planes = z1 - z0;
    rows = y1 - y0;
    last = x1 - x0 - 1;
  }
  /// Asks for plane k (0 = the block's first) of the block, for writing. Always inlined: GCC
  /// 12 finds a function that only prefetches free of side effects and drops its calls (the
  /// block-ahead prefetch this replaces was never in the binary).
  __attribute__((always_inline)) void prefetch_plane(int k) const {
    if (k >= planes) return;
    const Voxel* plane = first + plane_stride * std::size_t(k);
    for (int y = 0; y < rows; ++y) {
      const Voxel* piece = plane + row_stride * std::size_t(y);
      __builtin_prefetch(piece, 1);
      __builtin_prefetch(piece + last, 1);
    }
  }
};

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define SF_HAVE_AVX2_PATH 1
/// The lanes of update_rows_avx2 hold the voxels of a row in the order 0 1 4 5 2 3 6 7: what
/// one shuffle of the row's (tsdf, weight) pairs gives and one unpack undoes.
#define SF_ROW_LANES 0, 1, 4, 5, 2, 3, 6, 7

/// What every row of a block shares in update_rows_avx2: the frame's constants in lanes, and
/// the lanes' x * a0 (the block's voxel columns, x0 + lane order, times the grid's x axis in
/// camera space), computed once per block.
struct RowLanes {
  __m256 xa[3];
  __m256 fx, fy, cx, cy, Wf, Hf;
  __m256i W;
  __m256 min_d, max_d, conf2, neg_trunc, neg_band_end, behind_weight, inv_trunc, max_weight, behind_max_weight;
};

__attribute__((target("avx2"))) inline RowLanes row_lanes(const BlockJob& j, int x0) {
  const core::CameraF& cam = *j.cam;
  const core::IntegrateParamsF& p = *j.p;
  RowLanes L;
  const __m256 x = _mm256_cvtepi32_ps(_mm256_add_epi32(_mm256_set1_epi32(x0), _mm256_setr_epi32(SF_ROW_LANES)));
  for (int k = 0; k < 3; ++k) L.xa[k] = _mm256_mul_ps(x, _mm256_set1_ps(j.gc->a0[k]));
  L.fx = _mm256_set1_ps(cam.fx);
  L.fy = _mm256_set1_ps(cam.fy);
  L.cx = _mm256_set1_ps(cam.cx);
  L.cy = _mm256_set1_ps(cam.cy);
  L.Wf = _mm256_set1_ps(float(cam.width));
  L.Hf = _mm256_set1_ps(float(cam.height));
  L.W = _mm256_set1_epi32(cam.width);
  L.min_d = _mm256_set1_ps(p.min_depth_m);
  L.max_d = _mm256_set1_ps(p.max_depth_m);
  L.conf2 = _mm256_set1_ps(p.conf_weight[2]);
  L.neg_trunc = _mm256_set1_ps(-p.trunc_m);
  L.neg_band_end = _mm256_set1_ps(-p.trunc_m - p.behind_m);
  L.behind_weight = _mm256_set1_ps(p.behind_weight);
  L.inv_trunc = _mm256_set1_ps(p.inv_trunc);
  L.max_weight = _mm256_set1_ps(p.max_weight);
  L.behind_max_weight = _mm256_set1_ps(p.behind_max_weight);
  return L;
}

/// N full rows of 8 voxels (x0 .. x0 + 7 of the rows whose camera points are rc[r]) in AVX2
/// lanes: core::grid_voxel_in_camera, core::project_pixel and core::integrate_voxel_at with
/// the same float operations in the same order (no FMA), so every voxel gets bitwise the value
/// of the per-voxel functions (a test checks the block loop against them voxel for voxel).
/// The rows' steps are interleaved so that their independent latency chains (a division, a
/// gather, a division) overlap. Voxels not updated are stored back unchanged rather than
/// branched around: which rows have none follows the surface and would be mispredicted.
/// kPairs (frames with confidence): each pixel's depth and weight are gathered as one pair
/// from j.depth_weight; otherwise the depth alone, every pixel weighing conf_weight[2].
/// kSoftGather: the gathers as scalar loads of the lanes' pixels (use_soft_gather()); the same
/// values in the same lanes.
template <int N, bool kPairs, bool kSoftGather>
__attribute__((target("avx2"), always_inline)) inline std::size_t update_rows_avx2(Voxel* const* row,
                                                                                 const float (*rc)[3],
                                                                                 const BlockJob& j,
                                                                                 const RowLanes& L) {
  const core::IntegrateParamsF& p = *j.p;
  const __m256 half = _mm256_set1_ps(0.5f), zero = _mm256_setzero_ps(), minus1 = _mm256_set1_ps(-1.0f);
  __m256 zc[N], d[N], w_pix[N];
  __m256i in[N];
  bool any_in = false;
  for (int r = 0; r < N; ++r) {
    const __m256 xc = _mm256_add_ps(_mm256_set1_ps(rc[r][0]), L.xa[0]);
    const __m256 yc = _mm256_add_ps(_mm256_set1_ps(rc[r][1]), L.xa[1]);
    zc[r] = _mm256_add_ps(_mm256_set1_ps(rc[r][2]), L.xa[2]);
    // project_pixel then in_image: the pixel is (trunc(ru), trunc(rv)) of the rounded
    // projection, in the image iff the voxel is in front of the camera and 0 <= ru < width,
    // 0 <= rv < height (for ru >= 0, trunc(ru) < width iff ru < width; NaN compares false).
    // project_pixel's clamped values for the other voxels are never used.
    const __m256 inv_z = _mm256_div_ps(_mm256_set1_ps(1.0f), zc[r]);
    const __m256 ru = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(_mm256_mul_ps(L.fx, xc), inv_z), L.cx), half);
    const __m256 rv = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(_mm256_mul_ps(L.fy, yc), inv_z), L.cy), half);
    const __m256 in_f = _mm256_and_ps(
        _mm256_and_ps(_mm256_cmp_ps(zc[r], zero, _CMP_GT_OQ),
                      _mm256_and_ps(_mm256_cmp_ps(ru, zero, _CMP_GE_OQ), _mm256_cmp_ps(rv, zero, _CMP_GE_OQ))),
        _mm256_and_ps(_mm256_cmp_ps(ru, L.Wf, _CMP_LT_OQ), _mm256_cmp_ps(rv, L.Hf, _CMP_LT_OQ)));
    in[r] = _mm256_castps_si256(in_f);
    const __m256i u = _mm256_cvttps_epi32(ru), v = _mm256_cvttps_epi32(rv);
    any_in = any_in || !_mm256_testz_si256(in[r], in[r]);
    // Pixel index, 0 (a valid pixel, its value unused) where the voxel is outside the image.
    const __m256i q = _mm256_and_si256(_mm256_add_epi32(_mm256_mullo_epi32(v, L.W), u), in[r]);
    // The lanes' pixel indices for the loads one by one (kSoftGather).
    alignas(32) std::int32_t qi[8];
    if (kSoftGather) _mm256_store_si256(reinterpret_cast<__m256i*>(qi), q);
    if (kPairs) {
      // Lanes 0 1 4 5 in A and 2 3 6 7 in B, one (depth, weight) pair each (one gather per
      // register, or four loads): one shuffle then puts the depths, another the weights, back
      // in lane order. (The gathers' masked form, all lanes on: the plain one starts from an
      // undefined register, which GCC 12 warns about.)
      __m256 A, B;
      if (kSoftGather) {
        auto pair = [&](int lane) {
          std::int64_t v64;
          std::memcpy(&v64, j.depth_weight + 2 * std::size_t(qi[lane]), sizeof v64);
          return v64;
        };
        A = _mm256_castsi256_ps(_mm256_setr_epi64x(pair(0), pair(1), pair(4), pair(5)));
        B = _mm256_castsi256_ps(_mm256_setr_epi64x(pair(2), pair(3), pair(6), pair(7)));
      } else {
        const __m256i qp = _mm256_permutevar8x32_epi32(q, _mm256_setr_epi32(SF_ROW_LANES));
        const double* dw = reinterpret_cast<const double*>(j.depth_weight);
        const __m256d all = _mm256_castsi256_pd(_mm256_set1_epi32(-1)), none = _mm256_setzero_pd();
        A = _mm256_castpd_ps(_mm256_mask_i32gather_pd(none, dw, _mm256_castsi256_si128(qp), all, 8));
        B = _mm256_castpd_ps(_mm256_mask_i32gather_pd(none, dw, _mm256_extracti128_si256(qp, 1), all, 8));
      }
      d[r] = _mm256_shuffle_ps(A, B, _MM_SHUFFLE(2, 0, 2, 0));
      w_pix[r] = _mm256_shuffle_ps(A, B, _MM_SHUFFLE(3, 1, 3, 1));
    } else {
      const float* dp = j.depth;
      d[r] = kSoftGather ? _mm256_setr_ps(dp[qi[0]], dp[qi[1]], dp[qi[2]], dp[qi[3]], dp[qi[4]], dp[qi[5]], dp[qi[6]],
                                          dp[qi[7]])
                         : _mm256_i32gather_ps(dp, q, 4);
      w_pix[r] = L.conf2;
      // integrate_voxel_at's depth range test (with pairs it is in the weight).
      in[r] = _mm256_and_si256(in[r], _mm256_castps_si256(_mm256_and_ps(_mm256_cmp_ps(d[r], L.min_d, _CMP_GE_OQ),
                                                                         _mm256_cmp_ps(d[r], L.max_d, _CMP_LE_OQ))));
    }
  }
  if (!any_in) return 0;
  std::size_t n_up = 0;
  for (int r = 0; r < N; ++r) {
    const __m256 sdf = _mm256_sub_ps(d[r], zc[r]);
    const __m256 behind = _mm256_cmp_ps(sdf, L.neg_trunc, _CMP_LT_OQ);
    const __m256 w = _mm256_blendv_ps(w_pix[r], _mm256_mul_ps(w_pix[r], L.behind_weight), behind);
    __m256 ok = _mm256_castsi256_ps(in[r]);
    ok = _mm256_andnot_ps(_mm256_andnot_ps(_mm256_cmp_ps(sdf, L.neg_band_end, _CMP_GE_OQ), behind),
                          ok);  // behind the band and beyond the occupied band: skipped
    ok = _mm256_and_ps(ok, _mm256_cmp_ps(w, _mm256_setzero_ps(), _CMP_GT_OQ));
    // tsdf_update: clamp(sdf / mu, -1, 1) (min/max give the ternaries' values for every
    // number; NaN lanes are never kept), the weighted average, the capped weight.
    const __m256 a = _mm256_loadu_ps(&row[r][0].tsdf), b = _mm256_loadu_ps(&row[r][4].tsdf);
    const __m256 t = _mm256_shuffle_ps(a, b, _MM_SHUFFLE(2, 0, 2, 0));
    const __m256 W = _mm256_shuffle_ps(a, b, _MM_SHUFFLE(3, 1, 3, 1));
    const __m256 dn = _mm256_min_ps(_mm256_max_ps(_mm256_mul_ps(sdf, L.inv_trunc), minus1), _mm256_set1_ps(1.0f));
    const __m256 Wn = _mm256_add_ps(W, w);
    const __m256 tn = _mm256_div_ps(_mm256_add_ps(_mm256_mul_ps(W, t), _mm256_mul_ps(w, dn)), Wn);
    __m256 wn = _mm256_min_ps(Wn, L.max_weight);
    // core::band_capped_weight in the band's lanes (those not seen free unless
    // behind_limit_free): min(wn, W > limit ? W : limit).
    if (p.behind_max_weight > 0.0f) {
      __m256 capped = behind;
      if (!p.behind_limit_free)
        capped = _mm256_andnot_ps(_mm256_and_ps(_mm256_cmp_ps(W, zero, _CMP_GT_OQ), _mm256_cmp_ps(t, zero, _CMP_GT_OQ)),
                                  capped);
      wn = _mm256_blendv_ps(wn, _mm256_min_ps(wn, _mm256_max_ps(W, L.behind_max_weight)), capped);
    }
    // The lanes not updated keep their bits (blendv copies them, NaN included).
    const __m256 t2 = _mm256_blendv_ps(t, tn, ok), W2 = _mm256_blendv_ps(W, wn, ok);
    _mm256_storeu_ps(&row[r][0].tsdf, _mm256_unpacklo_ps(t2, W2));
    _mm256_storeu_ps(&row[r][4].tsdf, _mm256_unpackhi_ps(t2, W2));
    n_up += std::size_t(__builtin_popcount(unsigned(_mm256_movemask_ps(ok))));
  }
  return n_up;
}

/// Pass 2 for a block whose rows are full (8 voxels from x0; the grid's last blocks along x
/// may not be, and take the portable loop), two rows at a time in AVX2 lanes. Returns the
/// number of voxels updated.
template <bool kPairs, bool kSoftGather>
__attribute__((target("avx2"))) std::size_t update_full_block_avx2(const BlockJob& j, int x0, int y0, int z0, int y1,
                                                                   int z1, const NextBlock& next) {
  const RowLanes L = row_lanes(j, x0);
  std::size_t n_up = 0;
  constexpr int kPair = 2;
  for (int z = z0; z < z1; ++z) {
    next.prefetch_plane(z - z0);
    int y = y0;
    auto rows_at = [&](int n, Voxel** row, float (*rc)[3]) {
      for (int r = 0; r < n; ++r) {
        row[r] = j.vox + (std::size_t(x0) + std::size_t(j.nx) * (std::size_t(y + r) + std::size_t(j.ny) * z));
        core::grid_row_in_camera(*j.gc, y + r, z, rc[r]);
      }
    };
    for (; y + kPair <= y1; y += kPair) {
      Voxel* row[kPair];
      float rc[kPair][3];
      rows_at(kPair, row, rc);
      n_up += update_rows_avx2<kPair, kPairs, kSoftGather>(row, rc, j, L);
    }
    for (; y < y1; ++y) {
      Voxel* row[1];
      float rc[1][3];
      rows_at(1, row, rc);
      n_up += update_rows_avx2<1, kPairs, kSoftGather>(row, rc, j, L);
    }
  }
  return n_up;
}

/// The per-pixel arrays of a frame with confidence for pixels [0, n) of a row, eight at a time
/// (the rest is left to the caller): each pixel's confidence weight conf_weight[min(conf, 2)]
/// into w, and (depth, weight) pairs into dw with the weight 0 where the depth is outside
/// [min_depth, max_depth] (NaN included). Returns the number of pixels done.
__attribute__((target("avx2"))) int pixel_weights_avx2(const std::uint8_t* conf, const float* depth, int n,
                                                       const core::IntegrateParamsF& p, float* w, float* dw) {
  const __m256 table = _mm256_setr_ps(p.conf_weight[0], p.conf_weight[1], p.conf_weight[2], p.conf_weight[2],
                                      p.conf_weight[2], p.conf_weight[2], p.conf_weight[2], p.conf_weight[2]);
  const __m256 lo_d = _mm256_set1_ps(p.min_depth_m), hi_d = _mm256_set1_ps(p.max_depth_m);
  int u = 0;
  for (; u + 8 <= n; u += 8) {
    const __m128i c8 = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(conf + u));
    const __m256i c = _mm256_min_epu32(_mm256_cvtepu8_epi32(c8), _mm256_set1_epi32(2));
    const __m256 wt = _mm256_permutevar8x32_ps(table, c);
    const __m256 d = _mm256_loadu_ps(depth + u);
    const __m256 in = _mm256_and_ps(_mm256_cmp_ps(d, lo_d, _CMP_GE_OQ), _mm256_cmp_ps(d, hi_d, _CMP_LE_OQ));
    const __m256 wz = _mm256_and_ps(wt, in);
    _mm256_storeu_ps(w + u, wt);
    const __m256 a = _mm256_unpacklo_ps(d, wz), b = _mm256_unpackhi_ps(d, wz);  // pixels 0 1 4 5 / 2 3 6 7
    _mm256_storeu_ps(dw + 2 * u, _mm256_permute2f128_ps(a, b, 0x20));
    _mm256_storeu_ps(dw + 2 * u + 8, _mm256_permute2f128_ps(a, b, 0x31));
  }
  return u;
}

/// Pass 1 for 8 pixels of a row (u0 .. u0 + 7) in AVX2 lanes: the block of every sample of
/// each pixel's segment, as core::block_on_ray computes it (the same float operations, no
/// FMA), into blocks[s][lane], for `samples` <= kMaxLaneSamples; fresh[s] has a bit for each
/// lane whose sample s falls in a block that neither the pixel before it (in this group, or
/// the last of the previous group: carry[s]) nor its own sample s - 1 fell in. Only those
/// need claiming: the others were claimed a moment earlier (the frame's block set, and so
/// the sorted list, do not depend on the order or repetition of claims). Returns whether any
/// lane's pixel is usable (depth in range, non-zero confidence weight).
constexpr int kMaxLaneSamples = 64;
__attribute__((target("avx2"))) bool pixel_blocks_avx2(const float* depth_row, const float* weight_row,
                                                       const float* rx, float ry, const core::GridRaysF& G,
                                                       const core::BlockGridF& g, const core::IntegrateParamsF& p,
                                                       const float* offset, int samples,
                                                       std::int32_t (*blocks)[8], int* fresh, std::int32_t* carry) {
  const __m256 d = _mm256_loadu_ps(depth_row);
  __m256 ok = _mm256_and_ps(_mm256_cmp_ps(d, _mm256_set1_ps(p.min_depth_m), _CMP_GE_OQ),
                            _mm256_cmp_ps(d, _mm256_set1_ps(p.max_depth_m), _CMP_LE_OQ));
  if (weight_row) ok = _mm256_and_ps(ok, _mm256_cmp_ps(_mm256_loadu_ps(weight_row), _mm256_setzero_ps(), _CMP_GT_OQ));
  if (_mm256_movemask_ps(ok) == 0) {
    for (int s = 0; s < samples; ++s) carry[s] = -1;
    return false;
  }
  // core::pixel_ray: d_k = (rx ax_k + ry ay_k) + az_k.
  const __m256 vrx = _mm256_loadu_ps(rx), vry = _mm256_set1_ps(ry);
  __m256 o[3], dir[3];
  for (int k = 0; k < 3; ++k) {
    o[k] = _mm256_set1_ps(G.o[k]);
    dir[k] = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(vrx, _mm256_set1_ps(G.ax[k])),
                                         _mm256_mul_ps(vry, _mm256_set1_ps(G.ay[k]))),
                           _mm256_set1_ps(G.az[k]));
  }
  const __m256 near = _mm256_sub_ps(_mm256_sub_ps(d, _mm256_set1_ps(p.trunc_m)), _mm256_set1_ps(p.front_m));
  const __m256i nb[3] = {_mm256_set1_epi32(g.nbx), _mm256_set1_epi32(g.nby), _mm256_set1_epi32(g.nbz)};
  const __m256 zero = _mm256_setzero_ps(), eighth = _mm256_set1_ps(1.0f / 8.0f);
  const __m256i none = _mm256_set1_epi32(-1), shift = _mm256_setr_epi32(0, 0, 1, 2, 3, 4, 5, 6);
  __m256i before = none;  // sample s - 1's blocks
  for (int s = 0; s < samples; ++s) {
    const __m256 z = _mm256_add_ps(near, _mm256_set1_ps(offset[s]));
    __m256i in = _mm256_castps_si256(_mm256_and_ps(ok, _mm256_cmp_ps(z, zero, _CMP_GT_OQ)));
    __m256i b[3];
    for (int k = 0; k < 3; ++k) {
      const __m256 f = _mm256_add_ps(o[k], _mm256_mul_ps(z, dir[k]));
      b[k] = _mm256_cvttps_epi32(_mm256_mul_ps(f, eighth));
      in = _mm256_and_si256(in, _mm256_castps_si256(_mm256_cmp_ps(f, zero, _CMP_GE_OQ)));
      in = _mm256_and_si256(in, _mm256_and_si256(_mm256_cmpgt_epi32(nb[k], b[k]),
                                                 _mm256_cmpgt_epi32(b[k], _mm256_set1_epi32(-1))));
    }
    const __m256i idx = _mm256_add_epi32(
        b[0], _mm256_mullo_epi32(nb[0], _mm256_add_epi32(b[1], _mm256_mullo_epi32(nb[1], b[2]))));
    const __m256i blk = _mm256_blendv_epi8(none, idx, in);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(blocks[s]), blk);
    // The previous pixel's sample s: lane i - 1, and for lane 0 the previous group's lane 7.
    const __m256i left = _mm256_blend_epi32(_mm256_permutevar8x32_epi32(blk, shift), _mm256_set1_epi32(carry[s]), 1);
    const __m256i seen = _mm256_or_si256(_mm256_cmpeq_epi32(blk, left), _mm256_cmpeq_epi32(blk, before));
    fresh[s] = _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_andnot_si256(seen, in)));
    carry[s] = _mm256_extract_epi32(blk, 7);
    before = blk;
  }
  return true;
}

/// core::block_view of the eight blocks (bx0 .. bx0 + 7, by, bz) in AVX2 lanes, the same
/// float operations in the same order: the views into views[lane], and the lanes whose
/// block is entirely in front of the camera as the result's bits.
__attribute__((target("avx2"))) int block_views_avx2(const core::BlockGridF& g, const core::CameraF& cam,
                                                     const core::IntegrateParamsF& p, int bx0, int by, int bz,
                                                     core::BlockView* views) {
  const __m256i x8 = _mm256_slli_epi32(_mm256_add_epi32(_mm256_set1_epi32(bx0), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7)), 3);
  __m256 front = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
  __m256 umin = _mm256_set1_ps(1e30f), umax = _mm256_set1_ps(-1e30f), vmin = umin, vmax = umax,
         zmax = _mm256_setzero_ps();
  const float* T = cam.T_cw;
  for (int c = 0; c < 8; ++c) {
    const __m256 xw = _mm256_add_ps(
        _mm256_set1_ps(g.origin[0]),
        _mm256_mul_ps(_mm256_set1_ps(g.voxel_size),
                      _mm256_cvtepi32_ps(_mm256_add_epi32(x8, _mm256_set1_epi32((c & 1) ? 7 : 0)))));
    const float yw = g.origin[1] + g.voxel_size * float(by * 8 + ((c & 2) ? 7 : 0));
    const float zw = g.origin[2] + g.voxel_size * float(bz * 8 + ((c & 4) ? 7 : 0));
    __m256 q[3];
    for (int k = 0; k < 3; ++k)  // transform_point: ((T0 x + T1 y) + T2 z) + T3
      q[k] = _mm256_add_ps(_mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(_mm256_set1_ps(T[4 * k]), xw),
                                                       _mm256_set1_ps(T[4 * k + 1] * yw)),
                                         _mm256_set1_ps(T[4 * k + 2] * zw)),
                           _mm256_set1_ps(T[4 * k + 3]));
    front = _mm256_and_ps(front, _mm256_cmp_ps(q[2], _mm256_set1_ps(p.min_depth_m), _CMP_GT_OQ));
    const __m256 iz = _mm256_div_ps(_mm256_set1_ps(1.0f), q[2]);
    const __m256 u = _mm256_add_ps(_mm256_mul_ps(_mm256_mul_ps(_mm256_set1_ps(cam.fx), q[0]), iz), _mm256_set1_ps(cam.cx));
    const __m256 v = _mm256_add_ps(_mm256_mul_ps(_mm256_mul_ps(_mm256_set1_ps(cam.fy), q[1]), iz), _mm256_set1_ps(cam.cy));
    umin = _mm256_min_ps(u, umin);  // u < umin ? u : umin, as the scalar code
    umax = _mm256_max_ps(u, umax);
    vmin = _mm256_min_ps(v, vmin);
    vmax = _mm256_max_ps(v, vmax);
    zmax = _mm256_max_ps(q[2], zmax);
  }
  alignas(32) float a[5][8];
  _mm256_store_ps(a[0], umin);
  _mm256_store_ps(a[1], umax);
  _mm256_store_ps(a[2], vmin);
  _mm256_store_ps(a[3], vmax);
  _mm256_store_ps(a[4], zmax);
  for (int i = 0; i < 8; ++i) views[i] = {a[0][i], a[1][i], a[2][i], a[3][i], a[4][i]};
  return _mm256_movemask_ps(front);
}
#endif

/// Pass 2 of a block with full rows in AVX2 lanes: one of the four forms of
/// update_full_block_avx2, chosen once per frame (full_block_update).
using FullBlockUpdate = std::size_t (*)(const BlockJob&, int x0, int y0, int z0, int y1, int z1, const NextBlock&);

/// The form for a frame: with the (depth, weight) pairs or the depth alone, with soft or hardware
/// gathers; nullptr where the AVX2 lanes are off or not built.
FullBlockUpdate full_block_update(bool avx2, bool pairs, bool soft_gather) {
#ifdef SF_HAVE_AVX2_PATH
  if (!avx2) return nullptr;
  if (pairs) return soft_gather ? &update_full_block_avx2<true, true> : &update_full_block_avx2<true, false>;
  return soft_gather ? &update_full_block_avx2<false, true> : &update_full_block_avx2<false, false>;
#else
  (void)avx2;
  (void)pairs;
  (void)soft_gather;
  return nullptr;
#endif
}

/// Pass 2 for block b: each row of voxels in two steps, every voxel's pixel (project_pixel,
/// branch-free and vectorised), then the update of those that project into the image
/// (integrate_voxel_at). Full rows take `full` (the AVX2 lanes) where the frame has one.
/// Asks for the voxels of `next` plane by plane meanwhile. Returns the number of voxels updated.
std::size_t update_block(const BlockJob& j, std::uint32_t b, FullBlockUpdate full, const NextBlock& next) {
  const core::CameraF& cam = *j.cam;
  const core::GridInCameraF& gc = *j.gc;
  int x0, y0, z0, x1, y1, z1;
  j.extent(b, x0, y0, z0, x1, y1, z1);
  const int n = x1 - x0;
  if (full && n == kBlockSide) return full(j, x0, y0, z0, y1, z1, next);
  std::size_t n_up = 0;
  for (int z = z0; z < z1; ++z) {
    next.prefetch_plane(z - z0);
    for (int y = y0; y < y1; ++y) {
      Voxel* row = j.vox + (std::size_t(x0) + std::size_t(j.nx) * (std::size_t(y) + std::size_t(j.ny) * z));
      float rc[3];
      core::grid_row_in_camera(gc, y, z, rc);
      int pu[kBlockSide], pv[kBlockSide];
      float pz[kBlockSide];
      for (int i = 0; i < kBlockSide; ++i) {
        float xc, yc, zc;
        core::grid_voxel_in_camera(gc, rc, x0 + i, xc, yc, zc);
        core::project_pixel(cam, xc, yc, zc, pu[i], pv[i]);
        pz[i] = zc;
      }
      for (int i = 0; i < n; ++i) {
        if (!core::in_image(cam, pu[i], pv[i])) continue;
        n_up += core::integrate_voxel_at(row[i].tsdf, row[i].weight, pz[i], pv[i] * cam.width + pu[i], j.depth,
                                         j.conf, *j.p);
      }
    }
  }
  return n_up;
}

/// Whether this CPU runs the AVX2 lanes of the three passes (checked once). SCANFORGE_NO_AVX2=1
/// turns them off, for the tests that compare both paths.
bool use_avx2() {
#ifdef SF_HAVE_AVX2_PATH
  static const bool yes = [] {
    const char* off = std::getenv("SCANFORGE_NO_AVX2");
    return __builtin_cpu_supports("avx2") && !(off && *off && std::string_view(off) != "0");
  }();
  return yes;
#else
  return false;
#endif
}

/// Whether pass 2's AVX2 rows load the lanes' pixels one by one instead of with the AVX2
/// gather instructions (checked once): on AMD Zen 1 and Zen 2 a gather costs more than eight
/// loads (BENCHMARKS.md, "Integration on a Zen 1"); elsewhere the gathers are kept.
/// SCANFORGE_GATHER=soft or =hardware forces either, for the tests that run both (any other
/// value: the CPU's choice).
bool use_soft_gather() {
#ifdef SF_HAVE_AVX2_PATH
  static const bool soft = [] {
    const char* force = std::getenv("SCANFORGE_GATHER");
    if (force && std::string_view(force) == "soft") return true;
    if (force && std::string_view(force) == "hardware") return false;
    __builtin_cpu_init();
    return __builtin_cpu_is("znver1") || __builtin_cpu_is("znver2");
  }();
  return soft;
#else
  return false;
#endif
}

class CpuIntegrator final : public Integrator {
 public:
  CpuIntegrator(const VolumeGeometry& g, const IntegrationParams& p)
      : volume_(g), params_(p), stamps_(g.block_count()), empty_count_(g.block_count(), 0) {
    for (auto& s : stamps_) s.store(0, std::memory_order_relaxed);
    pf_ = core_params(p);
    grid_ = block_grid(g);
  }

  std::size_t integrate(const Frame& frame) override {
    validate_frame(frame);
    const core::CameraF cam = camera_of(frame);
    const std::uint32_t stamp = ++frame_counter_;
    const float* depth = frame.depth_m.data();
    const std::uint8_t* conf = frame.confidence.empty() ? nullptr : frame.confidence.data();

    // Pass 1: blocks near the measured surface.
    const float block_m = float(volume_.geometry().voxel_size_m) * kBlockSide;
    const int samples = core::segment_samples(core::segment_length(pf_), block_m);
    const core::GridRaysF rays = grid_rays(volume_.geometry(), frame);
    // The sample offsets along a pixel's segment, the same for every pixel.
    float offset[64];
    const int n_off = samples < 64 ? samples : 64;
    for (int s = 0; s < n_off; ++s) offset[s] = core::segment_sample_offset(pf_, s, samples);
    // Camera ray directions per column and row (the kernels' expressions, computed once).
    rx_.resize(std::size_t(frame.width));
    for (int u = 0; u < frame.width; ++u) rx_[std::size_t(u)] = (float(u) - cam.cx) / cam.fx;
    const float* rx_of = rx_.data();
    // With confidence, for the AVX2 passes, per pixel: its confidence weight as a float (pass 1
    // reads eight at a time) and its (depth, weight) pair with the weight 0 where
    // integrate_voxel_at would reject the depth (pass 2 gathers the pairs). Each pass-1 task
    // fills its own rows.
    const bool avx2 = use_avx2();
    const bool soft_gather = use_soft_gather();
    const bool pairs = avx2 && conf;
    if (pairs) {
      weights_.resize(frame.depth_m.size());
      depth_weight_.resize(2 * frame.depth_m.size());
    }
    const float* pixel_weight = pairs ? weights_.data() : nullptr;
    auto fill_pixel_rows = [&](int v0, int v1) {
      for (int v = v0; v < v1; ++v) {
        const std::size_t row = std::size_t(v) * frame.width;
        int u = 0;
#ifdef SF_HAVE_AVX2_PATH
        u = pixel_weights_avx2(conf + row, depth + row, frame.width, pf_, weights_.data() + row,
                               depth_weight_.data() + 2 * row);
#endif
        for (; u < frame.width; ++u) {  // the row's last width % 8 pixels
          const std::size_t q = row + std::size_t(u);
          const float w = core::pixel_conf_weight(pf_, conf, q);
          const float d = depth[q];
          weights_[q] = w;
          depth_weight_[2 * q] = d;
          depth_weight_[2 * q + 1] = d >= pf_.min_depth_m && d <= pf_.max_depth_m ? w : 0.0f;
        }
      }
    };
    const bool lanes_ok = avx2 && samples <= kMaxLaneSamples && volume_.geometry().block_count() < (std::size_t(1) << 31);
    std::atomic<std::uint32_t>* stamps = stamps_.data();
    tbb::enumerable_thread_specific<std::vector<std::uint32_t>> lists;
    tbb::parallel_for(tbb::blocked_range<int>(0, frame.height, 8), [&](const tbb::blocked_range<int>& r) {
      if (pairs) fill_pixel_rows(r.begin(), r.end());
      auto& local = lists.local();
      // Neighbouring pixels' s-th samples mostly fall in the same block: remembering the block
      // of each sample index skips the stamp check (a load from a random cache line) for them.
      constexpr int kRemember = 32;
      long long seen[kRemember];
      for (long long& b : seen) b = -1;
      long long last = -1;
      // Sample s of a pixel falls in block b (-1: none): claim b for this frame.
      auto claim = [&](int s, long long b) {
        if (b < 0 || b == last) return;
        last = b;
        if (s < kRemember) {
          if (seen[s] == b) return;
          seen[s] = b;
        }
        // A plain load first: most samples land in a block already claimed this frame, and
        // an atomic exchange on a shared cache line would make the cores fight over it.
        auto& st = stamps[std::size_t(b)];
        if (st.load(std::memory_order_relaxed) == stamp) return;
        if (st.exchange(stamp, std::memory_order_relaxed) != stamp) local.push_back(std::uint32_t(b));
      };
      const core::BlockGridF grid = grid_;
      for (int v = r.begin(); v < r.end(); ++v) {
        const float ry = (float(v) - cam.cy) / cam.fy;
        const std::size_t row = std::size_t(v) * frame.width;
        int u = 0;
#ifdef SF_HAVE_AVX2_PATH
        // Eight pixels at a time in AVX2 lanes, then the blocks not already claimed by the
        // pixel before or the sample before: the same block set as the scalar loop.
        if (lanes_ok) {
          std::int32_t carry[kMaxLaneSamples];
          for (int s = 0; s < samples; ++s) carry[s] = -1;
          for (; u + 8 <= frame.width; u += 8) {
            std::int32_t bl[kMaxLaneSamples][8];
            int fresh[kMaxLaneSamples];
            if (!pixel_blocks_avx2(depth + row + u, pixel_weight ? pixel_weight + row + u : nullptr, rx_of + u, ry,
                                   rays, grid, pf_, offset, samples, bl, fresh, carry))
              continue;
            for (int s = 0; s < samples; ++s)
              for (unsigned m = unsigned(fresh[s]); m; m &= m - 1) claim(s, bl[s][__builtin_ctz(m)]);
          }
        }
#endif
        for (; u < frame.width; ++u) {
          const float d = depth[row + u];
          if (!(d >= pf_.min_depth_m) || !(d <= pf_.max_depth_m)) continue;
          if (conf && !(core::pixel_conf_weight(pf_, conf, row + u) > 0.0f)) continue;
          const core::PixelRayG ray = core::pixel_ray(rays, rx_of[u], ry);
          const float near = core::segment_near(pf_, d);
          for (int s = 0; s < samples; ++s) {
            const float z = near + (s < n_off ? offset[s] : core::segment_sample_offset(pf_, s, samples));
            claim(s, z <= 0.0f ? -1 : core::block_on_ray(grid, ray, z));
          }
        }
      }
    });
    // The frame's blocks in ascending order (memory order, for pass 2's prefetching; the
    // result does not depend on it): read off the stamps where the grid is small against the
    // list (a pass over 4 bytes per block costs less than sorting), else the lists sorted.
    std::size_t listed = 0;
    for (const auto& l : lists) listed += l.size();
    blocks_.clear();
    if (stamps_.size() <= 16 * listed) {
      blocks_.reserve(listed);
      for (std::size_t b = 0; b < stamps_.size(); ++b)
        if (stamps[b].load(std::memory_order_relaxed) == stamp) blocks_.push_back(std::uint32_t(b));
    } else {
      for (auto& l : lists) blocks_.insert(blocks_.end(), l.begin(), l.end());
      std::sort(blocks_.begin(), blocks_.end());
    }

    // Pass 2: the per-voxel update over the collected blocks.
    const VolumeGeometry& g = volume_.geometry();
    const int nbx = g.bx(), nby = g.by();
    const core::GridInCameraF gc = grid_in_camera(g, frame);
    const BlockJob job{&cam, &gc, depth, conf, pairs ? depth_weight_.data() : nullptr, &pf_, volume_.data(), g.nx, g.ny, g.nz, nbx, nby};
    const FullBlockUpdate full = full_block_update(avx2, pairs, soft_gather);
    auto& touched = volume_.touched_blocks();
    std::atomic<std::size_t> updated{0};
    auto pass2 = [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, blocks_.size(), 4),
                        [&](const tbb::blocked_range<std::size_t>& r) {
        std::size_t n_up = 0;
        for (std::size_t i = r.begin(); i < r.end(); ++i) {
          const std::uint32_t b = blocks_[i];
          touched[b] = 1;
          // The next block of the list, also where another worker's range holds it: a hint.
          n_up += update_block(job, b, full,
                               NextBlock(job, i + 1 < blocks_.size() ? &blocks_[i + 1] : nullptr));
        }
        updated.fetch_add(n_up, std::memory_order_relaxed);
      });
    };
    // Pass 3: space carving at block resolution (blocks this frame saw entirely empty). It
    // reads only the frame and writes only the carving arrays, so it runs alongside pass 2
    // (its serial depth pyramid too) instead of after it.
    auto& free_blocks = volume_.free_blocks();
    const int nbz = g.bz();
    auto pass3 = [&] {
      const core::DepthPyramidView pyr = build_depth_pyramid(frame, pf_, pyramid_);
      tbb::parallel_for(tbb::blocked_range<int>(0, nbz), [&](const tbb::blocked_range<int>& r) {
        for (int bz = r.begin(); bz < r.end(); ++bz)
          for (int by = 0; by < nby; ++by) {
            const std::size_t row = std::size_t(nbx) * (std::size_t(by) + std::size_t(nby) * bz);
            int bx = 0;
#ifdef SF_HAVE_AVX2_PATH
            // Eight blocks' views at a time in AVX2 lanes, then the pyramid test per block;
            // eight blocks already carved (most of the free space, soon) are passed over.
            if (avx2)
              for (; bx + 8 <= nbx; bx += 8) {
                std::uint64_t carved;
                std::memcpy(&carved, &free_blocks[row + std::size_t(bx)], 8);
                if (((carved - 0x0101010101010101ull) & ~carved & 0x8080808080808080ull) == 0) continue;  // no 0 byte
                core::BlockView bv[8];
                const int in_front = block_views_avx2(grid_, cam, pf_, bx, by, bz, bv);
                for (int i = 0; i < 8; ++i) {
                  const std::size_t b = row + std::size_t(bx + i);
                  if ((in_front >> i & 1) && !free_blocks[b] && core::block_view_empty(bv[i], cam, pyr, pf_))
                    free_blocks[b] = core::count_empty_view(empty_count_[b], pf_);
                }
              }
#endif
            for (; bx < nbx; ++bx) {
              const std::size_t b = row + std::size_t(bx);
              if (!free_blocks[b] && core::block_seen_empty(grid_, cam, pyr, pf_, bx, by, bz))
                free_blocks[b] = core::count_empty_view(empty_count_[b], pf_);
            }
          }
      });
    };
    tbb::parallel_invoke(pass2, pass3);
    total_ += updated.load();
    return updated.load();
  }
  std::size_t total_updates() override { return total_; }

  const TsdfVolume& volume() override { return volume_; }
  Device device() const override { return Device::cpu; }
  const IntegrationParams& params() const override { return params_; }

 private:
  TsdfVolume volume_;
  IntegrationParams params_;
  core::IntegrateParamsF pf_{};
  core::BlockGridF grid_{};
  std::vector<std::atomic<std::uint32_t>> stamps_;
  std::vector<std::uint8_t> empty_count_;  // frames that saw each block empty (saturating)
  std::vector<std::uint32_t> blocks_;
  std::vector<float> pyramid_;
  std::vector<float> rx_;  // per image column
  std::vector<float> weights_;  // per pixel: its confidence weight (frames with confidence)
  std::vector<float> depth_weight_;  // per pixel: its depth and weight, 0 out of range (frames with confidence)
  std::uint32_t frame_counter_ = 0;
  std::size_t total_ = 0;
};

}  // namespace

std::unique_ptr<Integrator> make_cpu_integrator(const VolumeGeometry& geometry,
                                                const IntegrationParams& params) {
  return std::make_unique<CpuIntegrator>(geometry, params);
}

}  // namespace scanforge
