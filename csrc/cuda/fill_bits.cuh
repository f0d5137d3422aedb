// Hole filling on bit masks (PSEUDOSTEREO_CUDA_FILL=bits, launch.cuh): one launch for all fill passes forward,
// one for all transposed passes backward, and work only where there are fillable holes.
//
// Why: in a rendered batch about a tenth of the pixels are holes and under 1 % per level are filled by one pass
// (8x3x256x512, the benchmark's scenes: 10.8 % holes, 0.7 % per level, 8 % left unfilled), while the other
// variants visit every pixel once per pass (pixel, group) or every pixel of a dense tile (tile). Here a block
// takes a tile of kBitsTH x kBitsTW pixels and
//   1. reads the hole mask of the tile and a halo into bit masks, one 32-bit word per 32 columns
//      (kBitsRegionW columns: one word of halo on each side, so the column halo is 32 >= 2F + 1);
//   2. grows the landed pixels by one pixel per pass with word operations: D_k = the pixels within chessboard
//      distance k of a landed pixel, so the fill level of a pixel is the first k whose mask holds it
//      (S_k = D_k \ D_(k-1)), exactly render_common.h's fill_level;
//   3. gives each fillable pixel of the region (D_F \ D_0) a slot in shared memory, numbered by a prefix sum of
//      the masks' population counts, so the values of the few filled pixels fit however many planes there are;
//   4. runs the passes over the pixels of level k only, reading the splat's values of landed neighbours from
//      global memory and the values of filled ones from their slots.
// The halo is F rows forward and 2F + 1 backward (fill_tiles.cuh explains the depths). Blocks whose tile has no
// hole (forward) or no hole within one pixel (backward) leave after the masks. Arithmetic, operand order and
// rounding are those of render_common.h, so the results are bitwise those of the CPU kernel and of the other
// CUDA variants (tests/test_render.py, tests/test_cuda_tiles_emulated.py). Timings: docs/benchmarks.md ("The
// bits variant"): slower than the pixel kernels, with and without the grouped loads below. Nsight Compute puts
// the time in instructions and barrier waits (the passes scan every region pixel for the few of their level;
// 128 registers and 49 KB of shared memory allow 2 blocks per SM), not in memory.
#pragma once

#include <ATen/OpMathType.h>

#include <algorithm>
#include <cstdint>

#include "cuda/fill_tiles.cuh"  // chunk_at, and kHasExtra / kFallback (the flags the row gather reads)
#include "render_common.h"

namespace pseudostereo {

constexpr int kBitsTH = 16;          // tile rows
constexpr int kBitsTW = 64;          // tile columns (two words)
constexpr int kBitsRegionW = 128;    // region columns: the tile and one word on each side
constexpr int kBitsRowWords = 4;     // words per region row
constexpr int kBitsThreads = 256;
constexpr int kBitsMaxFill = 8;      // larger fill_iters use the per-pass kernels
constexpr int kBitsMaxRows = 64;     // region rows the prefix sum handles: kBitsTH + 2 * (2 * kBitsMaxFill + 1)
static_assert(kBitsTH + 2 * (2 * kBitsMaxFill + 1) <= kBitsMaxRows, "region too tall for the row scan");
static_assert(2 * kBitsMaxFill + 1 <= 32, "the column halo is one word");
static_assert(kBitsMaxRows <= kBitsThreads, "one thread per region row in the scan");

PS_HD int bits_region_rows(int halo) { return kBitsTH + 2 * halo; }

// Shared memory before the value slots: F + 1 masks D_0..D_F, the slot prefix per word, the row scan.
PS_HD int64_t bits_fixed_bytes(int F, int halo) {
  const int64_t nw = int64_t(bits_region_rows(halo)) * kBitsRowWords;
  return ((int64_t(F + 1) * nw + nw + kBitsMaxRows) * 4 + 15) / 16 * 16;
}

// The tile at index `tile` (batch-major, then tile rows, then tile columns) with a halo of `halo` rows.
struct BitsRegion {
  int64_t b, gy0, gx0;  // batch and image coordinates of the region's top-left pixel
  int halo, RH, NW;     // halo rows, region rows, region words

  __device__ BitsRegion(int64_t tile, int64_t tiles_y, int64_t tiles_x, int halo_) : halo(halo_) {
    b = tile / (tiles_y * tiles_x);
    const int64_t rem = tile - b * tiles_y * tiles_x;
    const int64_t ty = rem / tiles_x, tx = rem - ty * tiles_x;
    gy0 = ty * kBitsTH - halo;
    gx0 = tx * kBitsTW - 32;
    RH = bits_region_rows(halo);
    NW = RH * kBitsRowWords;
  }
  __device__ int64_t offset(int r, int c, int64_t W) const { return (gy0 + r) * W + (gx0 + c); }
};

// In-image bits of word j of region row r.
__device__ __forceinline__ uint32_t image_word(const BitsRegion& R, int r, int j, int64_t H, int64_t W) {
  const int64_t gy = R.gy0 + r, gx = R.gx0 + 32 * j;
  if (gy < 0 || gy >= H) return 0u;
  const int64_t lo = gx < 0 ? -gx : 0, hi = W - gx;  // bits [lo, hi) are inside
  if (lo >= 32 || hi <= 0) return 0u;
  uint32_t m = 0xffffffffu;
  if (lo > 0) m &= 0xffffffffu << lo;
  if (hi < 32) m &= (1u << hi) - 1u;
  return m;
}

// Landed bits of word j of region row r (bit i: column gx0 + 32 j + i is in the image and not a hole).
__device__ __forceinline__ uint32_t landed_word(const BitsRegion& R, int r, int j, const bool* hole_plane, int64_t H,
                                                int64_t W) {
  const uint32_t inside = image_word(R, r, j, H, W);
  if (inside == 0u) return 0u;
  const bool* p = hole_plane + R.offset(r, 32 * j, W);
  uint32_t m = 0;
  if (inside == 0xffffffffu && (reinterpret_cast<uintptr_t>(p) & 15u) == 0) {
    const uint4 a = *reinterpret_cast<const uint4*>(p);
    const uint4 c = *reinterpret_cast<const uint4*>(p + 16);
    const uint32_t words[8] = {a.x, a.y, a.z, a.w, c.x, c.y, c.z, c.w};
    PS_UNROLL
    for (int i = 0; i < 32; ++i)
      if (((words[i / 4] >> (8 * (i % 4))) & 0xffu) == 0u) m |= 1u << i;
  } else {
    for (int i = 0; i < 32; ++i)
      if (((inside >> i) & 1u) && !p[i]) m |= 1u << i;
  }
  return m;
}

__device__ __forceinline__ uint32_t bit_at(const uint32_t* M, int RH, int r, int c) {
  if (r < 0 || r >= RH || c < 0 || c >= kBitsRegionW) return 0u;
  return (M[r * kBitsRowWords + (c >> 5)] >> (c & 31)) & 1u;
}

// Bit n: neighbour n (render_common.h order) of region pixel (r, c) is in `hi` and not in `lo` (lo may be null).
__device__ __forceinline__ uint32_t bits_neighbours(const uint32_t* hi, const uint32_t* lo, int RH, int r, int c) {
  uint32_t m = 0;
  PS_UNROLL
  for (int n = 0; n < 8; ++n) {
    const int rr = r + nb_dy(n), cc = c + nb_dx(n);
    if (bit_at(hi, RH, rr, cc) && !(lo != nullptr && bit_at(lo, RH, rr, cc))) m |= 1u << n;
  }
  return m;
}

// Slot of fillable region pixel (r, c): its rank among the fillable pixels D_F \ D_0, row-major.
__device__ __forceinline__ int bits_slot(const uint32_t* DF, const uint32_t* D0, const uint32_t* P, int r, int c) {
  const int w = r * kBitsRowWords + (c >> 5);
  const uint32_t below = (1u << (c & 31)) - 1u;
  return static_cast<int>(P[w]) + __popc(DF[w] & ~D0[w] & below);
}

// The block's shared memory for a region: masks D_0..D_F, slot prefix P, row scan, then the value slots.
struct BitsSmem {
  uint32_t* D;
  uint32_t* P;
  int* rowsum;
  unsigned char* vals;
  __device__ BitsSmem(unsigned char* smem, const BitsRegion& R, int F)
      : D(reinterpret_cast<uint32_t*>(smem)),
        P(D + (F + 1) * R.NW),
        rowsum(reinterpret_cast<int*>(P + R.NW)),
        vals(smem + bits_fixed_bytes(F, R.halo)) {}
};

// Steps 1-3 for one region: D_0 (landed) from the hole mask; `test` words decide whether the block works on the
// tile (the result, the same for all threads); then D_1..D_F and the slot prefix. Returns the number of slots,
// or -1 when the tile has nothing to do.
template <typename Test>
__device__ __forceinline__ int bits_prepare(const BitsRegion& R, const bool* hole_plane, int64_t H, int64_t W, int F,
                                            const BitsSmem& S, Test test) {
  uint32_t* D = S.D;
  uint32_t* P = S.P;
  int* rowsum = S.rowsum;
  int any = 0;
  for (int w = threadIdx.x; w < R.NW; w += kBitsThreads) {
    const int r = w / kBitsRowWords, j = w % kBitsRowWords;
    const uint32_t l = landed_word(R, r, j, hole_plane, H, W);
    D[w] = l;
    if (test(r, j, ~l & image_word(R, r, j, H, W))) any = 1;
  }
  if (__syncthreads_or(any) == 0) return -1;
  for (int k = 1; k <= F; ++k) {  // D_k = (D_(k-1) grown by one pixel) inside the image
    const uint32_t* src = D + (k - 1) * R.NW;
    uint32_t* dst = D + k * R.NW;
    for (int w = threadIdx.x; w < R.NW; w += kBitsThreads) {
      const int r = w / kBitsRowWords, j = w % kBitsRowWords;
      uint32_t v = 0;
      for (int rr = r - 1; rr <= r + 1; ++rr) {
        if (rr < 0 || rr >= R.RH) continue;
        const uint32_t* row = src + rr * kBitsRowWords;
        const uint32_t x = row[j];
        v |= x | (x << 1) | (x >> 1);
        if (j > 0) v |= row[j - 1] >> 31;
        if (j < kBitsRowWords - 1) v |= row[j + 1] << 31;
      }
      dst[w] = v & image_word(R, r, j, H, W);
    }
    __syncthreads();
  }
  // slots: a row-major prefix sum of popcount(D_F \ D_0), one thread per row, then an inclusive scan of the rows
  const uint32_t* DF = D + F * R.NW;
  int own = 0;
  if (threadIdx.x < R.RH) {
    const int w0 = threadIdx.x * kBitsRowWords;
    for (int j = 0; j < kBitsRowWords; ++j) own += __popc(DF[w0 + j] & ~D[w0 + j]);
    rowsum[threadIdx.x] = own;
  }
  __syncthreads();
  for (int off = 1; off < kBitsMaxRows; off <<= 1) {
    const int add = (threadIdx.x < R.RH && threadIdx.x >= off) ? rowsum[threadIdx.x - off] : 0;
    __syncthreads();
    if (threadIdx.x < R.RH) rowsum[threadIdx.x] += add;
    __syncthreads();
  }
  if (threadIdx.x < R.RH) {
    int base = rowsum[threadIdx.x] - own;
    for (int j = 0; j < kBitsRowWords; ++j) {
      const int w = threadIdx.x * kBitsRowWords + j;
      P[w] = static_cast<uint32_t>(base);
      base += __popc(DF[w] & ~D[w]);
    }
  }
  __syncthreads();
  return rowsum[R.RH - 1];
}

// Planes handled at once: all when their slots fit, else as many as fit (the host sizes values_bytes so that one
// plane of a fully fillable region always fits).
__device__ __forceinline__ int bits_planes(int64_t C, int count, int values_bytes, int slot) {
  if (count == 0) return static_cast<int>(C + 1);
  const int64_t fit = values_bytes / (int64_t(count) * slot);
  return static_cast<int>(fit < 1 ? 1 : (fit < C + 1 ? fit : C + 1));
}

template <typename T>
__device__ __forceinline__ at::opmath_type<T>* bits_values(unsigned char* vals, int j, int count, int slot) {
  return reinterpret_cast<at::opmath_type<T>*>(vals + static_cast<size_t>(j) * count * slot);
}

// Global loads are issued in groups before any of them is used, kBitsGroup planes at a time, so that a thread
// does not wait for memory once per load. Measured: this took the forward at 8x3x256x512 from 212 us (H100,
// loads used one by one) to 184 us (H200); load waits were not what set the time (docs/benchmarks.md).
constexpr int kBitsGroup = 4;

// Planes in the group of kBitsGroup that starts at plane j of the chunk's n_img image planes.
PS_HD int bits_group(int n_img, int j) { return n_img - j < kBitsGroup ? n_img - j : kBitsGroup; }

// ---- forward ----

// Pass k >= 2 at region pixel (r, c): the mean of its neighbours in m (level k - 1, so all filled: a pixel with a
// landed neighbour has level 1), from their slots, as fill_mean computes it.
template <typename T>
__device__ __forceinline__ at::opmath_type<T> bits_mean(const at::opmath_type<T>* v, const uint32_t* D0,
                                                        const uint32_t* DF, const uint32_t* P, int r, int c,
                                                        uint32_t m) {
  using acc_t = at::opmath_type<T>;
  const acc_t n = static_cast<acc_t>(__popc(m));
  acc_t s = acc_t(0);
  PS_UNROLL
  for (int q = 0; q < 8; ++q)
    if ((m >> q) & 1u) s += v[bits_slot(DF, D0, P, r + nb_dy(q), c + nb_dx(q))];
  return static_cast<acc_t>(static_cast<T>(s / n));  // stored in T between passes, as in fill_mean
}

// Pass 1 at region pixel (r, c): all neighbours in m are landed, so their values come from the splat's output;
// the loads of up to kBitsGroup planes (plane u at plane0 + u * HW, its slots at slots + u * stride) are all
// issued first.
template <typename T>
__device__ __forceinline__ void bits_mean_landed(const T* plane0, int64_t HW, int n, at::opmath_type<T>* slots,
                                                 int64_t stride, const BitsRegion& R, int64_t W, int r, int c,
                                                 uint32_t m, int s) {
  using acc_t = at::opmath_type<T>;
  T v[kBitsGroup][8];
  PS_UNROLL
  for (int u = 0; u < kBitsGroup; ++u) {
    PS_UNROLL
    for (int q = 0; q < 8; ++q)
      if (u < n && ((m >> q) & 1u)) v[u][q] = plane0[u * HW + R.offset(r + nb_dy(q), c + nb_dx(q), W)];
  }
  const acc_t cnt = static_cast<acc_t>(__popc(m));
  PS_UNROLL
  for (int u = 0; u < kBitsGroup; ++u) {
    if (u >= n) break;
    acc_t sum = acc_t(0);  // fill_mean's order
    PS_UNROLL
    for (int q = 0; q < 8; ++q)
      if ((m >> q) & 1u) sum += static_cast<acc_t>(v[u][q]);
    slots[u * stride + s] = static_cast<acc_t>(static_cast<T>(sum / cnt));
  }
}

// Write-back of up to kBitsGroup planes (plane u at dst0 / src0 + u * HW, slots + u * stride) at the thread's
// tile pixels: kind 1 takes the slot value, kind 2 (unfilled) the source pixel; loads first, then the stores.
constexpr int kBitsOwn = kBitsTH * kBitsTW / kBitsThreads;  // tile pixels per thread
static_assert(kBitsTH * kBitsTW % kBitsThreads == 0, "tile pixels split evenly over the threads");

template <typename T>
__device__ __forceinline__ void bits_write_back(T* dst0, const T* src0, int64_t HW, int n,
                                                const at::opmath_type<T>* slots, int64_t stride, const uint8_t* kind,
                                                const int64_t* g, const int* sl) {
  T v[kBitsOwn][kBitsGroup];
  PS_UNROLL
  for (int o = 0; o < kBitsOwn; ++o) {
    PS_UNROLL
    for (int u = 0; u < kBitsGroup; ++u) {
      if (u >= n || kind[o] == 0) continue;
      v[o][u] = kind[o] == 1 ? static_cast<T>(slots[u * stride + sl[o]]) : src0[u * HW + g[o]];
    }
  }
  PS_UNROLL
  for (int o = 0; o < kBitsOwn; ++o) {
    PS_UNROLL
    for (int u = 0; u < kBitsGroup; ++u)
      if (u < n && kind[o] != 0) dst0[u * HW + g[o]] = v[o][u];
  }
}

// Forward: out and rdisp hold the splat (holes not written); every hole of the tile is written here, with its
// filled value or, where still unfilled, the source pixel.
template <typename img_t, typename disp_t>
__global__ void __launch_bounds__(kBitsThreads)
    fill_bits_kernel(const img_t* __restrict__ image, const disp_t* __restrict__ disp, img_t* out, disp_t* rdisp,
                     const bool* __restrict__ hole, int64_t B, int64_t C, int64_t H, int64_t W, int F,
                     int values_bytes, int slot) {
  using ia = at::opmath_type<img_t>;
  using da = at::opmath_type<disp_t>;
  extern __shared__ __align__(16) unsigned char bits_smem[];
  const int64_t tiles_y = (H + kBitsTH - 1) / kBitsTH, tiles_x = (W + kBitsTW - 1) / kBitsTW;
  const int64_t tiles = B * tiles_y * tiles_x, HW = H * W;
  for (int64_t tile = blockIdx.x; tile < tiles; tile += gridDim.x) {
    const BitsRegion R(tile, tiles_y, tiles_x, F);
    const BitsSmem S(bits_smem, R, F);
    const uint32_t* D = S.D;
    const uint32_t* P = S.P;
    unsigned char* vals = S.vals;
    const int halo = R.halo;
    // works when the tile (rows [halo, halo + TH), words 1 and 2) has a hole
    const int count = bits_prepare(R, hole + R.b * HW, H, W, F, S, [halo](int r, int j, uint32_t holes) {
      return r >= halo && r < halo + kBitsTH && (j == 1 || j == 2) && holes != 0u;
    });
    if (count < 0) continue;
    const uint32_t* D0 = D;
    const uint32_t* DF = D + F * R.NW;
    const int ppc = bits_planes(C, count, values_bytes, slot);
    const int64_t istride = int64_t(count) * slot / int64_t(sizeof(ia));  // between image planes' slots
    for (int64_t j0 = 0; j0 < C + 1; j0 += ppc) {
      const Chunk K = chunk_at(C, j0, ppc);  // fill_tiles.cuh
      const int np = K.np;
      for (int k = 1; k <= F; ++k) {  // pass k writes the slots of level k and reads those of level k - 1
        const uint32_t* Dk = D + k * R.NW;
        const uint32_t* Dp = D + (k - 1) * R.NW;
        for (int idx = threadIdx.x; idx < R.RH * kBitsRegionW; idx += kBitsThreads) {
          const int r = idx / kBitsRegionW, c = idx % kBitsRegionW, w = idx / 32;
          if (!(((Dk[w] & ~Dp[w]) >> (c & 31)) & 1u)) continue;
          const uint32_t m = bits_neighbours(Dp, nullptr, R.RH, r, c);
          const int s = bits_slot(DF, D0, P, r, c);
          if (k == 1) {  // every neighbour is landed (a pixel next to a landed one has level 1)
            for (int j = 0; j < K.n_img; j += kBitsGroup) {
              const int n = bits_group(K.n_img, j);
              ia* sp = bits_values<img_t>(vals, j, count, slot);
              bits_mean_landed<img_t>(out + (R.b * C + j0 + j) * HW, HW, n, sp, istride, R, W, r, c, m, s);
            }
            if (K.n_img < np) {
              da* sp = bits_values<disp_t>(vals, K.n_img, count, slot);
              bits_mean_landed<disp_t>(rdisp + R.b * HW, HW, 1, sp, 0, R, W, r, c, m, s);
            }
            continue;
          }
          for (int j = 0; j < np; ++j) {  // no landed neighbour: shared memory only
            if (j < K.n_img) {
              auto* v = bits_values<img_t>(vals, j, count, slot);
              v[s] = bits_mean<img_t>(v, D0, DF, P, r, c, m);
            } else {
              auto* v = bits_values<disp_t>(vals, j, count, slot);
              v[s] = bits_mean<disp_t>(v, D0, DF, P, r, c, m);
            }
          }
        }
        __syncthreads();
      }
      // the tile's holes: kind 1 filled (slot sl), 2 unfilled (the source pixel), 0 nothing to write
      uint8_t kind[kBitsOwn];
      int64_t g[kBitsOwn];
      int sl[kBitsOwn];
      PS_UNROLL
      for (int o = 0; o < kBitsOwn; ++o) {
        const int t = threadIdx.x + o * kBitsThreads;
        const int r = halo + t / kBitsTW, c = 32 + t % kBitsTW, w = r * kBitsRowWords + c / 32;
        const uint32_t bit = 1u << (c & 31);
        kind[o] = 0;
        g[o] = 0;
        sl[o] = 0;
        if (!(image_word(R, r, c / 32, H, W) & bit) || (D0[w] & bit)) continue;  // outside, or landed
        g[o] = R.offset(r, c, W);
        if (DF[w] & bit) {
          kind[o] = 1;
          sl[o] = bits_slot(DF, D0, P, r, c);
        } else {
          kind[o] = 2;
        }
      }
      for (int j = 0; j < K.n_img; j += kBitsGroup) {
        const int n = bits_group(K.n_img, j);
        ia* sp = bits_values<img_t>(vals, j, count, slot);
        const int64_t off = (R.b * C + j0 + j) * HW;
        bits_write_back<img_t>(out + off, image + off, HW, n, sp, istride, kind, g, sl);
      }
      if (K.n_img < np) {
        da* sp = bits_values<disp_t>(vals, K.n_img, count, slot);
        bits_write_back<disp_t>(rdisp + R.b * HW, disp + R.b * HW, HW, 1, sp, 0, kind, g, sl);
      }
      __syncthreads();  // the next chunk (or tile) reuses the slots and masks
    }
  }
}

// ---- backward ----

// Pass k of the transposed filling at level-k pixel (r, c): G = (grad + E) / n, E the sum of the G of its
// level-(k+1) neighbours (m_above), n the number of its level-(k-1) neighbours. This is render_common.h's
// fill_backward_pixel regrouped: there each level-(k-1) pixel sums gq * w over its level-k neighbours q; here q
// stores that term, gq * w, once, in the same arithmetic.
// Up to kBitsGroup planes at once (plane u's slots at slots + u * stride); a slot holds the pixel's gradient
// (bits_preload) until this pass replaces it with the pixel's term.
template <typename T>
__device__ __forceinline__ void bits_transposed_group(int n, at::opmath_type<T>* slots, int64_t stride,
                                                      const uint32_t* D0, const uint32_t* DF, const uint32_t* P,
                                                      int r, int c, uint32_t m_above, int cnt, int s) {
  using acc_t = at::opmath_type<T>;
  const acc_t w = acc_t(1) / static_cast<acc_t>(cnt);
  PS_UNROLL
  for (int u = 0; u < kBitsGroup; ++u) {
    if (u >= n) break;
    acc_t gq = slots[u * stride + s];  // the pixel's own gradient, preloaded
    if (m_above != 0u) {
      acc_t e = acc_t(0);
      PS_UNROLL
      for (int q = 0; q < 8; ++q)
        if ((m_above >> q) & 1u) e += slots[u * stride + bits_slot(DF, D0, P, r + nb_dy(q), c + nb_dx(q))];
      gq += e;
    }
    slots[u * stride + s] = gq * w;
  }
}

// Loads up to kBitsGroup planes of the gradient (plane u at g0 + u * HW) into the slots of the kBitsOwn region
// pixels a thread holds (on[o]: pixel o is fillable, at offset g[o] with slot sl[o]); loads first.
template <typename T>
__device__ __forceinline__ void bits_preload(const T* g0, int64_t HW, int n, at::opmath_type<T>* slots,
                                             int64_t stride, const bool* on, const int64_t* g, const int* sl) {
  T v[kBitsOwn][kBitsGroup];
  PS_UNROLL
  for (int o = 0; o < kBitsOwn; ++o) {
    PS_UNROLL
    for (int u = 0; u < kBitsGroup; ++u)
      if (u < n && on[o]) v[o][u] = g0[u * HW + g[o]];
  }
  PS_UNROLL
  for (int o = 0; o < kBitsOwn; ++o) {
    PS_UNROLL
    for (int u = 0; u < kBitsGroup; ++u)
      if (u < n && on[o]) slots[u * stride + sl[o]] = static_cast<at::opmath_type<T>>(v[o][u]);
  }
}

// Backward: writes the gather's flags for every pixel of the tile, and the extra gradient E of the tile's landed
// pixels that have a level-1 neighbour (only those are read, by gather_rows_kernel).
template <typename img_t, typename disp_t>
__global__ void __launch_bounds__(kBitsThreads)
    fill_bits_backward_kernel(const img_t* __restrict__ grad, const disp_t* __restrict__ grad_d,
                              at::opmath_type<img_t>* __restrict__ extra, at::opmath_type<disp_t>* __restrict__ extra_d,
                              const bool* __restrict__ hole, uint8_t* __restrict__ flags, int64_t B, int64_t C,
                              int64_t H, int64_t W, int F, int values_bytes, int slot) {
  using ia = at::opmath_type<img_t>;
  using da = at::opmath_type<disp_t>;
  extern __shared__ __align__(16) unsigned char bits_smem[];
  const int64_t tiles_y = (H + kBitsTH - 1) / kBitsTH, tiles_x = (W + kBitsTW - 1) / kBitsTW;
  const int64_t tiles = B * tiles_y * tiles_x, HW = H * W;
  for (int64_t tile = blockIdx.x; tile < tiles; tile += gridDim.x) {
    const BitsRegion R(tile, tiles_y, tiles_x, 2 * F + 1);
    const BitsSmem S(bits_smem, R, F);
    const uint32_t* D = S.D;
    const uint32_t* P = S.P;
    unsigned char* vals = S.vals;
    const int halo = R.halo;
    // works when a hole lies within one pixel of the tile: rows [halo - 1, halo + TH], columns [31, 96]
    const int count = bits_prepare(R, hole + R.b * HW, H, W, F, S, [halo](int r, int j, uint32_t holes) {
      if (r < halo - 1 || r > halo + kBitsTH) return false;
      const uint32_t near = j == 0 ? 0x80000000u : (j == kBitsRowWords - 1 ? 1u : 0xffffffffu);
      return (holes & near) != 0u;
    });
    if (count < 0) {  // no extra gradient and no fallback in the tile
      for (int t = threadIdx.x; t < kBitsTH * kBitsTW; t += kBitsThreads) {
        const int r = halo + t / kBitsTW, c = 32 + t % kBitsTW;
        if (image_word(R, r, c / 32, H, W) & (1u << (c & 31))) flags[R.b * HW + R.offset(r, c, W)] = 0;
      }
      continue;
    }
    const uint32_t* D0 = D;
    const uint32_t* D1 = D + R.NW;
    const uint32_t* DF = D + F * R.NW;
    for (int t = threadIdx.x; t < kBitsTH * kBitsTW; t += kBitsThreads) {
      const int r = halo + t / kBitsTW, c = 32 + t % kBitsTW, w = r * kBitsRowWords + c / 32;
      const uint32_t bit = 1u << (c & 31);
      if (!(image_word(R, r, c / 32, H, W) & bit)) continue;
      uint8_t f = 0;
      if (D0[w] & bit)
        f = bits_neighbours(D1, D0, R.RH, r, c) != 0u ? kHasExtra : uint8_t(0);
      else if (!(DF[w] & bit))
        f = kFallback;
      flags[R.b * HW + R.offset(r, c, W)] = f;
    }
    const int ppc = bits_planes(C, count, values_bytes, slot);
    const int64_t istride = int64_t(count) * slot / int64_t(sizeof(ia));  // between image planes' slots
    for (int64_t j0 = 0; j0 < C + 1; j0 += ppc) {
      const Chunk K = chunk_at(C, j0, ppc);  // fill_tiles.cuh
      const int np = K.np;
      // the fillable pixels' gradients into their slots, kBitsOwn pixels x kBitsGroup planes of loads at a time
      for (int base = threadIdx.x; base < R.RH * kBitsRegionW; base += kBitsOwn * kBitsThreads) {
        bool on[kBitsOwn];
        int64_t g[kBitsOwn];
        int sl[kBitsOwn];
        PS_UNROLL
        for (int o = 0; o < kBitsOwn; ++o) {
          const int idx = base + o * kBitsThreads;
          const int r = idx / kBitsRegionW, c = idx % kBitsRegionW, w = idx / 32;
          on[o] = idx < R.RH * kBitsRegionW && (((DF[w] & ~D0[w]) >> (c & 31)) & 1u);
          g[o] = on[o] ? R.offset(r, c, W) : 0;
          sl[o] = on[o] ? bits_slot(DF, D0, P, r, c) : 0;
        }
        for (int j = 0; j < K.n_img; j += kBitsGroup) {
          const int ng = bits_group(K.n_img, j);
          bits_preload<img_t>(grad + (R.b * C + j0 + j) * HW, HW, ng, bits_values<img_t>(vals, j, count, slot),
                              istride, on, g, sl);
        }
        if (K.n_img < np)
          bits_preload<disp_t>(grad_d + R.b * HW, HW, 1, bits_values<disp_t>(vals, K.n_img, count, slot), 0, on, g, sl);
      }
      __syncthreads();
      for (int k = F; k >= 1; --k) {  // pass k writes the slots of level k and reads those of level k + 1
        const uint32_t* Dk = D + k * R.NW;
        const uint32_t* Dp = D + (k - 1) * R.NW;
        for (int idx = threadIdx.x; idx < R.RH * kBitsRegionW; idx += kBitsThreads) {
          const int r = idx / kBitsRegionW, c = idx % kBitsRegionW, w = idx / 32;
          if (!(((Dk[w] & ~Dp[w]) >> (c & 31)) & 1u)) continue;
          const int n = __popc(bits_neighbours(Dp, nullptr, R.RH, r, c));
          const uint32_t m_above = k < F ? bits_neighbours(D + (k + 1) * R.NW, Dk, R.RH, r, c) : 0u;
          const int s = bits_slot(DF, D0, P, r, c);
          for (int j = 0; j < K.n_img; j += kBitsGroup) {
            const int ng = bits_group(K.n_img, j);
            ia* sp = bits_values<img_t>(vals, j, count, slot);
            bits_transposed_group<img_t>(ng, sp, istride, D0, DF, P, r, c, m_above, n, s);
          }
          if (K.n_img < np) {
            da* sp = bits_values<disp_t>(vals, K.n_img, count, slot);
            bits_transposed_group<disp_t>(1, sp, 0, D0, DF, P, r, c, m_above, n, s);
          }
        }
        __syncthreads();
      }
      // E of the tile's landed pixels: the sum of their level-1 neighbours' terms
      for (int t = threadIdx.x; t < kBitsTH * kBitsTW; t += kBitsThreads) {
        const int r = halo + t / kBitsTW, c = 32 + t % kBitsTW, w = r * kBitsRowWords + c / 32;
        if (!((D0[w] >> (c & 31)) & 1u)) continue;
        const uint32_t m = bits_neighbours(D1, D0, R.RH, r, c);
        if (m == 0u) continue;
        const int64_t g = R.offset(r, c, W);
        for (int j = 0; j < np; ++j) {
          const int64_t pl = j0 + j;
          if (pl < C) {
            const ia* v = bits_values<img_t>(vals, j, count, slot);
            ia e = ia(0);
            PS_UNROLL
            for (int q = 0; q < 8; ++q)
              if ((m >> q) & 1u) e += v[bits_slot(DF, D0, P, r + nb_dy(q), c + nb_dx(q))];
            extra[(R.b * C + pl) * HW + g] = e;
          } else {
            const da* v = bits_values<disp_t>(vals, j, count, slot);
            da e = da(0);
            PS_UNROLL
            for (int q = 0; q < 8; ++q)
              if ((m >> q) & 1u) e += v[bits_slot(DF, D0, P, r + nb_dy(q), c + nb_dx(q))];
            extra_d[R.b * HW + g] = e;
          }
        }
      }
      __syncthreads();  // the next chunk (or tile) reuses the slots and masks
    }
  }
}

// The final gather of the bits backward, one block per image row: the row's target-aligned gradients are first
// loaded into shared memory with coalesced loads that do not wait for the target columns (all planes at once
// where they fit), then each source pixel gathers its target's from there. Same arithmetic and order as
// gather_rows_kernel (fill_tiles.cuh), which the host uses instead when one plane of a row does not fit.
// flags == nullptr when F == 0.
template <typename img_t, typename disp_t>
__global__ void gather_rows_smem_kernel(const img_t* __restrict__ grad, const disp_t* __restrict__ grad_d,
                                        const at::opmath_type<img_t>* __restrict__ extra,
                                        const at::opmath_type<disp_t>* __restrict__ extra_d,
                                        const disp_t* __restrict__ disp, const bool* __restrict__ valid,
                                        const uint8_t* __restrict__ flags, img_t* __restrict__ gimg,
                                        disp_t* __restrict__ gdisp, int64_t rows, int64_t C, int64_t H, int64_t W,
                                        float baseline, int planes_per_chunk, int slot) {
  using ia = at::opmath_type<img_t>;
  using da = at::opmath_type<disp_t>;
  extern __shared__ __align__(16) unsigned char gather_smem[];
  int* tcol = reinterpret_cast<int*>(gather_smem);  // target column of a winning source, else -1
  uint8_t* fl = reinterpret_cast<uint8_t*>(tcol + W);  // the row's flags
  unsigned char* vals = gather_smem + (W * 5 + 15) / 16 * 16;
  const int64_t HW = H * W;
  for (int64_t r = blockIdx.x; r < rows; r += gridDim.x) {
    const int64_t b = r / H, y = r - b * H;
    for (int64_t x = threadIdx.x; x < W; x += blockDim.x) {
      const int64_t i = r * W + x;
      const bool v = valid[i];
      const float d = static_cast<float>(disp[i]);
      tcol[x] = v ? static_cast<int>(target_column(x, baseline, d, W)) : -1;
      fl[x] = flags != nullptr ? flags[i] : uint8_t(0);
    }
    for (int64_t j0 = 0; j0 < C + 1; j0 += planes_per_chunk) {
      const Chunk K = chunk_at(C, j0, planes_per_chunk);  // fill_tiles.cuh
      const int np = K.np;
      for (int64_t x = threadIdx.x; x < W; x += blockDim.x) {  // the planes' loads at x issued together
        const disp_t dv = K.n_img < np ? grad_d[b * HW + y * W + x] : disp_t(0);
        for (int j = 0; j < K.n_img; j += kBitsGroup) {
          const int n = bits_group(K.n_img, j);
          const img_t* src = grad + (b * C + j0 + j) * HW + y * W + x;
          img_t v[kBitsGroup];
          PS_UNROLL
          for (int u = 0; u < kBitsGroup; ++u)
            if (u < n) v[u] = src[u * HW];
          PS_UNROLL
          for (int u = 0; u < kBitsGroup; ++u)
            if (u < n) reinterpret_cast<ia*>(vals + static_cast<size_t>(j + u) * W * slot)[x] = static_cast<ia>(v[u]);
        }
        if (K.n_img < np)
          reinterpret_cast<da*>(vals + static_cast<size_t>(K.n_img) * W * slot)[x] = static_cast<da>(dv);
      }
      __syncthreads();
      for (int64_t x = threadIdx.x; x < W; x += blockDim.x) {
        const int t = tcol[x];
        const bool won = t >= 0;
        const bool ext = won && (fl[t] & kHasExtra);
        const bool fallback = (fl[x] & kFallback) != 0;
        for (int j = 0; j < np; ++j) {
          const int64_t pl = j0 + j;
          const unsigned char* row = vals + static_cast<size_t>(j) * W * slot;
          if (pl < C) {
            const ia* g = reinterpret_cast<const ia*>(row);
            const ia eq = ext ? extra[(b * C + pl) * HW + y * W + t] : ia(0);
            gimg[(b * C + pl) * HW + y * W + x] =
                static_cast<img_t>(gather_sum(won, won ? g[t] : ia(0), ext, eq, fallback, g[x]));
          } else {
            const da* g = reinterpret_cast<const da*>(row);
            const da eq = ext ? extra_d[b * HW + y * W + t] : da(0);
            gdisp[b * HW + y * W + x] =
                static_cast<disp_t>(gather_sum(won, won ? g[t] : da(0), ext, eq, fallback, g[x]));
          }
        }
      }
      __syncthreads();  // the next chunk (or row) reuses the shared memory
    }
  }
}

// Shared memory of gather_rows_smem_kernel for rows of W pixels: the row's columns and flags, then as many planes
// as fit in `limit` bytes (planes_per_chunk 0: not even one fits, use gather_rows_kernel).
struct GatherLaunch {
  int planes_per_chunk, slot;
  size_t smem;
};

template <typename img_t, typename disp_t>
GatherLaunch gather_launch(int64_t C, int64_t W, int64_t limit) {
  const int slot = static_cast<int>(std::max(sizeof(at::opmath_type<img_t>), sizeof(at::opmath_type<disp_t>)));
  const int64_t fixed = (W * 5 + 15) / 16 * 16, per_plane = W * slot;
  const int64_t fit = (limit - fixed) / per_plane;
  const int planes = static_cast<int>(std::max<int64_t>(0, std::min<int64_t>(fit, C + 1)));
  return {planes, slot, static_cast<size_t>(fixed + planes * per_plane)};
}

// Launch of a bits kernel (host side).
struct BitsLaunch {
  int64_t grid;
  int values_bytes, slot;
  size_t smem;  // above 48 KB the kernel needs cudaFuncAttributeMaxDynamicSharedMemorySize
};

template <typename img_t, typename disp_t>
BitsLaunch bits_launch(int64_t B, int64_t H, int64_t W, int F, int halo) {
  const int slot = static_cast<int>(std::max(sizeof(at::opmath_type<img_t>), sizeof(at::opmath_type<disp_t>)));
  const int64_t fixed = bits_fixed_bytes(F, halo);
  const int64_t region = int64_t(bits_region_rows(halo)) * kBitsRegionW;
  // one plane of a region whose every pixel is fillable, and at least what fills the default 48 KB
  const int64_t values = std::max<int64_t>(region * slot, 48 * 1024 - fixed);
  const int64_t tiles = B * ((H + kBitsTH - 1) / kBitsTH) * ((W + kBitsTW - 1) / kBitsTW);
  return {std::min<int64_t>(tiles, int64_t(1) << 20), static_cast<int>(values), slot,
          static_cast<size_t>(fixed + values)};
}

}  // namespace pseudostereo
