// The fused backward (PSEUDOSTEREO_CUDA_FILL=fused, launch.cuh): the transposed hole filling and the gather in one
// launch, from the hole and valid masks alone, where the term backward takes 3 + F launches (docs/benchmarks.md).
//
// One block per band of R own image rows (all W columns), as the fused forward (fused_forward.cuh):
//   1. the landed pixels of the band's rows and of 2F rows above and below, as a bit mask (one warp per row, a
//      ballot over the hole mask), grown into D_1..D_F in one step as in the forward: a pixel's level is
//      the first k with its bit in D_k;
//   2. passes k = F..1: each level-k pixel at most k rows outside the band stores its term, (its gradient + the
//      terms of its level-(k+1) neighbours) / its number of level-(k-1) neighbours (render_common.h's
//      fill_backward_term, in the same order and arithmetic), in scratch of the block's own: a source of the band
//      gathers the terms of its target's level-1 neighbours, up to one row out, and a level-k term sums the
//      level-(k+1) terms around it, one row further out;
//   3. the gather (gather_backward_term_pixel's sum) at every source pixel of the band's own rows; a source whose
//      target has a level-1 neighbour (it also sums the terms around its target; the target is in the band's edge
//      mask, computed after step 1) is deferred to a list and done after a barrier.
// The levels used are exact: a term at most k rows out counts neighbours at most k + 1 rows out of levels up to
// k + 1, and such a level needs landed pixels at most 2k rows out (pixels of a smaller level, nearer); a fallback
// (level beyond F) at the band's own rows needs F rows. __syncthreads separates the steps and the passes.
//
// Compiles for the host too (tests/emulated_cuda), where the grid-stride band loop runs every band in one block.
#pragma once

#include <ATen/OpMathType.h>

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <type_traits>

#include "cuda/fill_band.cuh"
#include "cuda/fused_forward.cuh"
#include "render_common.h"

namespace pseudostereo {

// __launch_bounds__(kFusedThreads, kFusedBackwardBlocks): 2 blocks an SM, 128 registers a thread (ptxas -v, sm_90,
// float), no spills, since the term passes and the gather load kFusedPlaneBatch planes at once (2026-12-22, H200,
// docs/benchmarks.md, "Fewer barriers a band"): against one plane at a time at 4 blocks (64 registers), 0.970 at
// 8x3x256x512, 0.892 at 2x3x375x1242 and 0.654 at 16x3x1024x2048. The batched term passes alone at 3 blocks (80
// registers) were 1.158 at 8x3x256x512, and at 4 blocks they spilled (1.04-1.07). Before the batches, 4 blocks had
// taken the backward at 8x3x256x512 from 96.8 to 81.0 us against 3 on the H100 (2026-12-21). 112 registers until the
// gather deferred its sources with target terms (2026-12-22), 122 until its band pointers and batched loads, 127 until
// the block-wide landed mask (2026-12-23).
constexpr int kFusedBackwardBlocks = 2;
// the 16-column slots of the hole mask a lane loads at once in the backward's landed mask (step 1)
constexpr int kFusedMaskBatch = 4;

// Geometry of one launch: R own rows per band; mask_rows = R + 4F the most rows of one band's masks, term_rows =
// R + 2F the rows whose terms a band keeps (term row y at y - y0 + F), words = ceil(W / 32). Shared memory: the
// pass lists (term_rows x W entries, each (term row << 16) | x; then the gather's deferred pixels), the masks
// D_0..D_F (F + 1 x mask_rows x words), the list counts (kFusedBackwardCounts ints) and the edge mask of the own
// rows (R x words: the landed pixels with a hole among their 8 neighbours, the targets whose sources the gather
// defers), which the kernel finds after the counts.
constexpr int kFusedBackwardCounts = 16;  // the list counts: kFusedMaxFill + 2 used
struct FusedBackwardLaunch {
  int64_t R = 0, bands_per_image = 0, bands = 0, mask_rows = 0, term_rows = 0, words = 0;
  size_t masks_offset = 0, counts_offset = 0, smem = 0;
};

// The geometry of a fused backward launch with R own rows per band.
inline FusedBackwardLaunch fused_backward_geometry(int64_t B, int64_t H, int64_t W, int F, int64_t R) {
  FusedBackwardLaunch L;
  L.R = R;
  L.bands_per_image = (H + R - 1) / R;
  L.bands = B * L.bands_per_image;
  L.mask_rows = L.R + 4 * F;
  L.term_rows = L.R + 2 * F;
  L.words = (W + 31) / 32;
  L.masks_offset = (static_cast<size_t>(L.term_rows) * W * sizeof(uint32_t) + 15) / 16 * 16;
  L.counts_offset = L.masks_offset + static_cast<size_t>(F + 1) * L.mask_rows * L.words * sizeof(uint32_t);
  L.smem = L.counts_offset + kFusedBackwardCounts * sizeof(int) + static_cast<size_t>(R) * L.words * sizeof(uint32_t);
  return L;
}

// rows and per_sm: as fused_launch's (fused_forward.cuh's fused_band_rows chooses R).
template <typename PerSm>
inline FusedBackwardLaunch fused_backward_launch(int64_t B, int64_t H, int64_t W, int F, int64_t rows, int64_t sms,
                                                 PerSm per_sm) {
  const auto smem_of = [&](int64_t R) { return fused_backward_geometry(B, H, W, F, R).smem; };
  return fused_backward_geometry(B, H, W, F, fused_band_rows(B, H, F, rows, sms, smem_of, per_sm));
}

// sterm: [grid, R + 2F, C, W] and sterm_d: [grid, R + 2F, W], the terms of the band a block is on (only the
// entries of the holes whose terms are computed are written and read).
template <typename img_t, typename disp_t>
__global__ void __launch_bounds__(kFusedThreads, kFusedBackwardBlocks)
render_fused_backward_kernel(const img_t* __restrict__ grad, const disp_t* __restrict__ grad_d,
                             const disp_t* __restrict__ disp, const bool* __restrict__ hole,
                             const bool* __restrict__ valid, at::opmath_type<img_t>* sterm,
                             at::opmath_type<disp_t>* sterm_d, img_t* __restrict__ gimg, disp_t* __restrict__ gdisp,
                             int64_t B, int64_t C, int64_t H, int64_t W, float baseline, int F, int64_t R,
                             int64_t bands_per_image, size_t masks_offset, size_t counts_offset) {
  using img_acc = at::opmath_type<img_t>;
  using disp_acc = at::opmath_type<disp_t>;
  extern __shared__ __align__(16) uint8_t fused_smem[];
  uint32_t* const list = reinterpret_cast<uint32_t*>(fused_smem);
  uint32_t* const masks = reinterpret_cast<uint32_t*>(fused_smem + masks_offset);
  int* const counts = reinterpret_cast<int*>(fused_smem + counts_offset);
  uint32_t* const edge = reinterpret_cast<uint32_t*>(fused_smem + counts_offset + kFusedBackwardCounts * sizeof(int));
  const int warps = blockDim.x / 32, warp = threadIdx.x / 32, lane = threadIdx.x & 31;
  const int64_t HW = H * W, words = (W + 31) / 32, term_rows = R + 2 * F;
  const int Wc = static_cast<int>(W);  // columns are 32-bit (W <= kFusedMaxWidth)
  const int nw = static_cast<int>(words);
  for (int64_t g = blockIdx.x; g < B * bands_per_image; g += gridDim.x) {
    // mask rows [l0, l1): the band's own rows [y0, y1) and 2F more on each side, within the image
    const Band band(g, bands_per_image, R, H, 2 * F, 0);
    const int64_t b = band.b, l0 = band.l0, y0 = band.y0;
    const FusedMasks D{masks, band.l1 - band.l0, words, W};  // row index r: row l0 + r
    const int own_rows = static_cast<int>(band.y1 - y0);
    // bit i: neighbour i of (y, x) is in the image and has level j. The mask rows hold every image row that a
    // term or the gather looks at (at most F + 1 <= 2F rows outside the band), so the rows outside them are
    // outside the image.
    auto neighbours_at = [&](int j, int64_t y, int64_t x) { return D.neighbours_with_level(j, y - l0, x); };
    // the term of plane c (of `planes`) at (y, x), in the block's scratch
    auto term_at = [&](auto* s, int64_t planes, int64_t c, int64_t y, int64_t x) -> auto& {
      return s[((static_cast<int64_t>(blockIdx.x) * term_rows + (y - y0 + F)) * planes + c) * W + x];
    };
    // adds, in neighbour order, the terms of planes c0 .. c0 + kFusedPlaneBatch - 1 (those below C) at the
    // neighbours i of (y, x) with bit i in m to sum[0 ..), and with c0 = 0 the disparity's to sum_d (a neighbour's
    // terms of consecutive planes lie W apart and those of consecutive rows C W apart, term_at's layout; the
    // neighbours are reached from (y, x)'s entry, without term_at's 64-bit arithmetic per neighbour)
    auto add_terms = [&](uint32_t m, int64_t y, int64_t x, int64_t c0, img_acc* sum, disp_acc& sum_d) {
      const img_acc* const at = &term_at(sterm, C, c0, y, x);
      const disp_acc* const at_d = &term_at(sterm_d, 1, 0, y, x);
      const int64_t row_stride = C * W;
      // every neighbour's loads first, then the sums in neighbour order (as the forward's fused_passes: with the
      // loads and adds of a neighbour in one branch, each neighbour's loads waited for the previous one's)
      img_acc v[8][kFusedPlaneBatch];
      disp_acc vd[8];
      PS_UNROLL
      for (int i = 0; i < 8; ++i) {
        const bool on = (m >> i) & 1u;
        const img_acc* const t = at + (nb_dy(i) * row_stride + nb_dx(i));
        PS_UNROLL
        for (int p = 0; p < kFusedPlaneBatch; ++p) v[i][p] = on && c0 + p < C ? t[p * W] : img_acc(0);
        vd[i] = on && c0 == 0 ? at_d[nb_dy(i) * W + nb_dx(i)] : disp_acc(0);
      }
      PS_UNROLL
      for (int i = 0; i < 8; ++i) {
        if (!((m >> i) & 1u)) continue;
        PS_UNROLL
        for (int p = 0; p < kFusedPlaneBatch; ++p)
          if (c0 + p < C) sum[p] += v[i][p];
        if (c0 == 0) sum_d += vd[i];
      }
    };
    // counts[k]: level k's list (k <= kFusedMaxFill); counts[kFusedMaxFill + 1]: the gather's deferred pixels
    int* const n_deferred = counts + kFusedMaxFill + 1;
    if (threadIdx.x <= kFusedMaxFill + 1) counts[threadIdx.x] = 0;
    if (F > 0) {
      // 1. the landed mask, then D_1..D_F. Where the hole mask's rows are 16-byte aligned (W a multiple of 16 and
      // an aligned tensor), the block goes over the band's 16-column slots, two a mask word (slot s of a row holds
      // columns 16 s .. 16 s + 15; a row's last slot may lie beyond W): a lane loads a slot's bytes at once (one
      // 16-byte load), kFusedMaskBatch slots before any of their stores, and the two lanes of a word join their
      // halves with a shuffle. Else a warp takes a row, its lanes' loads one byte a column in batches of
      // kFusedSplatBatch, as in the forward's splat. The byte loads were 14 % of the backward's stall samples at
      // 8x3x256x512 (H100, 2026-12-22, docs/benchmarks.md); the 16-byte loads a warp a row still waited for
      // memory once a row (3 rows a warp there). The block-wide loop took the backward to 0.996 of that at
      // 8x3x256x512 and 0.965 at 16x3x1024x2048 (H100, 2026-12-23).
      const bool wide_rows = Wc % 16 == 0 && reinterpret_cast<uintptr_t>(hole) % 16 == 0;
      if (wide_rows) {
        const int slots = 2 * nw, n_slots = static_cast<int>(D.n_rows) * slots;
        const FusedDivider by_slots(static_cast<uint32_t>(slots));
        const bool* const hband = hole + b * HW + l0 * W;  // the mask rows' first pixel
        // (the same iterations in every lane; slots is even, so the lanes of a pair are on one row)
        for (int i0 = 0; i0 < n_slots; i0 += static_cast<int>(blockDim.x) * kFusedMaskBatch) {
          uint4 q[kFusedMaskBatch];
          int at[kFusedMaskBatch];  // the slot's word in D_0 (row r, word s / 2), -1 for none
          PS_UNROLL
          for (int u = 0; u < kFusedMaskBatch; ++u) {
            const int i = i0 + static_cast<int>(threadIdx.x) + static_cast<int>(blockDim.x) * u;
            const int r = static_cast<int>(by_slots.div(static_cast<uint32_t>(i))), sl = i - r * slots;
            const bool in = i < n_slots && 16 * sl < Wc;
            at[u] = in ? r * nw + (sl >> 1) : -1;
            q[u] = in ? *reinterpret_cast<const uint4*>(hband + r * Wc + 16 * sl) : uint4{0u, 0u, 0u, 0u};
          }
          PS_UNROLL
          for (int u = 0; u < kFusedMaskBatch; ++u) {
            const uint32_t v[4] = {q[u].x, q[u].y, q[u].z, q[u].w};
            uint32_t half = 0u;  // bit j: column 16 s + j landed (0 beyond W)
            PS_UNROLL
            for (int j = 0; j < 4; ++j) {
              // bytes 0/1 at bits 0, 8, 16, 24 to bits 0..3: the holes of columns 16 s + 4j .. 16 s + 4j + 3
              const uint32_t h = (v[j] & 1u) | ((v[j] >> 7) & 2u) | ((v[j] >> 14) & 4u) | ((v[j] >> 21) & 8u);
              half |= (~h & 0xfu) << (4 * j);
            }
            if (at[u] < 0) half = 0u;
            const uint32_t upper = static_cast<uint32_t>(__shfl_sync(0xffffffffu, static_cast<int>(half), lane | 1));
            if ((lane & 1) == 0 && at[u] >= 0) D.row(0, 0)[at[u]] = half | (upper << 16);
          }
        }
      }
      for (int64_t y = l0 + warp; !wide_rows && y < band.l1; y += warps) {
        const bool* const hrow = hole + b * HW + y * W;
        uint32_t* const landed = D.row(0, y - l0);
        for (int t0 = 0; t0 < Wc; t0 += 32 * kFusedSplatBatch) {  // the same iterations in every lane
          bool is_hole[kFusedSplatBatch];
          PS_UNROLL
          for (int i = 0; i < kFusedSplatBatch; ++i) {
            const int t = t0 + 32 * i + lane;
            is_hole[i] = t >= Wc || hrow[t];
          }
          PS_UNROLL
          for (int i = 0; i < kFusedSplatBatch; ++i) {
            const uint32_t ballot = __ballot_sync(0xffffffffu, !is_hole[i]);
            if (lane == 0 && t0 + 32 * i < Wc) landed[t0 / 32 + i] = ballot;
          }
        }
      }
      __syncthreads();
      D.grow(F);
      // the edge mask of the own rows: D_0 and a hole among the 8 neighbours (rows beyond the mask rows are outside
      // the image); read by the gather after the passes' barriers
      for (int j = threadIdx.x; j < own_rows * nw; j += blockDim.x) {
        const int ry = j / nw, w = j - ry * nw;
        const int64_t r = y0 - l0 + ry;
        uint32_t near = 0u;  // columns with a hole at most one column away, in rows r - 1 .. r + 1
        for (int64_t rr = r > 0 ? r - 1 : r; rr <= r + 1 && rr < D.n_rows; ++rr) {
          const uint32_t* const d0 = D.row(0, rr);
          const uint32_t h = ~d0[w] & fused_column_bits(w, W);
          const uint32_t hl = w > 0 ? ~d0[w - 1] : 0u, hr = w + 1 < nw ? ~d0[w + 1] & fused_column_bits(w + 1, W) : 0u;
          near |= h | (h << 1) | (hl >> 31) | (h >> 1) | (hr << 31);
        }
        edge[j] = D.row(0, r)[w] & near;
      }
      // 2. the terms, k = F..1
      // (level k's list at the front of the list buffer when F - k is even, else at its end; pass k lists level
      // k - 1 while it computes level k's terms, so one barrier ends both)
      const int64_t cap = term_rows * W;
      auto list_at = [&](int k) {
        D.list_level_at(
            k, counts + k, list, cap, cap, (F - k) % 2 == 0, [&](int64_t r) { return band.dist(l0 + r) <= k; },
            [&](int64_t r, int64_t x) { return static_cast<uint32_t>(((l0 + r - (y0 - F)) << 16) | x); });
      };
      list_at(F);
      __syncthreads();
      for (int k = F; k >= 1; --k) {
        const int n = counts[k];
        const uint32_t* const lk = FusedMasks::listed(list, cap, (F - k) % 2 == 0, n);
        for (int j = threadIdx.x; j < n; j += blockDim.x) {
          const int64_t tr = lk[j] >> 16, x = lk[j] & 0xffffu, y = y0 - F + tr;
          const uint32_t below = neighbours_at(k - 1, y, x);
          const uint32_t above = k < F ? neighbours_at(k + 1, y, x) : 0u;
          // fill_backward_term's arithmetic, (gradient + the neighbour sum of the terms above) x 1 / count below,
          // for kFusedPlaneBatch planes at once, the disparity with the first: every load of a batch is issued
          // before its stores (a term's store may alias a later load as far as the compiler knows; no term is read
          // in the pass that writes it).
          const img_acc wi = img_acc(1) / static_cast<img_acc>(popcount8(below));
          const disp_acc wd = disp_acc(1) / static_cast<disp_acc>(popcount8(below));
          for (int64_t c0 = 0; c0 < C || c0 == 0; c0 += kFusedPlaneBatch) {
            img_acc v[kFusedPlaneBatch], sa[kFusedPlaneBatch];
            PS_UNROLL
            for (int p = 0; p < kFusedPlaneBatch; ++p) {
              v[p] = c0 + p < C ? static_cast<img_acc>(grad[(b * C + c0 + p) * HW + y * W + x]) : img_acc(0);
              sa[p] = img_acc(0);
            }
            disp_acc vd = c0 == 0 ? static_cast<disp_acc>(grad_d[b * HW + y * W + x]) : disp_acc(0), sad = disp_acc(0);
            if (above != 0u) {
              add_terms(above, y, x, c0, sa, sad);
              PS_UNROLL
              for (int p = 0; p < kFusedPlaneBatch; ++p) v[p] += sa[p];
              vd += sad;
            }
            PS_UNROLL
            for (int p = 0; p < kFusedPlaneBatch; ++p)
              if (c0 + p < C) term_at(sterm, C, c0 + p, y, x) = v[p] * wi;
            if (c0 == 0) term_at(sterm_d, 1, 0, y, x) = vd * wd;
          }
        }
        if (k > 1) list_at(k - 1);
        __syncthreads();  // the next pass reads these terms and the list of its level
      }
    }
    // 3. the gather at the band's own source pixels. Most sources only copy their target's gradient (or are not
    // valid and get 0), and a fallback pixel (a hole beyond F levels) adds its own: a source whose target is in the
    // edge mask (it also sums the terms of its target's level-1 neighbours; about 1.5 % of the sources at
    // 8x3x256x512) is deferred to a list (in the pass lists' buffer, free after the passes) and done after a
    // barrier, a thread each, so that the other lanes of its warp do not wait for it (inline, nearly every warp had
    // such a lane and ran it; it was most of the gather's instructions). The fallback pixels (about 8 % of the
    // sources there at fill_iters 4) were deferred too until 2026-12-22; done in the main loop, with their loads
    // batched with the targets', the backward took 0.887 of the time at 8x3x256x512 and 0.836 at 16x3x1024x2048 on
    // the H100 (docs/benchmarks.md, "Fallback sources in the gather's main loop"). Pixels are addressed by 32-bit
    // offsets within the band, i = ry W + x (R W < 2^31), from the band's first pixel; a deferred entry is
    // (ry << 16) | x, ry = y - y0.
    const int64_t own_at = b * HW + y0 * W;      // the band's first pixel in a [B, 1, H, W] tensor
    const int64_t img_at = b * C * HW + y0 * W;  // and in plane 0 of a [B, C, H, W] tensor
    const uint32_t* const fallen = D.row(F, y0 - l0);  // D_F of the own rows (F > 0): its zeros take the fallback
    // bit x of own row ry of a mask of the own rows (nw words a row)
    auto bit = [nw](const uint32_t* m, int ry, int x) { return ((m[ry * nw + (x >> 5)] >> (x & 31)) & 1u) != 0u; };
    // t's level-1 neighbours: t is landed, so every neighbour is in D_1 and those of level 1 are its holes
    auto target_neighbours = [&](int ry, int t) {
      return D.neighbour_bits(y0 - l0 + ry, t,
                              [&](int64_t rr, int64_t w) { return ~D.row(0, rr)[w] & fused_column_bits(w, W); });
    };
    // gather_backward_term_pixel's sum at (y0 + ry, x) (any case), kFusedPlaneBatch planes at once, the disparity
    // with the first, each batch's loads before its stores (as in the passes); t: the target column (-1: none
    // won); m: t's level-1 neighbours
    auto gather_at = [&](int ry, int x, int t, bool fallback, uint32_t m) {
      const bool won = t >= 0, ext = m != 0u;
      const int src = ry * Wc + x, dst = ry * Wc + t;  // dst read only when won
      for (int64_t c0 = 0; c0 < C || c0 == 0; c0 += kFusedPlaneBatch) {
        const img_t* const plane = grad + img_at + c0 * HW;
        img_acc gq[kFusedPlaneBatch], eq[kFusedPlaneBatch], gp[kFusedPlaneBatch];
        PS_UNROLL
        for (int p = 0; p < kFusedPlaneBatch; ++p) {
          const bool in = c0 + p < C;
          gq[p] = in && won ? static_cast<img_acc>(plane[p * HW + dst]) : img_acc(0);
          gp[p] = in && fallback ? static_cast<img_acc>(plane[p * HW + src]) : img_acc(0);
          eq[p] = img_acc(0);
        }
        const disp_acc gqd = c0 == 0 && won ? static_cast<disp_acc>(grad_d[own_at + dst]) : disp_acc(0);
        const disp_acc gpd = c0 == 0 && fallback ? static_cast<disp_acc>(grad_d[own_at + src]) : disp_acc(0);
        disp_acc eqd = disp_acc(0);
        if (ext) add_terms(m, y0 + ry, t, c0, eq, eqd);
        img_t* const out = gimg + img_at + c0 * HW;
        PS_UNROLL
        for (int p = 0; p < kFusedPlaneBatch; ++p)
          if (c0 + p < C) out[p * HW + src] = static_cast<img_t>(gather_sum(won, gq[p], ext, eq[p], fallback, gp[p]));
        if (c0 == 0) gdisp[own_at + src] = static_cast<disp_t>(gather_sum(won, gqd, ext, eqd, fallback, gpd));
      }
    };
    // The main loop, kFusedSplatBatch sources a thread at once (their valid bits and disparities loaded first, so
    // those loads overlap). np: std::integral_constant<int, NP>; NP > 0: the image has NP planes, whose band
    // pointers are kept (a pixel's address is then one 32-bit offset from one of them); NP = 0: any C, through
    // gather_at. A copied gradient is gather_sum's with won and nothing else: the target's value, converted to the
    // accumulation type and back.
    const int n_own = own_rows * Wc;
    const FusedDivider by_w(static_cast<uint32_t>(Wc));
    auto gather_main = [&](auto np) {
      constexpr int NP = decltype(np)::value;
      constexpr int NPtr = NP > 0 ? NP : 1;
      const img_t* gband[NPtr];
      img_t* oband[NPtr];
      PS_UNROLL
      for (int p = 0; p < NPtr; ++p)
        gband[p] = fused_opaque(grad + img_at + p * HW), oband[p] = fused_opaque(gimg + img_at + p * HW);
      const disp_t* const gdband = fused_opaque(grad_d + own_at);
      disp_t* const odband = fused_opaque(gdisp + own_at);
      const bool* const vband = fused_opaque(valid + own_at);
      const disp_t* const dband = fused_opaque(disp + own_at);
      for (int i0 = threadIdx.x; i0 < n_own; i0 += static_cast<int>(blockDim.x) * kFusedSplatBatch) {
        bool ok[kFusedSplatBatch];
        float dv[kFusedSplatBatch];
        PS_UNROLL
        for (int u = 0; u < kFusedSplatBatch; ++u) {
          const int i = i0 + static_cast<int>(blockDim.x) * u;
          ok[u] = i < n_own && vband[i];
          dv[u] = i < n_own ? static_cast<float>(dband[i]) : 0.f;
        }
        // each source's own row, column and target (-1: none won), and whether it is done here (else it is
        // deferred, or beyond the band)
        int ryu[kFusedSplatBatch], xu[kFusedSplatBatch], tu[kFusedSplatBatch];
        bool here[kFusedSplatBatch], fb[kFusedSplatBatch];  // fb: a fallback pixel (a hole beyond F levels)
        PS_UNROLL
        for (int u = 0; u < kFusedSplatBatch; ++u) {
          const int i = i0 + static_cast<int>(blockDim.x) * u;
          ryu[u] = static_cast<int>(by_w.div(static_cast<uint32_t>(i)));
          xu[u] = i - ryu[u] * Wc;
          here[u] = i < n_own;
          tu[u] = here[u] && ok[u] ? static_cast<int>(target_column(xu[u], baseline, dv[u], W)) : -1;
          fb[u] = here[u] && F > 0 && !bit(fallen, ryu[u], xu[u]);
          if (here[u] && F > 0 && tu[u] >= 0 && bit(edge, ryu[u], tu[u])) {
            list[atomicAdd(n_deferred, 1)] = (static_cast<uint32_t>(ryu[u]) << 16) | static_cast<uint32_t>(xu[u]);
            here[u] = false;
          }
        }
        if constexpr (NP == 0) {
          PS_UNROLL
          for (int u = 0; u < kFusedSplatBatch; ++u)
            if (here[u]) gather_at(ryu[u], xu[u], tu[u], fb[u], 0u);
        } else {
          // the targets' gradients of all the thread's sources, and a fallback source's own, loaded before any of
          // their stores (a store may alias a later load as far as the compiler knows, so one source at a time
          // waited for memory once each)
          img_t v[kFusedSplatBatch][NPtr], vp[kFusedSplatBatch][NPtr];
          disp_t vd[kFusedSplatBatch], vpd[kFusedSplatBatch];
          PS_UNROLL
          for (int u = 0; u < kFusedSplatBatch; ++u) {
            const int i = i0 + static_cast<int>(blockDim.x) * u;
            const int dst = ryu[u] * Wc + tu[u];
            const bool won = here[u] && tu[u] >= 0, own = here[u] && fb[u];
            PS_UNROLL
            for (int p = 0; p < NP; ++p) {
              v[u][p] = won ? gband[p][dst] : img_t(0);
              vp[u][p] = own ? gband[p][i] : img_t(0);
            }
            vd[u] = won ? gdband[dst] : disp_t(0);
            vpd[u] = own ? gdband[i] : disp_t(0);
          }
          // gather_sum's arithmetic without a target term: the target's gradient (0 when none won), plus the own
          // one at a fallback source, in the accumulation type
          PS_UNROLL
          for (int u = 0; u < kFusedSplatBatch; ++u) {
            if (!here[u]) continue;
            const int i = i0 + static_cast<int>(blockDim.x) * u;
            const bool won = tu[u] >= 0;
            PS_UNROLL
            for (int p = 0; p < NP; ++p)
              oband[p][i] = static_cast<img_t>(gather_sum(won, static_cast<img_acc>(v[u][p]), false, img_acc(0), fb[u],
                                                          static_cast<img_acc>(vp[u][p])));
            odband[i] = static_cast<disp_t>(gather_sum(won, static_cast<disp_acc>(vd[u]), false, disp_acc(0), fb[u],
                                                       static_cast<disp_acc>(vpd[u])));
          }
        }
      }
    };
    fused_with_planes(C, gather_main);
    if (F > 0) {
      __syncthreads();  // the deferred list is complete
      const int n = *n_deferred;
      for (int j = threadIdx.x; j < n; j += blockDim.x) {
        const int ry = static_cast<int>(list[j] >> 16), x = static_cast<int>(list[j] & 0xffffu), i = ry * Wc + x;
        // the same target as above (the same arithmetic on the same valid bit and disparity)
        const float d = static_cast<float>(disp[own_at + i]);
        const int t = valid[own_at + i] ? static_cast<int>(target_column(x, baseline, d, W)) : -1;
        gather_at(ry, x, t, !bit(fallen, ry, x), t >= 0 ? target_neighbours(ry, t) : 0u);
      }
    }
    __syncthreads();  // the next band rewrites the masks, the lists and the scratch
  }
}

}  // namespace pseudostereo
