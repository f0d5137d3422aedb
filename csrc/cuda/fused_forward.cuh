// The fused forward (PSEUDOSTEREO_CUDA_FILL=fused, launch.cuh): the splat and every pass of the hole filling in
// one launch. The other variants run the splat (splat.cuh) and then the filling in one or more further launches;
// at the training size each of those launches costs 10-16 us on an H100 or H200 for a few thousand holes
// (docs/benchmarks.md), so this variant has none.
//
// One block per band of R own image rows (all W columns). A level-k hole takes the mean of its level-(k-1)
// neighbours, so a hole of the band depends on pixels up to F rows away: the block also splats the F rows above
// and below its band (its halo rows, which other bands own) once more, writing nothing of them to the outputs.
//   1. the splat, one warp per row (its own z-buffer of W 64-bit keys in shared memory, only warp barriers): at
//      the band's own rows it writes what splat.cuh writes (the winners' values, hole, valid), and starts each hole
//      as its source pixel (what it keeps when no pass reaches it; 0 when fill_iters is 0); at every row it keeps
//      the landed pixels as a bit mask (one 32-bit word per 32 columns) and, at the halo rows, each target's
//      winning source column (16 bits), the value a landed halo pixel has;
//   2. the levels: D_0 = landed, D_k = D_0 grown by k pixels in the 8 directions, all k in one step (word shifts
//      and ORs, FusedMasks::grow); a pixel's level is the first k with its bit in D_k (its chessboard distance to
//      a landed pixel);
//   3. pass k = 1..F: the level-k pixels at most F - k rows outside the band (a level-k pixel's level-(k-1)
//      neighbours are at most one row further out) are listed in shared memory (by pass k - 1, level 1's after
//      step 2; FusedMasks::list_level_at) and take the mean of their
//      level-(k-1) neighbours: the outputs at the band's own rows (written by this block in step 1 or pass
//      k - 1), the winners' values at landed halo pixels, and scratch of this block's own at filled halo pixels.
// The levels of halo rows are computed from the rows the block has, which may miss a landed pixel beyond them;
// a pixel e rows outside the band is used only where its level is at most F - e, and such a level only needs
// pixels within F rows of the band, so every level used is exact. __syncthreads separates the steps and the
// passes (one barrier ends a pass and the listing of the next level), which makes a step's global and shared
// writes visible to the next; no value is read in the pass that writes it. The sums run in neighbour order in the
// op's accumulation type and are stored in the value dtype, as render_common.h's fill_mean does, so the result is
// bitwise the CPU kernel's.
//
// Compiles for the host too (tests/emulated_cuda), where the grid-stride band loop runs every band in one block.
#pragma once

#include <ATen/OpMathType.h>

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <type_traits>

#include "cuda/fill_band.cuh"
#include "render_common.h"

namespace pseudostereo {

// The fused forward serves fill_iters 0 .. kFusedMaxFill and W up to kFusedMaxWidth (16-bit source columns);
// larger values use the pixel kernels.
constexpr int kFusedMaxFill = 8;
constexpr int64_t kFusedMaxWidth = 65535;
// 8 warps; __launch_bounds__(kFusedThreads, kFusedForwardBlocks) holds the kernel to 128 registers a thread, so 2
// blocks share an SM (ptxas, sm_90, float: 128 registers, nothing spilled). Until 2026-12-22 the bound was 3 blocks
// (80 registers): 8 bytes spilled, and 176 once the passes loaded a batch of planes at once, mostly long-lived
// values of the band loop. With the batched passes, 2 blocks without spills were faster than 3 with them at every
// shape measured on an H200 (docs/benchmarks.md, "The fused forward's passes, a batch of planes at once"): 42.5
// against 57.6 us at 8x3x256x512, 63.6 against 80.0 at 2x3x375x1242. A bound of 4 blocks (64 registers) was 14-26 %
// slower than 3 on the H100 (2026-12-21).
constexpr int kFusedThreads = 256;
constexpr int kFusedForwardBlocks = 2;
// The split fill (render_split_fill_kernel): 2 blocks an SM by registers (128 a thread; at 3, 80 a thread, it
// spilled 52 bytes).
constexpr int kSplitFillBlocks = 2;
// The split fill's blocks: kFusedThreads threads, or kSplitFillSmallThreads (PSEUDOSTEREO_CUDA_FILL_THREADS) with
// twice the blocks an SM at the same 128 registers a thread. A band's passes work on a few dozen holes (median;
// docs/benchmarks.md, "How long the passes' lists are"), so half the threads may serve a band as fast, and twice
// the bands are in flight.
constexpr int kSplitFillSmallThreads = 128;
// The split fill's pass lists hold at most this many entries (16 KB), where the fused forward's have a slot for
// every pixel of the band's rows (ext_rows x W: 196 KB at W = 2048 with 16 own rows, which allowed one block an SM
// from 5 own rows on). The two levels a pass has listed hold a few hundred pixels at the benchmark's shapes (at
// 8x3x256x512 a band's level lists have median 9-43 and at most 269 entries); a level that does not fit is worked
// from its mask words instead (fused_passes), with the same results.
constexpr int64_t kSplitListCap = 4096;
// The split fill's value slots (fused_passes' slots): a level-k hole's values (its C image planes and its disparity)
// kept in shared memory for pass k + 1 to read, where it read them from the outputs and the halo scratch in global
// memory. kSplitSlotCap slots, used by two levels at a time (at 8x3x256x512 a band's levels 1 to 3 hold median
// 27-43 and at most 269 holes), and a map from a pixel of the band's rows to its slot (2 bytes a pixel), kept only
// where the map takes at most kSplitSlotMapPixels pixels (32 KB) and C is 1 or 3. PSEUDOSTEREO_CUDA_FILL_SLOTS=0
// turns them off (launch.cuh's cuda_fill_slots).
constexpr int64_t kSplitSlotCap = 1024;
constexpr int64_t kSplitSlotMapPixels = 16384;
constexpr uint16_t kFusedNoSource = 0xffffu;
// the columns a lane handles at once: kFusedSplatBatch in the backward's landed masks and gather
// (render_fused_backward_kernel); in the forward's splat (step 1), kFusedForwardKeyBatch for the disparities'
// loads and the z-buffer atomics, kFusedForwardSplatBatch for reading the keys and the winners' values (128
// registers at 2 blocks an SM: 8 and 16 took 122, 128 with the row pointers, no spills; 16 for both spilled 304
// bytes). On the H200 (2026-12-22) 8 for both timed the same as 4: 41.4 against 41.2 us at 8x3x256x512; on the
// H100 (2026-12-22, docs/benchmarks.md) 16 disparities at once against 8 were 0.987 at 8x3x256x512, 0.965 at
// 16x3x1024x2048.
constexpr int kFusedSplatBatch = 4;
constexpr int kFusedForwardSplatBatch = 8;
constexpr int kFusedForwardKeyBatch = 16;
// the image planes whose winners' values a lane of the splat loads at once (3: RGB in one round)
constexpr int kFusedPlaneBatch = 3;

// Geometry of one launch: R own rows per band, reach (= F) halo rows on each side whose splat the band redoes,
// ext_rows = R + 2F the most rows of one band, words = ceil(W / 32) mask words per row. Shared memory, in this
// order: the warps' z-buffers (warps x W keys), which after the splat hold the pass lists (ext_rows x W entries,
// each (r << 16) | x for the pixel at row index r, column x), then the halo rows' winners (2F x W), then the masks
// D_0..D_F (max(F, 1) + 1 x ext_rows x words; during the splat D_1's own rows hold the won bits, the sources that
// won their target) and the list counts. The split fill has no z-buffers and no winners: its lists hold list_cap
// entries, at most kSplitListCap (fused_passes' kCapped), and its masks follow them.
struct FusedLaunch {
  int64_t R = 0, bands_per_image = 0, bands = 0, reach = 0, ext_rows = 0, words = 0, list_cap = 0;
  size_t keys_bytes = 0, winners_offset = 0, masks_offset = 0, counts_offset = 0, smem = 0;
  // the split fill's value slots (0 slots: none): the map (ext_rows x W uint16), the image planes' slots (slot_cap x
  // C values) and the disparities' (slot_cap values), after the counts
  int64_t slot_cap = 0;
  size_t map_offset = 0, slot_img_offset = 0, slot_disp_offset = 0;
};

// The most own rows of a band that fused_band_rows considers.
constexpr int64_t kFusedMaxBandRows = 16;

// The own rows R of a fused launch's bands (fused_launch, fused_backward_launch): `rows` when > 0
// (PSEUDOSTEREO_CUDA_BAND_ROWS), else the R from 1 to kFusedMaxBandRows (and at most H) with the least modelled
// time waves(R) x max(R + 2F, warps). A block works on its band's R own rows and 2F halo rows (the forward redoes
// their splat, the backward their terms), and the blocks that fit on the GPU at once, sms x per_sm(smem_of(R)) (the
// kernel's registers and the band's shared memory set per_sm), run the bands in waves of about one band's time
// each. A launch a little over a whole number of waves pays a whole wave more: on the H200 (2026-12-21,
// docs/benchmarks.md) the fused backward at 8x3x256x512 took 118 us with 512 bands of 4 rows for 396 resident
// blocks, against 71 us at 6x3x256x512 (384 bands). A band of fewer rows than the block's warps (its splat and
// masks run a warp a row) takes about as long as one of `warps` rows: with fill_iters 0 the model without that
// floor tied every R and took bands of 1 row, 57.9 us forward and 23.3 us backward at 8x3x256x512 on the H100
// against 16.4 and 16.4 us with bands of 8 rows (2026-12-22, docs/benchmarks.md, "Bands of at least a warp's
// rows"). Ties go to the smaller R (more bands for an SM to overlap); an R whose band does not fit (per_sm 0) is
// skipped, and when none fits the result is 1.
template <typename SmemOf, typename PerSm>
inline int64_t fused_band_rows(int64_t B, int64_t H, int F, int64_t rows, int64_t sms, SmemOf smem_of,
                               PerSm per_sm, int64_t warps = kFusedThreads / 32) {
  if (rows > 0) return rows;
  int64_t best = 1, best_cost = -1;
  for (int64_t R = 1; R <= std::min<int64_t>(H, kFusedMaxBandRows); ++R) {
    const int64_t slots = sms * static_cast<int64_t>(per_sm(smem_of(R)));
    if (slots <= 0) continue;
    const int64_t bands = B * ((H + R - 1) / R);
    const int64_t cost = (bands + slots - 1) / slots * std::max<int64_t>(R + 2 * F, warps);
    if (best_cost < 0 || cost < best_cost) best = R, best_cost = cost;
  }
  return best;
}

// The geometry of a fused forward launch with R own rows per band; fill_only: of the split fill's launch
// (render_split_fill_kernel), which has no z-buffers and no halo winners, only the lists, the masks and the counts,
// and, with img_bytes > 0 (C image values a slot, img_bytes = C sizeof(img_t), and disp_bytes = sizeof(disp_t)),
// the value slots where the map fits kSplitSlotMapPixels.
inline FusedLaunch fused_geometry(int64_t B, int64_t H, int64_t W, int F, int64_t R, bool fill_only = false,
                                  size_t img_bytes = 0, size_t disp_bytes = 0) {
  FusedLaunch L;
  L.R = R;
  L.bands_per_image = (H + R - 1) / R;
  L.bands = B * L.bands_per_image;
  L.reach = F;
  L.ext_rows = L.R + 2 * F;
  L.words = (W + 31) / 32;
  const size_t keys = fill_only ? 0 : static_cast<size_t>(kFusedThreads / 32) * W * sizeof(unsigned long long);
  L.list_cap = fill_only ? std::min<int64_t>(L.ext_rows * W, kSplitListCap) : L.ext_rows * W;
  const size_t lists = static_cast<size_t>(L.list_cap) * sizeof(uint32_t);
  L.keys_bytes = std::max(keys, lists);
  L.winners_offset = L.keys_bytes;
  const size_t winners = fill_only ? 0 : static_cast<size_t>(2 * F) * W * sizeof(uint16_t);
  L.masks_offset = (L.winners_offset + winners + 15) / 16 * 16;
  const size_t masks = static_cast<size_t>(std::max(F, 1) + 1) * L.ext_rows * L.words * sizeof(uint32_t);
  L.counts_offset = L.masks_offset + masks;
  L.smem = L.counts_offset + 16 * sizeof(int);
  if (fill_only && img_bytes > 0 && F >= 2 && L.ext_rows * W <= kSplitSlotMapPixels) {
    auto align16 = [](size_t n) { return (n + 15) / 16 * 16; };
    L.slot_cap = kSplitSlotCap;
    L.map_offset = align16(L.smem);
    L.slot_img_offset = align16(L.map_offset + static_cast<size_t>(L.ext_rows * W) * sizeof(uint16_t));
    L.slot_disp_offset = align16(L.slot_img_offset + static_cast<size_t>(L.slot_cap) * img_bytes);
    L.smem = L.slot_disp_offset + static_cast<size_t>(L.slot_cap) * disp_bytes;
  }
  return L;
}

// rows: see fused_band_rows; per_sm(smem): the blocks of the kernel that fit on an SM with smem bytes of dynamic
// shared memory (0 when it does not fit at all).
template <typename PerSm>
inline FusedLaunch fused_launch(int64_t B, int64_t H, int64_t W, int F, int64_t rows, int64_t sms, PerSm per_sm) {
  const auto smem_of = [&](int64_t R) { return fused_geometry(B, H, W, F, R).smem; };
  return fused_geometry(B, H, W, F, fused_band_rows(B, H, F, rows, sms, smem_of, per_sm));
}

// The split forward's two launches (PSEUDOSTEREO_CUDA_FILL=split): the splat, render_fused_kernel<..., true> with
// bands of fused_launch's choice for F = 0 (no halo rows), and the fill, render_split_fill_kernel with bands of R own
// rows and F halo rows on each side; rows > 0 sets the splat's R (PSEUDOSTEREO_CUDA_BAND_ROWS), fill_rows > 0 the
// fill's (PSEUDOSTEREO_CUDA_FILL_ROWS). The fill's R is fused_band_rows' choice: its bands' work is latency (a mask
// load and F passes of a few dozen holes), which the model's waves x max(R + 2F, warps) only approximates.
// threads: the fill's block size (kFusedThreads or kSplitFillSmallThreads), whose warps are the model's floor.
// img_bytes, disp_bytes: fused_geometry's (0: no value slots).
template <typename PerSm>
inline FusedLaunch split_fill_launch(int64_t B, int64_t H, int64_t W, int F, int64_t fill_rows, int64_t sms,
                                     PerSm per_sm, int threads = kFusedThreads, size_t img_bytes = 0,
                                     size_t disp_bytes = 0) {
  const auto smem_of = [&](int64_t R) { return fused_geometry(B, H, W, F, R, true, img_bytes, disp_bytes).smem; };
  return fused_geometry(B, H, W, F, fused_band_rows(B, H, F, fill_rows, sms, smem_of, per_sm, threads / 32), true,
                        img_bytes, disp_bytes);
}

// n / d for 0 <= n < 2^31 and 1 <= d < 2^31 as a multiply-high, an add and a shift (Granlund and Montgomery's
// round-up method), where the compiler's 32-bit division by a runtime divisor is about 20 instructions: with s the
// least integer where 2^s >= d and m = floor(2^32 (2^s - d) / d) + 1 (which fits 32 bits since 2^s - d < d), the
// quotient is (hi32(n m) + n) >> s, and n < 2^31 keeps the sum within 32 bits.
struct FusedDivider {
  uint32_t m = 1u;
  int s = 0;
  PS_HD explicit FusedDivider(uint32_t d) {
    if (d == 0u) return;  // (never used: no launch has an empty row; this only keeps the division defined)
    while ((uint64_t{1} << s) < d) ++s;
    m = static_cast<uint32_t>(((uint64_t{1} << 32) * ((uint64_t{1} << s) - d)) / d + 1u);
  }
  PS_HD uint32_t div(uint32_t n) const {
#if defined(__CUDA_ARCH__)
    const uint32_t hi = __umulhi(n, m);
#else
    const uint32_t hi = static_cast<uint32_t>((static_cast<uint64_t>(n) * m) >> 32);
#endif
    return (hi + n) >> s;
  }
};

// p itself, as a value the device compiler cannot see through: a band's pointer (a kernel argument plus a 64-bit
// offset) is then kept in registers and a pixel's address is one multiply-add of its 32-bit offset, where nvcc
// otherwise re-derives it from the argument at each access (a 64-bit add and two LEAs, sm_90).
template <typename T>
PS_HD T* fused_opaque(T* p) {
#if defined(__CUDA_ARCH__)
  asm("" : "+l"(p));
  __builtin_assume(__isGlobal(p));  // so that its accesses stay global ones (LDG / STG), not generic
#endif
  return p;
}

// f(std::integral_constant<int, NP>{}) with NP = C for the image planes the fused kernels specialise (3 and 1: their
// planes' pointers then stay in registers), NP = 0 for any other C.
template <typename F>
PS_HD void fused_with_planes(int64_t C, const F& f) {
  if (C == 3)
    f(std::integral_constant<int, 3>{});
  else if (C == 1)
    f(std::integral_constant<int, 1>{});
  else
    f(std::integral_constant<int, 0>{});
}

// Bits of mask word w that are columns of the image (the last word of a row may be partial).
PS_HD uint32_t fused_column_bits(int64_t w, int64_t W) {
  const int64_t n = W - 32 * w;
  return n >= 32 ? 0xffffffffu : ((1u << n) - 1u);
}

// The bit masks D_0..D_F of a band's rows in shared memory (the fused forward and backward): D_k of the row at
// index r at row(k, r), one word per 32 columns; D_0 the landed pixels, D_k those at most k pixels from one.
struct FusedMasks {
  uint32_t* masks;
  int64_t n_rows, words, W;
  PS_HD uint32_t* row(int k, int64_t r) const { return masks + (k * n_rows + r) * words; }
  // The level-j pixels of word w of row r: D_j and not D_(j-1)
  PS_HD uint32_t level_word(int j, int64_t r, int64_t w) const {
    const uint32_t d = row(j, r)[w];
    return j == 0 ? d : d & ~row(j - 1, r)[w];
  }
  // Bit i set when neighbour i of (r, x) (render_common.h's order) is within the rows [0, n_rows) and the columns
  // and its bit is set in word(rr, w), row rr's word w of a mask with no bits beyond column W - 1 (every D_k's and
  // level_word's). Word operations: three rows' bits x - 1, x, x + 1, from word x / 32 and, at its ends, the
  // neighbour word; it was 8 pixel tests of two loads and 64-bit address arithmetic each.
  template <typename Word>
  PS_HD uint32_t neighbour_bits(int64_t r, int64_t x, const Word& word) const {
    const int64_t w = x >> 5;
    const int s = static_cast<int>(x & 31);
    // bits 0, 1, 2: columns x - 1, x, x + 1 of row rr
    auto three = [&](int64_t rr) {
      const uint32_t c = word(rr, w);
      const uint32_t left = s > 0 ? (c >> (s - 1)) & 1u : (w > 0 ? word(rr, w - 1) >> 31 : 0u);
      const uint32_t right = s < 31 ? (c >> (s + 1)) & 1u : (w + 1 < words ? word(rr, w + 1) & 1u : 0u);
      return left | (((c >> s) & 1u) << 1) | (right << 2);
    };
    uint32_t m = 0u;
    if (r > 0) m |= three(r - 1);  // neighbours 0, 1, 2
    const uint32_t mid = three(r);  // neighbours 3, 4: columns x - 1, x + 1
    m |= ((mid & 1u) << 3) | (((mid >> 2) & 1u) << 4);
    if (r + 1 < n_rows) m |= three(r + 1) << 5;  // neighbours 5, 6, 7
    return m;
  }
  // Bit i set when neighbour i of (r, x) is within the rows and columns and has level j.
  PS_HD uint32_t neighbours_with_level(int j, int64_t r, int64_t x) const {
    return neighbour_bits(r, x, [&](int64_t rr, int64_t w) { return level_word(j, rr, w); });
  }
  // D_1..D_F from D_0 in one step, one barrier at its end. D_k is what growing D_0 by one pixel in the 8 directions
  // k times within the rows and the image's columns gives: D_0 dilated by the square of side 2k + 1, clipped to
  // that rectangle (a king's path between two of its pixels stays in it). The square is separable: a word's OR
  // over rows r - k .. r + k (of it and its two neighbour words), then within k columns (k <= kFusedMaxFill < 32,
  // so the neighbour words hold every column in reach). It was F steps of one pixel, each ending with a barrier.
  __device__ __forceinline__ void grow(int F) const {
    // (32-bit indices: a band has at most kFusedMaxBandRows + 4 kFusedMaxFill rows of at most 2048 words)
    const int n = static_cast<int>(n_rows * words), nw = static_cast<int>(words);
    for (int i = threadIdx.x; i < n; i += blockDim.x) {
      const int r = i / nw, w = i - r * nw;
      uint32_t vl = 0u, vc = 0u, vr = 0u;  // the OR of D_0's rows in reach, words w - 1, w, w + 1
      auto add_row = [&](int64_t rr) {
        if (rr < 0 || rr >= n_rows) return;
        const uint32_t* const m = row(0, rr);
        vc |= m[w];
        if (w > 0) vl |= m[w - 1];
        if (w + 1 < words) vr |= m[w + 1];
      };
      add_row(r);
      for (int k = 1; k <= F; ++k) {
        add_row(r - k);
        add_row(r + k);
        uint32_t grown = vc;
        for (int s = 1; s <= k; ++s) grown |= (vc << s) | (vl >> (32 - s)) | (vc >> s) | (vr << (32 - s));
        row(k, 0)[i] = grown & fused_column_bits(w, W);
      }
    }
    __syncthreads();
  }
  // Lists entry(r, x) for every level-k pixel of the rows r with keep(r) (any order; *count starts at 0): at
  // list[0 .. *count) when `front`, else at list[cap - *count .. cap). No barrier: a pass lists the next level's
  // pixels at the other end while it reads its own, and the two levels' pixels are distinct pixels of the rows, so
  // with cap at least the rows' pixels they never overlap. A word's entries are written only where they end within
  // `limit` entries of their end of the list (the space the other level leaves); *count counts them all, so
  // *count > limit says the list is incomplete.
  template <typename Keep, typename Entry>
  __device__ __forceinline__ void list_level_at(int k, int* count, uint32_t* list, int64_t cap, int64_t limit,
                                                bool front, const Keep& keep, const Entry& entry) const {
    const int n = static_cast<int>(n_rows * words), nw = static_cast<int>(words);  // as in grow
    for (int i = threadIdx.x; i < n; i += blockDim.x) {
      const int r = i / nw, w = i - r * nw;
      if (!keep(r)) continue;
      uint32_t todo = row(k, 0)[i] & ~row(k - 1, 0)[i];
      if (todo == 0u) continue;
      const int n = __popc(todo);
      int64_t at = atomicAdd(count, n);
      if (at + n > limit) continue;
      if (!front) at = cap - at - n;
      while (todo != 0u) {
        const int j = __ffs(static_cast<int>(todo)) - 1;
        todo &= todo - 1u;
        list[at++] = entry(r, 32 * w + j);
      }
    }
  }
  // The start of level k's list written by list_level_at with `front`, once *count is final.
  PS_HD static const uint32_t* listed(const uint32_t* list, int64_t cap, bool front, int count) {
    return front ? list : list + cap - count;
  }
};

// Step 3 of the fused forward and the passes of the split fill (render_split_fill_kernel), with D_0..D_F of the
// band's rows in D: pass k = 1..F fills the level-k pixels at most F - k rows outside the band with the mean of
// their level-(k-1) neighbours. Those are read from `out` and `rdisp` at the band's own rows (written by the splat
// or by pass k - 1), from the block's scratch at filled halo pixels, and at landed halo pixels (k = 1) from the
// image at their winner's column (kViaWinners, the fused forward: `winners` holds the halo rows' winners, 2F x W)
// or from `out` and `rdisp` (the split fill, whose splat launch wrote every row's landed values). Level k's list is
// at the front of the list buffer for odd k, at its end for even k; pass k lists level k + 1 while it fills level
// k, so one barrier ends both. Starts with the level-1 listing (D complete and visible), ends with a barrier.
//
// kCapped (the split fill): the list buffer holds cap entries, fewer than the band's pixels, so two levels may not
// fit side by side. Each level is listed within the space the other leaves (limit: all of it for level 1, cap less
// level k's entries for level k + 1 when level k's list is complete); a pass whose level did not fit (its count
// over its limit) works from the mask words instead, a thread a word and its level-k bits in turn. Every pixel of
// a pass reads only the previous pass's values, so the order in which a pass visits its pixels does not change a
// bit of the result. Without kCapped (the fused forward), cap is the band's pixels and two levels always fit.
//
// Value slots (kCapped with slot_cap > 0, C 1 or 3): pass k < F that works from its list stores each hole's values
// in a slot of shared memory too (level k's slots at the front of the slot_cap slots for odd k, at their end for
// even k, entry j of the list at slot j of its level's part), and slot_map at the hole's row index and column names
// its slot; pass k + 1 then reads its level-k neighbours from the slots instead of the outputs and the scratch (a
// level-k hole beyond the band's rows is then written to the slots alone). Level k stores slots only where its
// list and level k - 1's slots (when they were stored) fit the slot_cap slots together: pass k reads level k - 1's
// while it writes level k's. The same values in the same order, so the results are the same bits.
template <typename img_t, typename disp_t, bool kViaWinners, bool kCapped = false>
__device__ __forceinline__ void fused_passes(const img_t* __restrict__ image, const disp_t* __restrict__ disp,
                                             img_t* out, disp_t* rdisp, img_t* simg, disp_t* sdisp, const Band& band,
                                             const FusedMasks& D, const uint16_t* winners, uint32_t* list,
                                             int* counts, int64_t C, int64_t H, int64_t W, int F,
                                             int64_t list_cap = 0, uint16_t* slot_map = nullptr,
                                             img_t* slot_img = nullptr, disp_t* slot_disp = nullptr,
                                             int slot_cap = 0) {
  using img_acc = at::opmath_type<img_t>;
  using disp_acc = at::opmath_type<disp_t>;
  const int64_t b = band.b, l0 = band.l0, HW = H * W;
  // the halo row y's winners: rows above the band first (y0 - 1 - y), then those below (F + y - y1)
  auto winner_row = [&](int64_t y) { return winners + (y < band.y0 ? band.y0 - 1 - y : F + y - band.y1) * W; };
  const int64_t cap = kCapped ? list_cap : D.n_rows * W;
  int64_t limit = cap;  // the entries the level being listed may take
  auto list_at = [&](int k) {
    D.list_level_at(
        k, counts + k, list, cap, limit, k % 2 == 1, [&](int64_t r) { return band.dist(l0 + r) <= F - k; },
        [&](int64_t r, int64_t x) { return static_cast<uint32_t>((r << 16) | x); });
  };
  const bool slots_on = kCapped && slot_cap > 0 && (C == 1 || C == 3);  // (a constant false without kSlots)
  const int Wc = static_cast<int>(W);
  bool read_slots = false;  // pass k reads its level-(k-1) neighbours from the slots
  int prev_n = 0;           // level k - 1's entries (its slots, when read_slots)
  list_at(1);
  __syncthreads();
  for (int k = 1; k <= F; ++k) {
    const int n = counts[k];
    const bool listed = !kCapped || n <= limit;
    if (kCapped) limit = cap - (listed ? n : 0);  // level k + 1's space
    const uint32_t* const lk = FusedMasks::listed(list, cap, k % 2 == 1, n);
    // pass k stores level k's slots (for pass k + 1), from slot0 on
    const bool write_slots = slots_on && k < F && listed && n + (read_slots ? prev_n : 0) <= slot_cap;
    const int slot0 = k % 2 == 1 ? 0 : slot_cap - n;
    // the mean of the level-(k-1) neighbours of the level-k pixel at row index r, column x (entry j of its list
    // when write_slots)
    auto fill_pixel = [&](int r, int x, int j) {
      const int64_t y = l0 + r;
      const uint32_t m = D.neighbours_with_level(k - 1, r, x);
      const int n_nb = popcount8(m);
      // The neighbours' values, from three rows y - 1, y, y + 1. The planes go in rounds (all C of them for C == 3
      // and C == 1, np: std::integral_constant<int, C>, else kFusedPlaneBatch a round), the disparity with the
      // first, and every load of a round is issued before its stores: a store to `out` may alias a later load as
      // far as the compiler knows (no value is read in the pass that writes it). Each row's plane pointers are set
      // once, so that a neighbour's load is its pointer and a 32-bit column: with 64-bit offsets per load and the
      // planes' bounds tested at run time, a pixel took about 700 instructions (sm_90), most of a pass's time.
      auto round = [&](auto np) {
        constexpr int NP = decltype(np)::value;
        constexpr int NB = NP > 0 ? NP : kFusedPlaneBatch;  // the planes of a round
        for (int64_t c0 = 0; c0 < C || c0 == 0; c0 += NB) {
          img_acc s[NB];
          PS_UNROLL
          for (int p = 0; p < NB; ++p) s[p] = img_acc(0);
          disp_acc sd = disp_acc(0);
          if (NP > 0 && read_slots) {
            // the level-(k-1) neighbours' values from their slots, summed in neighbour order as they come (a
            // shared-memory load is short; the sums are the global path's, in the same order)
            PS_UNROLL
            for (int i = 0; i < 8; ++i) {
              if (!((m >> i) & 1u)) continue;
              const int at = static_cast<int>(slot_map[(r + nb_dy(i)) * Wc + x + nb_dx(i)]);
              PS_UNROLL
              for (int p = 0; p < NB; ++p) s[p] += static_cast<img_acc>(slot_img[at * NB + p]);
              sd += static_cast<disp_acc>(slot_disp[at]);
            }
          } else {
            const img_t* prow[3][NB];
            const disp_t* drow[3];
            bool via_winner[3];
            PS_UNROLL
            for (int ry = 0; ry < 3; ++ry) {
              const int64_t yy = y + ry - 1;
              // a landed halo pixel (k == 1) is read from the image at its winner's column (kViaWinners) or from
              // the outputs; a filled one from the scratch; an own pixel from the outputs (rows outside the image
              // are never read: m has no bits there)
              const bool landed_halo = band.dist(yy) != 0 && k == 1;
              via_winner[ry] = kViaWinners && landed_halo;
              const img_t* const base = landed_halo ? (kViaWinners ? image : out) + (b * C + c0) * HW + yy * W
                                                    : band.row(out, simg, blockIdx.x, C, c0, H, W, yy);
              const int64_t stride = !landed_halo && band.dist(yy) != 0 ? W : HW;
              PS_UNROLL
              for (int p = 0; p < NB; ++p) prow[ry][p] = base + p * stride;
              drow[ry] = landed_halo ? (kViaWinners ? disp : rdisp) + b * HW + yy * W
                                     : band.row(rdisp, sdisp, blockIdx.x, 1, 0, H, W, yy);
            }
            // every neighbour's loads first, then the sums in neighbour order: with a neighbour's loads and adds in
            // one branch (a neighbour absent from m skipped), each add waited for its loads before the next
            // neighbour's were issued, so a hole paid one dependent round trip per neighbour
            img_t v[8][NB];
            disp_t vd[8];
            PS_UNROLL
            for (int i = 0; i < 8; ++i) {
              const bool on = (m >> i) & 1u;
              const int ry = nb_dy(i) + 1;
              const int xx = x + nb_dx(i);
              const int col = on && via_winner[ry] ? static_cast<int>(winner_row(y + ry - 1)[xx]) : xx;
              PS_UNROLL
              for (int p = 0; p < NB; ++p) v[i][p] = on && (NP > 0 || c0 + p < C) ? prow[ry][p][col] : img_t(0);
              vd[i] = on && c0 == 0 ? drow[ry][col] : disp_t(0);
            }
            PS_UNROLL
            for (int i = 0; i < 8; ++i) {
              if (!((m >> i) & 1u)) continue;
              PS_UNROLL
              for (int p = 0; p < NB; ++p)
                if (NP > 0 || c0 + p < C) s[p] += static_cast<img_acc>(v[i][p]);
              if (c0 == 0) sd += static_cast<disp_acc>(vd[i]);
            }
          }
          img_t value[NB];
          PS_UNROLL
          for (int p = 0; p < NB; ++p) value[p] = static_cast<img_t>(s[p] / static_cast<img_acc>(n_nb));
          const disp_t dvalue = static_cast<disp_t>(sd / static_cast<disp_acc>(n_nb));
          if (NP > 0 && write_slots) {
            const int at = slot0 + j;
            slot_map[r * Wc + x] = static_cast<uint16_t>(at);
            PS_UNROLL
            for (int p = 0; p < NB; ++p) slot_img[at * NB + p] = value[p];
            slot_disp[at] = dvalue;
          }
          // (a halo hole whose values are in the slots is read from there alone)
          if (NP > 0 && write_slots && band.dist(y) != 0) continue;
          img_t* const dst = band.row(out, simg, blockIdx.x, C, c0, H, W, y);
          const int64_t dst_stride = band.dist(y) != 0 ? W : HW;
          PS_UNROLL
          for (int p = 0; p < NB; ++p)
            if (NP > 0 || c0 + p < C) dst[p * dst_stride + x] = value[p];
          if (c0 == 0) band.row(rdisp, sdisp, blockIdx.x, 1, 0, H, W, y)[x] = dvalue;
        }
      };
      fused_with_planes(C, round);
    };
    if (listed) {
      for (int j = threadIdx.x; j < n; j += blockDim.x)
        fill_pixel(static_cast<int>(lk[j] >> 16), static_cast<int>(lk[j] & 0xffffu), j);
    } else if (kCapped) {
      // (32-bit indices, as in FusedMasks::grow)
      const int nwords = static_cast<int>(D.n_rows * D.words), nw = static_cast<int>(D.words);
      for (int i = threadIdx.x; i < nwords; i += blockDim.x) {
        const int r = i / nw, w = i - r * nw;
        if (band.dist(l0 + r) > F - k) continue;
        for (uint32_t todo = D.level_word(k, r, w); todo != 0u; todo &= todo - 1u)
          fill_pixel(r, 32 * w + __ffs(static_cast<int>(todo)) - 1, 0);  // (write_slots is false)
      }
    }
    if (k < F) list_at(k + 1);
    read_slots = write_slots;
    prev_n = n;
    __syncthreads();  // the next pass reads these values and the list of its level
  }
}

// simg: [grid, 2 (F - 1), C, W] and sdisp: [grid, 2 (F - 1), W], the filled halo values of the band a block is
// on (Band's halo rows; only the entries of filled holes are written and read). kSplit: the splat launch of the
// split forward (PSEUDOSTEREO_CUDA_FILL=split, render_split_fill_kernel below): bands without halo rows (launched
// with fused_geometry's F = 0 layout), no levels and no passes; F only sets what a hole starts as, and each row's
// landed mask goes to landed_out ([B, H, ceil(W / 32)] words) for the fill launch.
template <typename img_t, typename disp_t, bool kSplit = false>
__global__ void __launch_bounds__(kFusedThreads, kFusedForwardBlocks)
render_fused_kernel(const img_t* __restrict__ image, const disp_t* __restrict__ disp, img_t* out, disp_t* rdisp,
                    bool* __restrict__ hole, bool* __restrict__ valid, img_t* simg, disp_t* sdisp, int64_t B,
                    int64_t C, int64_t H, int64_t W, float baseline, int F, int64_t R, int64_t bands_per_image,
                    size_t winners_offset, size_t masks_offset, size_t counts_offset, uint32_t* landed_out) {
  extern __shared__ __align__(16) uint8_t fused_smem[];
  unsigned long long* const all_keys = reinterpret_cast<unsigned long long*>(fused_smem);
  uint32_t* const list = reinterpret_cast<uint32_t*>(fused_smem);  // after the splat
  uint16_t* const winners = reinterpret_cast<uint16_t*>(fused_smem + winners_offset);
  uint32_t* const masks = reinterpret_cast<uint32_t*>(fused_smem + masks_offset);
  int* const counts = reinterpret_cast<int*>(fused_smem + counts_offset);
  const int warps = blockDim.x / 32, warp = threadIdx.x / 32, lane = threadIdx.x & 31;
  unsigned long long* const keys = all_keys + warp * W;
  const int64_t HW = H * W, words = (W + 31) / 32;
  if (kSplit) pdl_launch_dependents();  // the fill launch waits for this launch's end before it reads anything
  for (int64_t g = blockIdx.x; g < B * bands_per_image; g += gridDim.x) {
    // rows [l0, l1): the band's own rows [y0, y1) and F more on each side (none with kSplit), within the image
    const int reach = kSplit ? 0 : F;
    const Band band(g, bands_per_image, R, H, reach, reach > 0 ? reach - 1 : 0);
    const int64_t b = band.b, l0 = band.l0;
    const img_t* const img_b = image + b * C * HW;
    const disp_t* const disp_b = disp + b * HW;
    const FusedMasks D{masks, band.l1 - band.l0, words, W};  // row index r: row l0 + r
    // the halo row y's winners: rows above the band first (y0 - 1 - y), then those below (F + y - y1)
    auto winner_row = [&](int64_t y) { return winners + (y < band.y0 ? band.y0 - 1 - y : F + y - band.y1) * W; };
    if (threadIdx.x <= kFusedMaxFill) counts[threadIdx.x] = 0;

    // 1. the splat, a warp per row. A lane's columns go in batches (kFusedForwardKeyBatch, then
    // kFusedForwardSplatBatch), each batch's global loads issued before any of its atomics or stores, so one warp
    // keeps several loads in flight (a warp has a whole row, 16 columns a lane at W = 512, and at one load at a time
    // their latency was most of the kernel's time). Columns are 32-bit (W <= kFusedMaxWidth), and a row's planes
    // are reached through row pointers: the 64-bit offset arithmetic per load and store was most of the splat's
    // instructions.
    const int Wc = static_cast<int>(W), nwords = static_cast<int>(words);
    for (int64_t y = l0 + warp; y < band.l1; y += warps) {
      const bool own = band.dist(y) == 0;
      const disp_t* const drow = fused_opaque(disp_b + y * W);
      // the row's won bits (own rows): D_1's row, which step 2 writes after the splat
      uint32_t* const won = D.row(1, y - l0);
      for (int t = lane; t < Wc; t += 32) keys[t] = 0ull;
      if (own)
        for (int w = lane; w < nwords; w += 32) won[w] = 0u;
      __syncwarp();
      for (int x0 = lane; x0 < Wc; x0 += 32 * kFusedForwardKeyBatch) {
        float d[kFusedForwardKeyBatch];
        PS_UNROLL
        for (int i = 0; i < kFusedForwardKeyBatch; ++i) {
          const int x = x0 + 32 * i;
          d[i] = x < Wc ? static_cast<float>(drow[x]) : 0.f;
        }
        PS_UNROLL
        for (int i = 0; i < kFusedForwardKeyBatch; ++i) {
          const int x = x0 + 32 * i;
          const int t = x < Wc ? static_cast<int>(target_column(x, baseline, d[i], W)) : -1;
          if (t >= 0) atomicMax(keys + t, static_cast<unsigned long long>(zkey(d[i], x)));
        }
      }
      __syncwarp();
      uint32_t* const landed = D.row(0, y - l0);
      uint16_t* const wrow = own ? nullptr : winner_row(y);
      const int64_t at = b * HW + y * W;  // row y of image b in a [B, 1, H, W] tensor
      bool* const hrow = fused_opaque(hole + at);
      // every lane runs the same iterations (the ballots' full mask)
      for (int t0 = 0; t0 < Wc; t0 += 32 * kFusedForwardSplatBatch) {
        // the source column of each of the lane's targets, -1 for none (or t >= W)
        int from[kFusedForwardSplatBatch];
        PS_UNROLL
        for (int i = 0; i < kFusedForwardSplatBatch; ++i) {
          const int t = t0 + 32 * i + lane;
          const unsigned long long key = t < Wc ? keys[t] : 0ull;
          const uint32_t ballot = __ballot_sync(0xffffffffu, key != 0ull);
          if (lane == 0 && t0 + 32 * i < Wc) {
            landed[t0 / 32 + i] = ballot;
            if (kSplit) landed_out[(b * H + y) * words + t0 / 32 + i] = ballot;
          }
          from[i] = key != 0ull ? static_cast<int>(key_source(key)) : -1;
        }
        if (!own) {
          PS_UNROLL
          for (int i = 0; i < kFusedForwardSplatBatch; ++i) {
            const int t = t0 + 32 * i + lane;
            if (t < Wc) wrow[t] = from[i] >= 0 ? static_cast<uint16_t>(from[i]) : kFusedNoSource;
          }
          continue;
        }
        // a hole starts as its source pixel (F > 0) or 0 (F = 0); a pass overwrites it when it reaches the hole.
        // A winner's source gets its won bit (each source lands at one target, so wins at most once).
        bool take[kFusedForwardSplatBatch];  // from[i] is the column whose values target i gets (else 0)
        PS_UNROLL
        for (int i = 0; i < kFusedForwardSplatBatch; ++i) {
          const int t = t0 + 32 * i + lane;
          if (from[i] >= 0) atomicOr(won + (from[i] >> 5), 1u << (from[i] & 31));
          if (t < Wc) hrow[t] = from[i] < 0;
          if (from[i] < 0) from[i] = t < Wc && F > 0 ? t : -1;
          take[i] = from[i] >= 0;
        }
        // the winners' values, kFusedPlaneBatch image planes' loads (and, with the first ones, the disparities')
        // before any of their stores: a loop of one plane an iteration (C is known only at run time) issued a
        // plane's loads after the previous plane's stores, so each plane waited for memory once more. For C == 3
        // and C == 1 (np: std::integral_constant<int, C>) the planes' row pointers are kept in registers
        // (fused_opaque), so that a load or store is one multiply-add of its 32-bit column; nvcc had re-derived each
        // address from the kernel argument with 64-bit arithmetic. np 0: any C, kFusedPlaneBatch planes a round.
        disp_t dv[kFusedForwardSplatBatch];
        PS_UNROLL
        for (int i = 0; i < kFusedForwardSplatBatch; ++i) dv[i] = take[i] ? drow[from[i]] : disp_t(0);
        auto values = [&](auto np) {
          constexpr int NP = decltype(np)::value;
          constexpr int NB = NP > 0 ? NP : kFusedPlaneBatch;  // the planes of a round
          disp_t* const rrow = fused_opaque(rdisp + at);
          PS_UNROLL
          for (int i = 0; i < kFusedForwardSplatBatch; ++i) {
            const int t = t0 + 32 * i + lane;
            if (t < Wc) rrow[t] = dv[i];
          }
          for (int64_t c0 = 0; c0 < C; c0 += NB) {
            const img_t* src[NB];
            img_t* dst[NB];
            PS_UNROLL
            for (int p = 0; p < NB; ++p) {
              const int64_t c = c0 + p < C ? c0 + p : 0;  // (a plane beyond C is neither read nor written)
              src[p] = fused_opaque(img_b + c * HW + y * W);  // row y of plane c of image b
              dst[p] = fused_opaque(out + (b * C + c) * HW + y * W);
            }
            img_t v[NB][kFusedForwardSplatBatch];
            PS_UNROLL
            for (int p = 0; p < NB; ++p)
              PS_UNROLL
              for (int i = 0; i < kFusedForwardSplatBatch; ++i)
                v[p][i] = (NP > 0 || c0 + p < C) && take[i] ? src[p][from[i]] : img_t(0);
            PS_UNROLL
            for (int p = 0; p < NB; ++p)
              PS_UNROLL
              for (int i = 0; i < kFusedForwardSplatBatch; ++i) {
                const int t = t0 + 32 * i + lane;
                if ((NP > 0 || c0 + p < C) && t < Wc) dst[p][t] = v[p][i];
              }
          }
        };
        fused_with_planes(C, values);
      }
      if (own) {
        // valid: the source won its target (its key is the target's; keys are unique, so that is its won bit)
        __syncwarp();
        bool* const vrow = fused_opaque(valid + at);
        for (int x = lane; x < Wc; x += 32) vrow[x] = ((won[x >> 5] >> (x & 31)) & 1u) != 0u;
      }
      __syncwarp();  // the warp's next row reuses its keys and won bits
    }
    __syncthreads();
    if (F > 0 && !kSplit) {
      // 2. the levels
      D.grow(F);
      // 3. the passes
      fused_passes<img_t, disp_t, true>(image, disp, out, rdisp, simg, sdisp, band, D, winners, list, counts, C, H, W,
                                        F);
    }
    // the next band rewrites the keys, masks and counts (without passes, nothing read them after the barrier above)
    if (F == 0 || kSplit) __syncthreads();
  }
}

// The fill launch of the split forward (PSEUDOSTEREO_CUDA_FILL=split), after render_fused_kernel<..., true> has
// written every row's outputs (a hole as its source pixel, what it keeps beyond level F) and landed mask: steps 2
// and 3 of the fused forward, with the band's D_0 (its R own rows and F rows on each side) loaded from landed
// (contiguous: the rows of one image follow each other) where the fused forward splats them again. A landed halo
// pixel's value is in `out` and `rdisp` (the splat launch wrote it), so no winners are kept. Other bands write only
// their own rows' holes of levels 1..F, which pass 1 here does not read and passes 2..F read from this block's
// scratch, so no value is read that another block writes in this launch. simg and sdisp as render_fused_kernel's.
// kThreads: the block's threads (kFusedThreads or kSplitFillSmallThreads), at 128 registers a thread either way;
// list_cap: the entries of the pass lists (FusedLaunch::list_cap).
// kSlots: with the value slots of fused_passes (slot_cap of them, at the offsets given); without, the slot arguments
// are not used and the passes compile as they did before the slots (the launch picks this one where the geometry
// has no slots, so that the shapes without slots keep their code and registers).
template <typename img_t, typename disp_t, int kThreads = kFusedThreads, bool kSlots = false>
__global__ void __launch_bounds__(kThreads, kSplitFillBlocks * kFusedThreads / kThreads)
render_split_fill_kernel(const uint32_t* __restrict__ landed, img_t* out, disp_t* rdisp, img_t* simg, disp_t* sdisp,
                         int64_t B, int64_t C, int64_t H, int64_t W, int F, int64_t R, int64_t bands_per_image,
                         size_t masks_offset, size_t counts_offset, int64_t list_cap, int64_t slot_cap,
                         size_t map_offset, size_t slot_img_offset, size_t slot_disp_offset) {
  extern __shared__ __align__(16) uint8_t fused_smem[];
  uint32_t* const list = reinterpret_cast<uint32_t*>(fused_smem);
  uint32_t* const masks = reinterpret_cast<uint32_t*>(fused_smem + masks_offset);
  int* const counts = reinterpret_cast<int*>(fused_smem + counts_offset);
  uint16_t* const slot_map = reinterpret_cast<uint16_t*>(fused_smem + map_offset);
  img_t* const slot_img = reinterpret_cast<img_t*>(fused_smem + slot_img_offset);
  disp_t* const slot_disp = reinterpret_cast<disp_t*>(fused_smem + slot_disp_offset);
  const int64_t words = (W + 31) / 32;
  pdl_wait();  // the splat launch's outputs and landed masks (a no-op unless launched as a dependent launch)
  for (int64_t g = blockIdx.x; g < B * bands_per_image; g += gridDim.x) {
    const Band band(g, bands_per_image, R, H, F, F - 1);
    const FusedMasks D{masks, band.l1 - band.l0, words, W};
    if (threadIdx.x <= kFusedMaxFill) counts[threadIdx.x] = 0;
    // (32-bit indices, as in FusedMasks::grow)
    const uint32_t* const from = landed + (band.b * H + band.l0) * words;
    const int n = static_cast<int>(D.n_rows * words);
    for (int i = threadIdx.x; i < n; i += blockDim.x) D.row(0, 0)[i] = from[i];
    __syncthreads();
    D.grow(F);
    fused_passes<img_t, disp_t, false, true>(nullptr, nullptr, out, rdisp, simg, sdisp, band, D, nullptr, list,
                                             counts, C, H, W, F, list_cap, slot_map, slot_img, slot_disp,
                                             kSlots ? static_cast<int>(slot_cap) : 0);
  }
}

}  // namespace pseudostereo
