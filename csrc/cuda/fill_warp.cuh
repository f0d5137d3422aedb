// The warp fill of the split forward (PSEUDOSTEREO_CUDA_SPLIT_FILL=warp, launch.cuh): after the split splat has
// written every row's outputs (a landed pixel its winner's values, a hole its source pixel) and landed mask, a block
// of two warps does every fill pass of one tile.
//
// A tile is R = 32 - 2F own rows by Q = 64 - 2F own columns; with F more on each side it is a region of 32 rows by 64
// columns, so lane r holds region row r as one 64-bit mask (bit c: region column c). The lane loads its row's landed
// bits (three words of the landed masks, one round trip), and the levels grow by shifts and two shuffles a pass:
// D_k = (D_(k-1) grown by one pixel) & inside. Pass k lists the level-k pixels (D_k & ~D_(k-1)) at most F - k pixels
// from the own tile, row-major, through a warp scan of the rows' counts; both warps of the block compute the masks
// and the list alike, each in its own registers and list, and the block's 64 threads take the entries in turn (a
// barrier a pass): each neighbour's values are loaded first (all planes), then summed in neighbour order and divided
// as render_common.h's fill_mean does, so every value is the CPU kernel's bits. With C = 1 or 3, a pass whose level
// fits kWarpFillSlotCap slots also keeps its values in shared memory (a slot an entry, a map from a region pixel to
// its slot), and the next pass reads its neighbours there instead of from the L2. The levels of a region pixel k pixels
// from the region's edge are exact up to k, and so are the values of the pixels a pass lists: those the own tile
// needs, as in the tile variant's halo (fill_tiles.cuh).
//
// The values between passes live in `out` and `rdisp`: a tile writes each pixel it fills, own or halo, and reads
// only values it wrote itself in an earlier pass (or the splat launch's landed ones). A halo pixel is also filled,
// with the same bits, by the tile that owns it and by the other tiles whose halo holds it, so several warps may store
// one value to one place in this launch; those stores and the loads of filled values are relaxed (volatile, which is
// relaxed at system scope; atomic_ref on the host), and every load a tile makes of a pixel follows its own store of
// the same bits there (the __syncwarp between passes orders the lanes), so what it reads is that value. No shared
// memory is shared between warps, and no scratch outside the outputs is needed.
#pragma once

#include <ATen/OpMathType.h>

#include <cstdint>
#include <cstring>
#if !defined(__CUDACC__)
#include <atomic>  // the host emulation's relaxed accesses (tests/emulated_cuda)
#endif

#include "render_common.h"

namespace pseudostereo {

constexpr int kWarpFillThreads = 256;   // the warp backward's term launch: 8 warps a block, a tile a warp
constexpr int kWarpFillTileWarps = 2;   // the fill launch: a block of 2 warps a tile
constexpr int kWarpFillBlocksPerSm = 8;  // (its launch bounds: 128 registers a thread)
constexpr int kWarpFillSlotCap = 384;   // value slots a pass (kSlots), two sets of them
constexpr int kWarpFillMaxFill = 8;     // R = 32 - 2F >= 16 own rows, Q = 64 - 2F >= 48 own columns
constexpr int kWarpFillListCap = 2048;  // a region's pixels: a pass's list always fits
// a warp's shared memory: its list (16-bit entries, row << 6 | column) and its rows' D_(k-1) masks
constexpr size_t kWarpFillSmemPerWarp = kWarpFillListCap * sizeof(uint16_t) + 32 * sizeof(uint64_t);

// The tiles of a [B, ., H, W] batch for F passes (1 <= F <= kWarpFillMaxFill).
struct WarpFillTiles {
  int F, R, Q;
  int64_t tiles_y, tiles_x, tiles;
};
PS_HD WarpFillTiles warp_fill_tiles(int64_t B, int64_t H, int64_t W, int F) {
  const int R = 32 - 2 * F, Q = 64 - 2 * F;
  const int64_t ty = (H + R - 1) / R, tx = (W + Q - 1) / Q;
  return {F, R, Q, ty, tx, B * ty * tx};
}

PS_HD int warp_fill_popc(uint64_t v) {
#if defined(__CUDA_ARCH__)
  return __popcll(v);
#else
  return __builtin_popcountll(v);
#endif
}
PS_HD int warp_fill_lowest(uint64_t v) {  // v != 0
#if defined(__CUDA_ARCH__)
  return __ffsll(static_cast<long long>(v)) - 1;
#else
  return __builtin_ctzll(v);
#endif
}
// Bits lo .. hi - 1 (0 <= lo <= hi <= 64).
PS_HD uint64_t warp_fill_bits(int lo, int hi) {
  const uint64_t below_hi = hi >= 64 ? ~uint64_t{0} : ((uint64_t{1} << hi) - 1u);
  const uint64_t below_lo = lo >= 64 ? ~uint64_t{0} : ((uint64_t{1} << lo) - 1u);
  return below_hi & ~below_lo;
}
// Lane src's v (src in [0, 32)), for every lane of the full warp.
__device__ __forceinline__ uint64_t warp_fill_shfl(uint64_t v, int src) {
  const int lo_in = static_cast<int>(static_cast<uint32_t>(v)), hi_in = static_cast<int>(static_cast<uint32_t>(v >> 32));
  const uint32_t lo = static_cast<uint32_t>(__shfl_sync(0xffffffffu, lo_in, src));
  const uint32_t hi = static_cast<uint32_t>(__shfl_sync(0xffffffffu, hi_in, src));
  return (static_cast<uint64_t>(hi) << 32) | lo;
}

// The 8-neighbour mask (render_common.h's order) of region pixel (r, c) in the rows' masks m[r - 1 .. r + 1]
// (1 <= r <= 30, 1 <= c <= 62).
PS_HD uint32_t warp_neighbours(const uint64_t* m, int r, int c) {
  const uint64_t up = m[r - 1] >> (c - 1), mid = m[r] >> (c - 1), down = m[r + 1] >> (c - 1);
  return static_cast<uint32_t>((up & 7u) | ((mid & 1u) << 3) | (((mid >> 2) & 1u) << 4) | ((down & 7u) << 5));
}

// The warp's list of the bits of `todo` (each lane its region row's), row-major, at list[0 .. total), entries
// row << 6 | column, through a warp scan of the rows' counts; returns total (the same in every lane). Ends with
// __syncwarp, so the list (and whatever else the lanes stored before the call) is visible to every lane.
__device__ __forceinline__ int warp_list(uint64_t todo, uint16_t* list, int lane) {
  const int count = warp_fill_popc(todo);
  int incl = count;
  PS_UNROLL
  for (int o = 1; o < 32; o <<= 1) {
    const int v = __shfl_sync(0xffffffffu, incl, lane >= o ? lane - o : 0);
    if (lane >= o) incl += v;
  }
  const int total = __shfl_sync(0xffffffffu, incl, 31);
  int at = incl - count;
  for (uint64_t m = todo; m != 0u; m &= m - 1u) list[at++] = static_cast<uint16_t>((lane << 6) | warp_fill_lowest(m));
  __syncwarp();
  return total;
}

// The relaxed loads and stores of the values a pass fills (see the top of the file), by their bits.
template <int N>
struct WarpFillBits;
template <>
struct WarpFillBits<2> {
  using type = uint16_t;
};
template <>
struct WarpFillBits<4> {
  using type = uint32_t;
};
template <>
struct WarpFillBits<8> {
  using type = uint64_t;
};
#if defined(__CUDACC__)
template <typename T>
__device__ __forceinline__ T warp_fill_load(const T* p) {
  using U = typename WarpFillBits<sizeof(T)>::type;
  const U u = *reinterpret_cast<const volatile U*>(p);
  T v;
  std::memcpy(&v, &u, sizeof(T));
  return v;
}
template <typename T>
__device__ __forceinline__ void warp_fill_store(T* p, T v) {
  using U = typename WarpFillBits<sizeof(T)>::type;
  U u;
  std::memcpy(&u, &v, sizeof(T));
  *reinterpret_cast<volatile U*>(p) = u;
}
#else
template <typename T>
inline T warp_fill_load(const T* p) {
  using U = typename WarpFillBits<sizeof(T)>::type;
  const U u = std::atomic_ref<U>(*const_cast<U*>(reinterpret_cast<const U*>(p))).load(std::memory_order_relaxed);
  T v;
  std::memcpy(&v, &u, sizeof(T));
  return v;
}
template <typename T>
inline void warp_fill_store(T* p, T v) {
  using U = typename WarpFillBits<sizeof(T)>::type;
  U u;
  std::memcpy(&u, &v, sizeof(T));
  std::atomic_ref<U>(*reinterpret_cast<U*>(p)).store(u, std::memory_order_relaxed);
}
#endif

// The loads of a round of a pixel's planes, all issued before any sum (a pixel's chain waits for memory once a
// round): for each neighbour i in m (render_common.h's order), image plane q's value next to at[q] (the pixel's place
// in its plane, W the row stride) into v[q][i] and, with kDisp, the disparity plane's next to dat into dv[i]; with
// kFromSlots instead from the previous pass's slots (slot nb[i] of neighbour i; image plane q0 + q at
// from_img[(q0 + q) cap ..], the disparity at from_disp). A neighbour not in m reads 0. The warp fill's values and
// the warp backward's terms (fill_warp_backward.cuh) alike.
template <int NB, bool kDisp, bool kFromSlots, typename T, typename D, typename TP, typename DP>
__device__ __forceinline__ void warp_round_loads(T (&v)[NB > 0 ? NB : 1][8], D (&dv)[8],
                                                 TP const (&at)[NB > 0 ? NB : 1], DP dat, int64_t W, uint32_t m,
                                                 const int (&nb)[8], const T* from_img, const D* from_disp, int cap,
                                                 int q0) {
  PS_UNROLL
  for (int i = 0; i < 8; ++i) {
    const bool on = ((m >> i) & 1u) != 0u;
    const int64_t o = nb_dy(i) * W + nb_dx(i);
    PS_UNROLL
    for (int q = 0; q < NB; ++q) {
      if (kFromSlots)
        v[q][i] = on ? from_img[(q0 + q) * cap + nb[i]] : T(0);
      else
        v[q][i] = on ? warp_fill_load(at[q] + o) : T(0);
    }
    if (kDisp) {
      if (kFromSlots)
        dv[i] = on ? from_disp[nb[i]] : D(0);
      else
        dv[i] = on ? warp_fill_load(dat + o) : D(0);
    }
  }
}

// One round of a pixel's planes: NB image planes at img[0 .. NB) (each the pixel's place in its plane) and, with
// kDisp, the disparity at *dsp; the neighbours in m (render_common.h's order), W the row stride. kFromSlots: the
// neighbours' values from the value slots of the previous pass (slot nb[i] of neighbour i; image plane q at
// from_img[q * cap ..], the disparity at from_disp), else from the outputs. Every load first (warp_round_loads),
// then each plane is summed in neighbour order and divided by n in its opmath type, as fill_mean does; the value
// goes to the outputs and, with to_slot >= 0, to slot to_slot of this pass (to_img, to_disp). q0: the round's first
// image plane (its slots' plane).
template <int NB, bool kDisp, bool kFromSlots, typename img_t, typename disp_t>
__device__ __forceinline__ void warp_fill_round(img_t* const (&img)[NB > 0 ? NB : 1], disp_t* dsp, int64_t W,
                                                uint32_t m, int n, const int (&nb)[8], const img_t* from_img,
                                                const disp_t* from_disp, img_t* to_img, disp_t* to_disp, int cap,
                                                int to_slot, int q0) {
  using img_acc = at::opmath_type<img_t>;
  using disp_acc = at::opmath_type<disp_t>;
  img_t v[NB > 0 ? NB : 1][8];
  disp_t dv[8];
  warp_round_loads<NB, kDisp, kFromSlots>(v, dv, img, dsp, W, m, nb, from_img, from_disp, cap, q0);
  PS_UNROLL
  for (int q = 0; q < NB; ++q) {
    img_acc s = img_acc(0);
    PS_UNROLL
    for (int i = 0; i < 8; ++i)
      if ((m >> i) & 1u) s += static_cast<img_acc>(v[q][i]);
    const img_t value = static_cast<img_t>(s / static_cast<img_acc>(n));
    warp_fill_store(img[q], value);
    if (to_slot >= 0) to_img[(q0 + q) * cap + to_slot] = value;
  }
  if (kDisp) {
    disp_acc s = disp_acc(0);
    PS_UNROLL
    for (int i = 0; i < 8; ++i)
      if ((m >> i) & 1u) s += static_cast<disp_acc>(dv[i]);
    const disp_t value = static_cast<disp_t>(s / static_cast<disp_acc>(n));
    warp_fill_store(dsp, value);
    if (to_slot >= 0) to_disp[to_slot] = value;
  }
}

// The shared memory of a block of the fill launch (kWarpFillTileWarps warps, one tile): each warp's list and rows'
// D_(k-1) masks, then, with value slots, a map from a region pixel to its slot (2 bytes a pixel) and two sets of
// kWarpFillSlotCap slots (the previous pass's and this pass's), C image values and the disparity each.
struct WarpFillSmem {
  size_t map, slot_img, slot_disp, bytes;
};
PS_HD WarpFillSmem warp_fill_smem_layout(int64_t C, size_t img_bytes, size_t disp_bytes, bool slots) {
  const size_t lists = kWarpFillTileWarps * kWarpFillSmemPerWarp;
  if (!slots) return {lists, lists, lists, lists};
  const size_t map = lists, slot_img = map + 32 * 64 * sizeof(uint16_t);
  const size_t slot_disp = slot_img + ((2 * kWarpFillSlotCap * C * img_bytes + 15) / 16) * 16;
  return {map, slot_img, slot_disp, slot_disp + ((2 * kWarpFillSlotCap * disp_bytes + 15) / 16) * 16};
}

// The fill launch: a block of kWarpFillTileWarps warps a tile (blockIdx.x, then a grid stride), landed as the split
// splat wrote it ([B, H, ceil(W / 32)] words), 1 <= F <= kWarpFillMaxFill. Every warp of the block computes the
// tile's masks and levels and lists each pass's pixels itself (the same bits, in registers and its own list), and
// the block's threads take the entries in turn; a barrier ends each pass. kSlots (C == 1 or 3): pass k < F whose
// level fits kWarpFillSlotCap slots also keeps its values in shared memory, and pass k + 1 reads them there instead
// of from the outputs (the same bits). Dynamic shared memory: warp_fill_smem_layout's bytes.
template <typename img_t, typename disp_t, bool kSlots>
__global__ void __launch_bounds__(32 * kWarpFillTileWarps, kWarpFillBlocksPerSm)
render_warp_fill_kernel(const uint32_t* __restrict__ landed, img_t* out, disp_t* rdisp, int64_t B, int64_t C,
                        int64_t H, int64_t W, int F) {
  extern __shared__ __align__(16) uint8_t warp_fill_smem[];
  const int warp = static_cast<int>(threadIdx.x / 32), lane = static_cast<int>(threadIdx.x & 31);
  const int tid = static_cast<int>(threadIdx.x), threads = static_cast<int>(blockDim.x);
  uint16_t* const list = reinterpret_cast<uint16_t*>(warp_fill_smem + warp * kWarpFillSmemPerWarp);
  uint64_t* const prev_rows = reinterpret_cast<uint64_t*>(list + kWarpFillListCap);
  const WarpFillSmem S = warp_fill_smem_layout(C, sizeof(img_t), sizeof(disp_t), kSlots);
  uint16_t* const slot_map = reinterpret_cast<uint16_t*>(warp_fill_smem + S.map);
  img_t* const slot_img = reinterpret_cast<img_t*>(warp_fill_smem + S.slot_img);
  disp_t* const slot_disp = reinterpret_cast<disp_t*>(warp_fill_smem + S.slot_disp);
  const int cap = kWarpFillSlotCap;
  const WarpFillTiles T = warp_fill_tiles(B, H, W, F);
  const int64_t HW = H * W, words = (W + 31) / 32, per_image = T.tiles_y * T.tiles_x;
  pdl_wait();  // the splat launch's outputs and landed masks (a no-op unless launched as a dependent launch)
  for (int64_t t = blockIdx.x; t < T.tiles; t += gridDim.x) {
    const int64_t b = t / per_image, in_image = t - b * per_image;
    const int64_t ty = in_image / T.tiles_x, tx = in_image - ty * T.tiles_x;
    const int64_t ys = ty * T.R - F, xs = tx * T.Q - F;  // the region's first row and column
    const int64_t y = ys + lane;                         // this lane's row
    // the region's pixels inside the image, and the landed ones, of this lane's row
    uint64_t inside = 0u, prev = 0u;
    if (y >= 0 && y < H) {
      const int lo = xs < 0 ? static_cast<int>(-xs) : 0;
      const int hi = W - xs < 64 ? static_cast<int>(W - xs) : 64;
      inside = warp_fill_bits(lo, hi);
      // bits [xs, xs + 64) of the row: from its words w0 .. w0 + 2 (xs >= -F, so w0 >= -1)
      const int64_t w0 = xs < 0 ? -1 : xs / 32;
      const int s = static_cast<int>(xs - 32 * w0);
      const uint32_t* const row = landed + (b * H + y) * words;
      uint32_t wd[3];
      PS_UNROLL
      for (int i = 0; i < 3; ++i) wd[i] = w0 + i >= 0 && w0 + i < words ? row[w0 + i] : 0u;
      const uint64_t low = (static_cast<uint64_t>(wd[1]) << 32) | wd[0];
      prev = (s == 0 ? low : (low >> s) | (static_cast<uint64_t>(wd[2]) << (64 - s))) & inside;
    }
    // a tile without a hole of its own has nothing to fill (every warp of the block decides alike)
    const uint64_t own_holes =
        lane >= F && lane < 32 - F ? inside & ~prev & warp_fill_bits(F, 64 - F) : uint64_t{0};
    if (__ballot_sync(0xffffffffu, own_holes != 0u) == 0u) continue;
    bool from_slots = false;  // this pass reads the previous pass's values from the slots
    for (int k = 1; k <= F; ++k) {
      // D_k from D_(k-1) (prev): grown by one pixel along the row, then by the rows above and below
      const uint64_t g = prev | (prev << 1) | (prev >> 1);
      const uint64_t above = warp_fill_shfl(g, lane > 0 ? lane - 1 : 0);
      const uint64_t below = warp_fill_shfl(g, lane < 31 ? lane + 1 : 31);
      const uint64_t cur = (g | (lane > 0 ? above : 0u) | (lane < 31 ? below : 0u)) & inside;
      // level k's pixels at most F - k pixels from the own tile: region rows and columns k .. end - k
      const uint64_t todo = lane >= k && lane < 32 - k ? cur & ~prev & warp_fill_bits(k, 64 - k) : uint64_t{0};
      prev_rows[lane] = prev;
      const int total = warp_list(todo, list, lane);  // (its __syncwarp also orders the rows' D_(k-1))
      if (total == 0) break;  // no level-k pixel here: none of a later level either
      // this pass's slots: set k % 2, where the level fits them (the next pass then reads them)
      const bool to_slots = kSlots && k < F && total <= cap;
      const int from_set = (k + 1) % 2, to_set = k % 2;
      for (int j = tid; j < total; j += threads) {
        const int e = list[j], r = e >> 6, c = e & 63;  // 1 <= r <= 30, 1 <= c <= 62
        const uint32_t m = warp_neighbours(prev_rows, r, c);
        const int n = popcount8(m);
        int nb[8] = {0, 0, 0, 0, 0, 0, 0, 0};  // the neighbours' slots (kSlots, from_slots)
        if (kSlots && from_slots) {
          PS_UNROLL
          for (int i = 0; i < 8; ++i)
            if ((m >> i) & 1u) nb[i] = slot_map[(r + nb_dy(i)) * 64 + c + nb_dx(i)];
        }
        const int to_slot = to_slots ? j : -1;
        if (to_slots) slot_map[r * 64 + c] = static_cast<uint16_t>(j);
        const int64_t at_px = (ys + r) * W + (xs + c);  // the pixel's place in a plane
        disp_t* const dsp = rdisp + b * HW + at_px;
        const img_t* const fi = slot_img + from_set * cap * C;
        const disp_t* const fd = slot_disp + from_set * cap;
        img_t* const ti = slot_img + to_set * cap * C;
        disp_t* const td = slot_disp + to_set * cap;
        auto planes = [&](auto np) {
          constexpr int NP = decltype(np)::value;
          if constexpr (NP > 0) {
            img_t* img[NP];
            PS_UNROLL
            for (int q = 0; q < NP; ++q) img[q] = out + (b * C + q) * HW + at_px;
            if (kSlots && from_slots)
              warp_fill_round<NP, true, true>(img, dsp, W, m, n, nb, fi, fd, ti, td, cap, to_slot, 0);
            else
              warp_fill_round<NP, true, false>(img, dsp, W, m, n, nb, fi, fd, ti, td, cap, to_slot, 0);
          } else if (C == 0) {  // the disparity alone
            img_t* none[1] = {nullptr};
            warp_fill_round<0, true, false>(none, dsp, W, m, n, nb, fi, fd, ti, td, cap, -1, 0);
          } else {  // rounds of NB planes, the disparity with the first, the last planes one at a time
            constexpr int NB = 4;
            int64_t c0 = 0;
            for (; c0 + NB <= C; c0 += NB) {
              img_t* img[NB];
              PS_UNROLL
              for (int q = 0; q < NB; ++q) img[q] = out + (b * C + c0 + q) * HW + at_px;
              if (c0 == 0)
                warp_fill_round<NB, true, false>(img, dsp, W, m, n, nb, fi, fd, ti, td, cap, -1, 0);
              else
                warp_fill_round<NB, false, false>(img, dsp, W, m, n, nb, fi, fd, ti, td, cap, -1, 0);
            }
            for (; c0 < C; ++c0) {
              img_t* one[1] = {out + (b * C + c0) * HW + at_px};
              if (c0 == 0)
                warp_fill_round<1, true, false>(one, dsp, W, m, n, nb, fi, fd, ti, td, cap, -1, 0);
              else
                warp_fill_round<1, false, false>(one, dsp, W, m, n, nb, fi, fd, ti, td, cap, -1, 0);
            }
          }
        };
        if (C == 3)
          planes(std::integral_constant<int, 3>{});
        else if (C == 1)
          planes(std::integral_constant<int, 1>{});
        else  // (any C, from and to the outputs alone: the launch gives kSlots only to C == 1 and 3)
          planes(std::integral_constant<int, 0>{});
      }
      // this pass's values (outputs, slots, map) before the next pass reads them; the lists before they are
      // rewritten
      __syncthreads();
      from_slots = to_slots;
      prev = cur;
    }
  }
}

}  // namespace pseudostereo
