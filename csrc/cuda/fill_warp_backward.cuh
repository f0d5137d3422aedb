// The warp backward (PSEUDOSTEREO_CUDA_SPLIT_FILL=warp with the split backward, launch.cuh): the transposed fill
// in two launches, render_warp_terms_kernel (a block of two warps a tile: the levels, the term passes and the extra
// gradients of the tile's landed pixels next to a hole) and render_warp_gather_kernel (a few rows a block: every
// source's sum), the second a programmatic dependent launch of the first that loads its inputs before it waits.
// Slower than the fused backward at every shape timed (docs/benchmarks.md, "The warp fill and the warp backward"), so
// it runs only where PSEUDOSTEREO_CUDA_SPLIT_FILL=warp names it.
//
// The terms are render_common.h's term form (fill_backward_term): pass k = F .. 1 stores, at each level-k pixel q,
// T[q] = (grad[q] + the sum of T over q's level-(k+1) neighbours) x 1 / (q's level-(k-1) neighbours), and a landed
// pixel next to a hole (an edge pixel) gets the extra gradient E = the sum of T over its level-1 neighbours, which
// is what gather_backward_term_pixel adds at a source whose target it is. A tile is R = 32 - 4F own rows by 32 own
// columns (one word of a row's mask), in a region with 2F more on each side: 32 rows, a lane a row, 32 + 4F <= 60
// columns, one 64-bit mask a row. A term of a pixel at most k from the own tile is needed (the chains to an own
// edge pixel are k long), and its levels, counts and neighbours then lie at most k + 1 from the tile, where the
// levels up to F are exact with a halo of 2F (fill_warp.cuh's reading of the halo). As in the warp fill, the terms
// live in a scratch plane per image plane, every tile stores the terms it computes, own or halo (several tiles may
// store the same bits to one place, with relaxed accesses), and reads only terms it stored itself.
//
// Each tile also writes, for its own pixels, two masks in [B, H, ceil(W / 32)] words: the edge pixels (their E is in
// the scratch at their place) and the fallback pixels (holes beyond F levels, which took the source pixel at their
// place). The gather then needs no levels: a source's target gradient, plus E where the target is an edge pixel,
// plus its own gradient where its place is a fallback pixel, in gather_sum's order.
#pragma once

#include <ATen/OpMathType.h>

#include <cstdint>
#include <type_traits>

#include "cuda/fill_warp.cuh"
#include "cuda/fused_forward.cuh"  // FusedDivider
#include "render_common.h"

namespace pseudostereo {

constexpr int kWarpBackwardMaxFill = 7;  // R = 32 - 4F >= 4 own rows
// a pass lists at most (R + 2k) x (32 + 2k) <= (32 - 2F) (32 + 2F) < 1024 pixels (k <= F), the edge list at most R x 32
constexpr int kWarpBackwardListCap = 1024;
// a warp's shared memory: its list and its rows' masks D_0 .. D_F (and the holes) of the region
constexpr size_t kWarpBackwardSmemPerWarp =
    kWarpBackwardListCap * sizeof(uint16_t) + (kWarpBackwardMaxFill + 2) * 32 * sizeof(uint64_t);

struct WarpBackwardTiles {
  int F, R, halo;
  int64_t tiles_y, tiles_x, tiles;
};
PS_HD WarpBackwardTiles warp_backward_tiles(int64_t B, int64_t H, int64_t W, int F) {
  const int R = 32 - 4 * F;
  const int64_t ty = (H + R - 1) / R, tx = (W + 31) / 32;
  return {F, R, 2 * F, ty, tx, B * ty * tx};
}

// The term of one pixel for NB image planes (img: grad at the pixel, ti: its term) and, with kDisp, the disparity
// plane (gd, td), fill_backward_term's arithmetic: every load first (the gradient and the terms above), then the sums
// in neighbour order. kFromSlots: the terms above from the slots of the previous pass (slot nb[i] of neighbour i;
// image plane q0 + q at from_img[(q0 + q) cap ..], the disparity at from_disp), else from the term planes. The term
// goes to its plane and, with to_slot >= 0, to slot to_slot of this pass (to_img, to_disp).
template <int NB, bool kDisp, bool kFromSlots, typename img_t, typename disp_t, typename img_acc, typename disp_acc>
__device__ __forceinline__ void warp_term_round(const img_t* const (&img)[NB > 0 ? NB : 1],
                                                img_acc* const (&ti)[NB > 0 ? NB : 1], const disp_t* gd, disp_acc* td,
                                                int64_t W, uint32_t above, img_acc wi, disp_acc wd,
                                                const int (&nb)[8], const img_acc* from_img,
                                                const disp_acc* from_disp, img_acc* to_img, disp_acc* to_disp,
                                                int cap, int to_slot, int q0) {
  img_acc g[NB > 0 ? NB : 1], a[NB > 0 ? NB : 1][8];
  disp_acc gdv = disp_acc(0), ad[8];
  PS_UNROLL
  for (int q = 0; q < NB; ++q) g[q] = static_cast<img_acc>(img[q][0]);
  if (kDisp) gdv = static_cast<disp_acc>(gd[0]);
  warp_round_loads<NB, kDisp, kFromSlots>(a, ad, ti, td, W, above, nb, from_img, from_disp, cap, q0);
  PS_UNROLL
  for (int q = 0; q < NB; ++q) {
    img_acc v = g[q];
    if (above != 0u) {
      img_acc s = img_acc(0);
      PS_UNROLL
      for (int i = 0; i < 8; ++i)
        if ((above >> i) & 1u) s += a[q][i];
      v += s;
    }
    const img_acc term = v * wi;
    warp_fill_store(ti[q], term);
    if (to_slot >= 0) to_img[(q0 + q) * cap + to_slot] = term;
  }
  if (kDisp) {
    disp_acc v = gdv;
    if (above != 0u) {
      disp_acc s = disp_acc(0);
      PS_UNROLL
      for (int i = 0; i < 8; ++i)
        if ((above >> i) & 1u) s += ad[i];
      v += s;
    }
    const disp_acc term = v * wd;
    warp_fill_store(td, term);
    if (to_slot >= 0) to_disp[to_slot] = term;
  }
}

// The extra gradient of one edge pixel: the sum of the terms at its level-1 neighbours m, for NB image planes at
// ti (each the pixel's place in its term plane) and, with kDisp, the disparity's at td, stored at the pixel; the
// terms from the level-1 slots with kFromSlots (as in warp_term_round).
template <int NB, bool kDisp, bool kFromSlots, typename img_acc, typename disp_acc>
__device__ __forceinline__ void warp_extra_round(img_acc* const (&ti)[NB > 0 ? NB : 1], disp_acc* td, int64_t W,
                                                 uint32_t m, const int (&nb)[8], const img_acc* from_img,
                                                 const disp_acc* from_disp, int cap, int q0) {
  img_acc a[NB > 0 ? NB : 1][8];
  disp_acc ad[8];
  warp_round_loads<NB, kDisp, kFromSlots>(a, ad, ti, td, W, m, nb, from_img, from_disp, cap, q0);
  PS_UNROLL
  for (int q = 0; q < NB; ++q) {
    img_acc s = img_acc(0);
    PS_UNROLL
    for (int i = 0; i < 8; ++i)
      if ((m >> i) & 1u) s += a[q][i];
    warp_fill_store(ti[q], s);
  }
  if (kDisp) {
    disp_acc s = disp_acc(0);
    PS_UNROLL
    for (int i = 0; i < 8; ++i)
      if ((m >> i) & 1u) s += ad[i];
    warp_fill_store(td, s);
  }
}

// f(NB, kDisp, c0) over the rounds of a pixel's planes: for C == 3 and C == 1 all planes in one round (np:
// std::integral_constant<int, C>), for C == 0 the disparity alone, else rounds of 4 planes and the last planes one
// at a time, the disparity with the first round.
template <typename Round>
__device__ __forceinline__ void warp_plane_rounds(int64_t C, const Round& round) {
  if (C == 3) {
    round(std::integral_constant<int, 3>{}, std::true_type{}, int64_t{0});
  } else if (C == 1) {
    round(std::integral_constant<int, 1>{}, std::true_type{}, int64_t{0});
  } else if (C == 0) {
    round(std::integral_constant<int, 0>{}, std::true_type{}, int64_t{0});
  } else {
    int64_t c0 = 0;
    for (; c0 + 4 <= C; c0 += 4) {
      if (c0 == 0)
        round(std::integral_constant<int, 4>{}, std::true_type{}, c0);
      else
        round(std::integral_constant<int, 4>{}, std::false_type{}, c0);
    }
    for (; c0 < C; ++c0) {
      if (c0 == 0)
        round(std::integral_constant<int, 1>{}, std::true_type{}, c0);
      else
        round(std::integral_constant<int, 1>{}, std::false_type{}, c0);
    }
  }
}

// The shared memory of a block of the term launch (kWarpFillTileWarps warps, one tile): each warp's list and masks,
// then, with term slots, a map from a region pixel to its slot and two sets of kWarpFillSlotCap slots (the previous
// pass's and this pass's), C image terms and the disparity's each, in the accumulation types.
PS_HD WarpFillSmem warp_backward_smem_layout(int64_t C, size_t img_acc_bytes, size_t disp_acc_bytes, bool slots) {
  const size_t lists = kWarpFillTileWarps * kWarpBackwardSmemPerWarp;
  if (!slots) return {lists, lists, lists, lists};
  const size_t map = lists, slot_img = map + 32 * 64 * sizeof(uint16_t);
  const size_t slot_disp = slot_img + ((2 * kWarpFillSlotCap * C * img_acc_bytes + 15) / 16) * 16;
  return {map, slot_img, slot_disp, slot_disp + ((2 * kWarpFillSlotCap * disp_acc_bytes + 15) / 16) * 16};
}

// The term launch: a block of kWarpFillTileWarps warps a tile (blockIdx.x, then a grid stride),
// 1 <= F <= kWarpBackwardMaxFill. Every warp of the block computes the tile's masks and levels and lists each pass's
// pixels itself, the block's threads take the entries in turn, a barrier ends each pass. term [B, C, H, W] and
// term_d [B, 1, H, W] in the accumulation types: only entries written here are read (here and by the gather).
// edge_out, fallback_out: [B, H, ceil(W / 32)] words, every word written (by the block's first warp). kSlots (C == 1
// or 3): a pass whose level fits kWarpFillSlotCap slots also keeps its terms in shared memory, where the next pass
// (or the extra gradients, after pass 1) reads them. Dynamic shared memory: warp_backward_smem_layout's bytes.
template <typename img_t, typename disp_t, bool kSlots>
__global__ void __launch_bounds__(32 * kWarpFillTileWarps, kWarpFillBlocksPerSm)
render_warp_terms_kernel(const img_t* __restrict__ grad, const disp_t* __restrict__ grad_d,
                         const bool* __restrict__ hole, at::opmath_type<img_t>* term,
                         at::opmath_type<disp_t>* term_d, uint32_t* __restrict__ edge_out,
                         uint32_t* __restrict__ fallback_out, int64_t B, int64_t C, int64_t H, int64_t W, int F) {
  using img_acc = at::opmath_type<img_t>;
  using disp_acc = at::opmath_type<disp_t>;
  extern __shared__ __align__(16) uint8_t warp_fill_smem[];
  const int warp = static_cast<int>(threadIdx.x / 32), lane = static_cast<int>(threadIdx.x & 31);
  const int tid = static_cast<int>(threadIdx.x), threads = static_cast<int>(blockDim.x);
  uint16_t* const list = reinterpret_cast<uint16_t*>(warp_fill_smem + warp * kWarpBackwardSmemPerWarp);
  uint64_t* const rows = reinterpret_cast<uint64_t*>(list + kWarpBackwardListCap);  // D_k of row r at rows[32 k + r]
  uint64_t* const holes = rows + 32 * (kWarpBackwardMaxFill + 1);                  // the holes of row r at holes[r]
  const WarpFillSmem S = warp_backward_smem_layout(C, sizeof(img_acc), sizeof(disp_acc), kSlots);
  uint16_t* const slot_map = reinterpret_cast<uint16_t*>(warp_fill_smem + S.map);
  img_acc* const slot_img = reinterpret_cast<img_acc*>(warp_fill_smem + S.slot_img);
  disp_acc* const slot_disp = reinterpret_cast<disp_acc*>(warp_fill_smem + S.slot_disp);
  const int cap = kWarpFillSlotCap;
  const WarpBackwardTiles T = warp_backward_tiles(B, H, W, F);
  const int halo = T.halo, width = 32 + 2 * T.halo;  // the region's columns
  const int64_t HW = H * W, words = (W + 31) / 32, per_image = T.tiles_y * T.tiles_x;
  pdl_launch_dependents();  // the gather loads its inputs, then waits for this launch's end
  for (int64_t t = blockIdx.x; t < T.tiles; t += gridDim.x) {
    const int64_t b = t / per_image, in_image = t - b * per_image;
    const int64_t ty = in_image / T.tiles_x, tx = in_image - ty * T.tiles_x;
    const int64_t ys = ty * T.R - halo, xs = 32 * tx - halo;  // the region's first row and column
    const int64_t y = ys + lane;
    uint64_t inside = 0u, landed = 0u;
    if (y >= 0 && y < H) {
      const int lo = xs < 0 ? static_cast<int>(-xs) : 0;
      const int hi = W - xs < width ? static_cast<int>(W - xs) : width;
      inside = warp_fill_bits(lo, hi);
      const bool* const hrow = hole + b * HW + y * W + xs;  // (at region column 0; read only at lo .. hi - 1)
      bool h[64];  // (every column a region may have)
      PS_UNROLL
      for (int c = 0; c < 64; ++c) h[c] = c < width && c >= lo && c < hi ? hrow[c] : true;
      PS_UNROLL
      for (int c = 0; c < 64; ++c)
        if (!h[c]) landed |= uint64_t{1} << c;
    }
    const uint64_t hole_bits = inside & ~landed;
    // the own pixels: rows halo .. halo + R - 1 (within the image), columns halo .. halo + 31
    const bool own_row = lane >= halo && lane < halo + T.R && y < H;
    const uint64_t own_cols = warp_fill_bits(halo, halo + 32);
    // D_1 .. D_F (D_0 the landed pixels); rows[32 k + lane] = D_k of this lane's row
    rows[lane] = landed;
    holes[lane] = hole_bits;
    uint64_t prev = landed;
    for (int k = 1; k <= F; ++k) {
      const uint64_t g = prev | (prev << 1) | (prev >> 1);
      const uint64_t above = warp_fill_shfl(g, lane > 0 ? lane - 1 : 0);
      const uint64_t below = warp_fill_shfl(g, lane < 31 ? lane + 1 : 31);
      prev = (g | (lane > 0 ? above : 0u) | (lane < 31 ? below : 0u)) & inside;
      rows[32 * k + lane] = prev;
    }
    // the own edge pixels (landed, a hole among their 8 neighbours) and fallback pixels (holes beyond D_F)
    const uint64_t gh = hole_bits | (hole_bits << 1) | (hole_bits >> 1);
    const uint64_t gh_up = warp_fill_shfl(gh, lane > 0 ? lane - 1 : 0);
    const uint64_t gh_down = warp_fill_shfl(gh, lane < 31 ? lane + 1 : 31);
    const uint64_t near = gh | (lane > 0 ? gh_up : 0u) | (lane < 31 ? gh_down : 0u);
    const uint64_t edge = own_row ? landed & near & own_cols : uint64_t{0};
    if (own_row && warp == 0) {
      const int64_t at = (b * H + y) * words + tx;
      edge_out[at] = static_cast<uint32_t>(edge >> halo);
      fallback_out[at] = static_cast<uint32_t>((hole_bits & ~prev & own_cols) >> halo);
    }
    // no own pixel takes a term: nothing to sum (every warp of the block decides alike)
    if (__ballot_sync(0xffffffffu, edge != 0u) == 0u) continue;
    __syncwarp();  // the rows' masks
    // the passes k = F .. 1: the level-k pixels at most k from the own tile
    bool from_slots = false;  // this pass reads the terms above from the slots
    for (int k = F; k >= 1; --k) {
      const uint64_t level_k = rows[32 * k + lane] & ~rows[32 * (k - 1) + lane];
      const int lo = halo - k, hi_r = halo + T.R + k;
      const uint64_t todo = lane >= lo && lane < hi_r ? level_k & warp_fill_bits(lo, halo + 32 + k) : uint64_t{0};
      const int total = warp_list(todo, list, lane);
      const bool to_slots = kSlots && total <= cap;
      const int from_set = (k + 1) % 2, to_set = k % 2;
      const img_acc* const fi = slot_img + from_set * cap * C;
      const disp_acc* const fd = slot_disp + from_set * cap;
      img_acc* const tsi = slot_img + to_set * cap * C;
      disp_acc* const tsd = slot_disp + to_set * cap;
      for (int j = tid; j < total; j += threads) {
        const int e = list[j], r = e >> 6, c = e & 63;
        const uint32_t below = warp_neighbours(rows + 32 * (k - 1), r, c);
        uint32_t above = 0u;
        if (k < F) {
          const uint32_t in_next = warp_neighbours(rows + 32 * (k + 1), r, c);
          const uint32_t in_k = warp_neighbours(rows + 32 * k, r, c);
          above = in_next & ~in_k;
        }
        int nb[8] = {0, 0, 0, 0, 0, 0, 0, 0};  // the terms above' slots (kSlots, from_slots)
        if (kSlots && from_slots) {
          PS_UNROLL
          for (int i = 0; i < 8; ++i)
            if ((above >> i) & 1u) nb[i] = slot_map[(r + nb_dy(i)) * 64 + c + nb_dx(i)];
        }
        const int to_slot = to_slots ? j : -1;
        if (to_slots) slot_map[r * 64 + c] = static_cast<uint16_t>(j);
        const int n = popcount8(below);
        const img_acc wi = img_acc(1) / static_cast<img_acc>(n);
        const disp_acc wd = disp_acc(1) / static_cast<disp_acc>(n);
        const int64_t at_px = (ys + r) * W + (xs + c);
        warp_plane_rounds(C, [&](auto nbp, auto with_disp, int64_t c0) {
          constexpr int NB = decltype(nbp)::value;
          constexpr int NA = NB > 0 ? NB : 1;
          constexpr bool kDisp = decltype(with_disp)::value;
          const img_t* gi[NA];
          img_acc* ti[NA];
          PS_UNROLL
          for (int q = 0; q < NA; ++q) {
            const int64_t plane = b * C + (NB > 0 ? c0 + q : 0);
            gi[q] = grad + plane * HW + at_px;
            ti[q] = term + plane * HW + at_px;
          }
          const disp_t* const gd = grad_d + b * HW + at_px;
          disp_acc* const td = term_d + b * HW + at_px;
          // slots only where one round holds every plane (C == 1 or 3, the launch's kSlots)
          const bool one_round = NB == C;
          if (kSlots && from_slots && one_round)
            warp_term_round<NB, kDisp, true>(gi, ti, gd, td, W, above, wi, wd, nb, fi, fd, tsi, tsd, cap, to_slot,
                                             0);
          else
            warp_term_round<NB, kDisp, false>(gi, ti, gd, td, W, above, wi, wd, nb, fi, fd, tsi, tsd, cap,
                                              one_round ? to_slot : -1, 0);
        });
      }
      __syncthreads();  // this pass's terms (planes, slots, map) before the next pass reads them; the lists
      from_slots = to_slots;
    }
    // the own edge pixels' extra gradients, from the level-1 terms (an edge pixel's level-1 neighbours are its holes)
    const int total = warp_list(edge, list, lane);
    const img_acc* const fi = slot_img + 1 * cap * C;  // level 1's slots: set 1
    const disp_acc* const fd = slot_disp + 1 * cap;
    for (int j = tid; j < total; j += threads) {
      const int e = list[j], r = e >> 6, c = e & 63;
      const uint32_t m = warp_neighbours(holes, r, c);
      int nb[8] = {0, 0, 0, 0, 0, 0, 0, 0};
      if (kSlots && from_slots) {
        PS_UNROLL
        for (int i = 0; i < 8; ++i)
          if ((m >> i) & 1u) nb[i] = slot_map[(r + nb_dy(i)) * 64 + c + nb_dx(i)];
      }
      const int64_t at_px = (ys + r) * W + (xs + c);
      warp_plane_rounds(C, [&](auto nbp, auto with_disp, int64_t c0) {
        constexpr int NB = decltype(nbp)::value;
        constexpr int NA = NB > 0 ? NB : 1;
        constexpr bool kDisp = decltype(with_disp)::value;
        img_acc* ti[NA];
        PS_UNROLL
        for (int q = 0; q < NA; ++q) ti[q] = term + (b * C + (NB > 0 ? c0 + q : 0)) * HW + at_px;
        if (kSlots && from_slots && NB == C)
          warp_extra_round<NB, kDisp, true>(ti, term_d + b * HW + at_px, W, m, nb, fi, fd, cap, 0);
        else
          warp_extra_round<NB, kDisp, false>(ti, term_d + b * HW + at_px, W, m, nb, fi, fd, cap, 0);
      });
    }
    __syncthreads();  // the lists, masks and slots before the next tile rewrites them
  }
}

constexpr int kWarpGatherThreads = 256;
constexpr int kWarpGatherBatch = 4;  // sources a thread loads at once (at 8, ptxas spilled 752 bytes)
// The rows a gather block takes at a time: its threads' batches, at least one row.
PS_HD int64_t warp_gather_rows(int64_t W) {
  const int64_t r = kWarpGatherThreads * kWarpGatherBatch / W;
  return r > 1 ? r : 1;
}

// The gather launch, after render_warp_terms_kernel (a programmatic dependent launch of it where the device has
// them): a block takes RB = max(1, kWarpGatherThreads x kWarpGatherBatch / W) rows at a time (then a grid stride),
// its threads the rows' pixels i = ry W + x in turn, kWarpGatherBatch at once. A source's valid bit, disparity and
// target gradient are loaded before pdl_wait (inputs of the op, which the term launch does not write), the masks and
// extra gradients after it; gather_sum's arithmetic in every plane.
template <typename img_t, typename disp_t>
__global__ void __launch_bounds__(kWarpGatherThreads, 2)
render_warp_gather_kernel(const img_t* __restrict__ grad, const disp_t* __restrict__ grad_d,
                          const disp_t* __restrict__ disp, const bool* __restrict__ valid,
                          const at::opmath_type<img_t>* term, const at::opmath_type<disp_t>* term_d,
                          const uint32_t* edge, const uint32_t* fallback, img_t* __restrict__ gimg,
                          disp_t* __restrict__ gdisp, int64_t B, int64_t C, int64_t H, int64_t W, float baseline,
                          int F) {
  using img_acc = at::opmath_type<img_t>;
  using disp_acc = at::opmath_type<disp_t>;
  const int64_t HW = H * W, words = (W + 31) / 32;
  const int Wc = static_cast<int>(W), nw = static_cast<int>(words);
  const int64_t RB = warp_gather_rows(W);
  const int64_t groups = (B * H + RB - 1) / RB;
  const FusedDivider by_w(static_cast<uint32_t>(Wc)), by_h(static_cast<uint32_t>(H));
  for (int64_t grp = blockIdx.x; grp < groups; grp += gridDim.x) {
    const int64_t row0 = grp * RB, rows = B * H - row0 < RB ? B * H - row0 : RB;
    const int n = static_cast<int>(rows * W);  // (RB W < 2^31: RB > 1 only where W < kWarpGatherThreads x batch)
    const int64_t at0 = row0 * W;              // the group's first pixel in a [B, 1, H, W] tensor
    for (int i0 = static_cast<int>(threadIdx.x); i0 < n; i0 += kWarpGatherThreads * kWarpGatherBatch) {
      int ryu[kWarpGatherBatch], xu[kWarpGatherBatch], tu[kWarpGatherBatch];
      int64_t ib[kWarpGatherBatch];  // the source row in plane 0 of its image of a [B, C, H, W] tensor
      PS_UNROLL
      for (int u = 0; u < kWarpGatherBatch; ++u) {
        const int i = i0 + kWarpGatherThreads * u;
        const bool in = i < n;
        ryu[u] = in ? static_cast<int>(by_w.div(static_cast<uint32_t>(i))) : 0;
        xu[u] = in ? i - ryu[u] * Wc : Wc;  // (Wc: beyond the group)
        const bool ok = in && valid[at0 + i];
        const float d = in ? static_cast<float>(disp[at0 + i]) : 0.f;
        tu[u] = ok ? static_cast<int>(target_column(xu[u], baseline, d, W)) : -1;
        const int64_t row = row0 + ryu[u], b = by_h.div(static_cast<uint32_t>(row));  // (B H < 2^31: the launch)
        ib[u] = b * C * HW + (row - b * H) * W;
      }
      auto round = [&](auto nbp, auto with_disp, int64_t c0) {
        constexpr int NB = decltype(nbp)::value;
        constexpr int NA = NB > 0 ? NB : 1;
        constexpr bool kDisp = decltype(with_disp)::value;
        img_t gq[kWarpGatherBatch][NA];
        disp_t gqd[kWarpGatherBatch];
        auto plane_at = [&](int u, int q) { return ib[u] + (NB > 0 ? c0 + q : 0) * HW; };
        PS_UNROLL
        for (int u = 0; u < kWarpGatherBatch; ++u) {
          const bool won = tu[u] >= 0;
          PS_UNROLL
          for (int q = 0; q < NB; ++q) gq[u][q] = won ? grad[plane_at(u, q) + tu[u]] : img_t(0);
          if (kDisp) gqd[u] = won ? grad_d[at0 + ryu[u] * W + tu[u]] : disp_t(0);
        }
        pdl_wait();  // the term launch's masks and extra gradients (a no-op once it has returned)
        PS_UNROLL
        for (int u = 0; u < kWarpGatherBatch; ++u) {
          const int x = xu[u], tt = tu[u];
          if (x >= Wc) continue;
          const int64_t row = row0 + ryu[u];
          const bool won = tt >= 0;
          const bool ext = won && ((edge[row * nw + (tt >> 5)] >> (tt & 31)) & 1u) != 0u;
          const bool fb = ((fallback[row * nw + (x >> 5)] >> (x & 31)) & 1u) != 0u;
          PS_UNROLL
          for (int q = 0; q < NB; ++q) {
            const int64_t pa = plane_at(u, q);
            const img_acc eq = ext ? term[pa + tt] : img_acc(0);
            const img_acc own = fb ? static_cast<img_acc>(grad[pa + x]) : img_acc(0);
            gimg[pa + x] = static_cast<img_t>(gather_sum(won, static_cast<img_acc>(gq[u][q]), ext, eq, fb, own));
          }
          if (kDisp) {
            const int64_t da = at0 + ryu[u] * W;
            const disp_acc eqd = ext ? term_d[da + tt] : disp_acc(0);
            const disp_acc ownd = fb ? static_cast<disp_acc>(grad_d[da + x]) : disp_acc(0);
            gdisp[da + x] = static_cast<disp_t>(gather_sum(won, static_cast<disp_acc>(gqd[u]), ext, eqd, fb, ownd));
          }
        }
      };
      warp_plane_rounds(C, round);
    }
  }
}

}  // namespace pseudostereo
