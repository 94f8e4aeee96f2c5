#pragma once
// The thread-per-cell form of the count / scan / emit passes, as the CUDA extractor
// (backend/cuda/cuda_extract.cu) runs them: one CUDA block per active 8^3 cell block, one
// thread per cell. Everything a thread does is here, in host/device functions over flat
// arrays, so that a host test (tests/extract/cell_layout_test.cpp) can run the very same
// per-thread code in a loop and compare the result with the CPU extractor, and the kernels
// only add the loads, the block-wide scan and the launches.
//
// Arrays over all active blocks (rank r, cell c = lx + 8 (ly + 8 lz), index r * 512 + c):
//   info[]   uint16: configuration | face bits << 8; 0 for cells without surface (or outside
//            the grid);
//   counts[] uint32: vertices | triangles << 16 of the cell (0 without surface);
//   voff[], toff[] uint16: exclusive prefix sums of the counts within the block (cell order);
// per block: vertices and triangles (sums), and their exclusive prefix sums over blocks, vbase
// and tbase (uint64, one more entry than blocks).
#include <cstdint>

#include "core/hd.hpp"
#include "extract/mc_cell.hpp"

namespace scanforge::mc {

SF_HD constexpr std::uint16_t pack_info(unsigned config, unsigned bits) { return std::uint16_t(config | (bits << 8)); }
SF_HD constexpr unsigned info_config(std::uint16_t info) { return info & 255u; }
SF_HD constexpr unsigned info_bits(std::uint16_t info) { return unsigned(info) >> 8; }

/// Count step of cell `ci` of a block whose samples are `val`: its info and packed counts,
/// and the ambiguous faces it counts.
SF_HD void count_cell_thread(const Tables& T, const float* val, int ci, const int ncell[3], std::uint16_t& info,
                             std::uint32_t& counts, int& ambiguous) {
  info = 0;
  counts = 0;
  ambiguous = 0;
  const int lx = ci & 7, ly = (ci >> 3) & 7, lz = ci >> 6;
  if (lx >= ncell[0] || ly >= ncell[1] || lz >= ncell[2]) return;
  float v[8];
  cell_corners(val, lx, ly, lz, v);
  const unsigned config = cell_config(v);
  if (config == 0 || config == 255) return;
  const CellClass cc = classify_cell(T, v);
  info = pack_info(cc.config, cc.bits);
  counts = std::uint32_t(cc.vertices) | (std::uint32_t(cc.triangles) << 16);
  ambiguous = cc.ambiguous_low;
}

/// The class of a surface cell from its info.
SF_HD CellClass class_from_info(const Tables& T, std::uint16_t info) {
  CellClass cc;
  cc.config = info_config(info);
  cc.bits = info_bits(info);
  cc.case_index = T.case_base[cc.config] + int(cc.bits);
  cc.mask = owned_edge_mask(cc.config);
  cc.vertices = int(popcount3(cc.mask)) + T.cases[cc.case_index].centre_count;
  cc.triangles = T.cases[cc.case_index].triangle_count;
  return cc;
}

/// Finds the vertex on `axis` owned by the cell at block-local o (0..8 per axis) of block
/// (bx, by, bz), through the arrays over all active blocks.
struct LayoutResolve {
  const std::int32_t* active_rank;  ///< per cell block, -1 when inactive
  int ncb[3];
  int block[3];
  std::uint32_t rank;
  const std::uint16_t* info;
  const std::uint16_t* voff;
  const std::uint64_t* vbase;

  SF_HD std::uint32_t operator()(const int o_in[3], int a) const {
    int o[3] = {o_in[0], o_in[1], o_in[2]};
    int nb[3] = {block[0], block[1], block[2]};
    bool other = false;
    for (int k = 0; k < 3; ++k)
      if (o[k] >= kCB) {
        o[k] -= kCB;
        ++nb[k];
        other = true;
      }
    std::int64_t r = rank;
    if (other) {
      if (nb[0] >= ncb[0] || nb[1] >= ncb[1] || nb[2] >= ncb[2]) return 0xFFFFFFFFu;
      r = active_rank[std::int64_t(nb[0]) + std::int64_t(ncb[0]) * (nb[1] + std::int64_t(ncb[1]) * nb[2])];
      if (r < 0) return 0xFFFFFFFFu;
    }
    const std::int64_t idx = r * kCells + (o[0] + kCB * (o[1] + kCB * o[2]));
    const unsigned mask = owned_edge_mask(info_config(info[idx]));
    if (!((mask >> a) & 1u)) return 0xFFFFFFFFu;
    return std::uint32_t(vbase[r]) + voff[idx] + owned_slot(mask, a);
  }
};

/// Emit step of cell `ci` of block `rank` (frame `s`). Returns false for a triangle that
/// refers to a vertex no cell created (a bug).
SF_HD bool emit_cell_thread(const Tables& T, const BlockFrame& s, int ci, std::uint16_t info, std::uint16_t voff,
                            std::uint16_t toff, std::uint64_t block_vbase, std::uint64_t block_tbase,
                            const MeshOut& out, const LayoutResolve& resolve) {
  if (info == 0) return true;
  const CellClass cc = class_from_info(T, info);
  return emit_cell(T, s, ci & 7, (ci >> 3) & 7, ci >> 6, cc, std::uint32_t(block_vbase) + voff, block_tbase + toff, out,
                   resolve);
}

}  // namespace scanforge::mc
