// Tiled hole filling (PSEUDOSTEREO_CUDA_FILL=tile, launch.cuh): all fill passes of a 32x32 tile in one block,
// in shared memory, instead of one launch per pass over the whole batch.
//
// A block loads the hole mask of its tile plus a halo into shared memory, computes the fill levels there
// (chessboard distance to the nearest landed pixel, capped at F) with F passes, and runs the forward passes
// (fill_tiles_kernel) or their transposes (fill_backward_tiles_kernel) on the values of the same region. It
// writes only its own tile. A pass moves information by one pixel, so a value at depth >= k inside the region
// (depth: distance to the region's edge) is exact after k passes; the halo is chosen so that everything the
// tile needs is exact:
//   forward:  halo F      (levels and values of the tile after F passes);
//   backward: halo 2F + 1 (the extra gradient of a landed pixel gathers over a chain of F pixels, and the
//             weight 1/n_q of each of them needs the levels of its own neighbours).
// Pixels outside the image are marked kOutside and never count as neighbours, which is the image-edge rule.
// A level pass is split into a read phase (results in registers) and a write phase; a value pass writes only
// the slots of one level and reads only those of other levels. So no shared byte is read and written between
// two barriers (racecheck clean). The arithmetic of every pixel is the one of render_common.h, in the same
// order, so the results are bitwise those of the per-pass kernels.
// Tiles with no hole (forward) or no hole within one pixel (backward) leave after the mask load.
#pragma once

#include <ATen/OpMathType.h>

#include <algorithm>
#include <cstdint>

#include "render_common.h"

namespace pseudostereo {

constexpr int kTile = 32;           // tile edge (pixels)
constexpr int kTileThreads = 256;   // threads of a tile block
constexpr int kTileMaxFill = 8;     // larger fill_iters use the per-pass kernels (the halo grows with F)
constexpr uint8_t kOutside = 254;   // region pixel outside the image (levels in a tile are <= kTileMaxFill)
constexpr int kLoadBatch = 16;      // global loads a thread issues before it stores any of them
constexpr int kGatherGroup = 4;     // channels the row gather loads at once
// Each thread owns region pixels threadIdx.x + j * kTileThreads; its per-pass decisions fit one 32-bit mask.
static_assert((kTile + 2 * (2 * kTileMaxFill + 1)) * (kTile + 2 * (2 * kTileMaxFill + 1)) <= 32 * kTileThreads,
              "region too large for one mask bit per owned pixel");

PS_HD int64_t round_up16(int64_t n) { return (n + 15) / 16 * 16; }

// Tiles of a batch: B planes of ceil(H / kTile) x ceil(W / kTile).
PS_HD int64_t tiles_y_of(int64_t H) { return (H + kTile - 1) / kTile; }
PS_HD int64_t tiles_x_of(int64_t W) { return (W + kTile - 1) / kTile; }

// The chunk of planes starting at j0 (C image planes, then the disparity plane): np planes in all, the first
// n_img of them image planes.
struct Chunk {
  int np, n_img;
};
PS_HD Chunk chunk_at(int64_t C, int64_t j0, int planes_per_chunk) {
  const int64_t np = C + 1 - j0 < planes_per_chunk ? C + 1 - j0 : planes_per_chunk;
  const int64_t n_img = C - j0 < np ? (C - j0 > 0 ? C - j0 : 0) : np;
  return {static_cast<int>(np), static_cast<int>(n_img)};
}

// Geometry of one region: the tile at (ty, tx) of batch b with a halo of `halo` pixels.
struct TileRegion {
  int64_t b, oy, ox;  // batch and image coordinates of the region's top-left pixel
  int RH, RW, RR, halo;

  __device__ TileRegion(int64_t tile, int64_t tiles_y, int64_t tiles_x, int halo_) : halo(halo_) {
    b = tile / (tiles_y * tiles_x);
    const int64_t rem = tile - b * tiles_y * tiles_x;
    const int64_t ty = rem / tiles_x, tx = rem - ty * tiles_x;
    oy = ty * kTile - halo;
    ox = tx * kTile - halo;
    RH = RW = kTile + 2 * halo;
    RR = RH * RW;
  }
  __device__ bool in_image(int ry, int rx, int64_t H, int64_t W) const {
    const int64_t gy = oy + ry, gx = ox + rx;
    return gy >= 0 && gy < H && gx >= 0 && gx < W;
  }
  // inside the tile grown by `grow` pixels (grow = 0: the tile itself)
  __device__ bool in_tile(int ry, int rx, int grow) const {
    return ry >= halo - grow && ry < halo + kTile + grow && rx >= halo - grow && rx < halo + kTile + grow;
  }
  __device__ int64_t offset(int ry, int rx, int64_t W) const { return (oy + ry) * W + (ox + rx); }
};

// Bit i: neighbour i (render_common.h order) is inside the region and satisfies pred(level).
template <typename Pred>
__device__ __forceinline__ uint32_t region_neighbours(const uint8_t* lev, int RH, int RW, int ry, int rx, Pred pred) {
  uint32_t m = 0;
  PS_UNROLL
  for (int n = 0; n < 8; ++n) {
    const int yy = ry + nb_dy(n), xx = rx + nb_dx(n);
    if (yy >= 0 && yy < RH && xx >= 0 && xx < RW && pred(lev[yy * RW + xx])) m |= 1u << n;
  }
  return m;
}

// Loads the region's levels from the hole mask (0 landed, kUnfilled hole, kOutside) and returns, for the whole
// block, whether a hole lies inside the tile grown by `grow`.
__device__ __forceinline__ bool load_region_levels(const TileRegion& R, const bool* hole_plane, int64_t H, int64_t W,
                                                   uint8_t* lev, int grow) {
  int any = 0;
  // kLoadBatch independent loads in flight per thread before the first store (a load followed at once by its
  // store would wait for memory once per pixel)
  for (int base = threadIdx.x; base < R.RR; base += kLoadBatch * kTileThreads) {
    bool h[kLoadBatch];
    PS_UNROLL
    for (int u = 0; u < kLoadBatch; ++u) {
      const int i = base + u * kTileThreads;
      h[u] = false;
      if (i < R.RR) {
        const int ry = i / R.RW, rx = i - ry * R.RW;
        if (R.in_image(ry, rx, H, W)) h[u] = hole_plane[R.offset(ry, rx, W)];
      }
    }
    PS_UNROLL
    for (int u = 0; u < kLoadBatch; ++u) {
      const int i = base + u * kTileThreads;
      if (i >= R.RR) break;
      const int ry = i / R.RW, rx = i - ry * R.RW;
      uint8_t l = kOutside;
      if (R.in_image(ry, rx, H, W)) {
        l = h[u] ? kUnfilled : uint8_t(0);
        if (l != 0 && R.in_tile(ry, rx, grow)) any = 1;
      }
      lev[i] = l;
    }
  }
  return __syncthreads_or(any) != 0;
}

// F level passes: an unfilled pixel with a neighbour of level < k becomes level k.
__device__ __forceinline__ void region_level_passes(const TileRegion& R, uint8_t* lev, int F) {
  for (int k = 1; k <= F; ++k) {
    uint32_t set = 0;
    for (int j = 0, i = threadIdx.x; i < R.RR; ++j, i += kTileThreads) {
      if (lev[i] != kUnfilled) continue;
      const int ry = i / R.RW, rx = i - ry * R.RW;
      if (region_neighbours(lev, R.RH, R.RW, ry, rx, [k](uint8_t l) { return l < k; }) != 0) set |= 1u << j;
    }
    __syncthreads();
    for (int j = 0, i = threadIdx.x; i < R.RR; ++j, i += kTileThreads)
      if ((set >> j) & 1u) lev[i] = static_cast<uint8_t>(k);
    __syncthreads();
  }
}

// Plane j of a chunk: the image's channel j for j < C, the disparity for j == C. Values are kept in shared
// memory in the op's accumulation type, one slot of `slot` bytes per region pixel.
template <typename T>
__device__ __forceinline__ at::opmath_type<T>* plane_slots(unsigned char* vals, int j, int RR, int slot) {
  return reinterpret_cast<at::opmath_type<T>*>(vals + static_cast<size_t>(j) * RR * slot);
}

// Slots of planes [j, j + n) of the chunk from n consecutive planes of `src` (plane stride HW), at the region
// pixels whose level satisfies pred; kLoadBatch loads in flight per thread.
template <typename T, typename Pred>
__device__ __forceinline__ void load_planes(unsigned char* vals, int j, int n, int slot, const T* src, int64_t HW,
                                            const TileRegion& R, int64_t W, const uint8_t* lev, Pred pred) {
  using acc_t = at::opmath_type<T>;
  const int total = n * R.RR;
  for (int base = threadIdx.x; base < total; base += kLoadBatch * kTileThreads) {
    T v[kLoadBatch];
    bool ok[kLoadBatch];
    PS_UNROLL
    for (int u = 0; u < kLoadBatch; ++u) {
      const int idx = base + u * kTileThreads;
      ok[u] = false;
      if (idx < total) {
        const int pj = idx / R.RR, i = idx - pj * R.RR;
        if (pred(lev[i])) {
          const int ry = i / R.RW, rx = i - ry * R.RW;
          v[u] = src[pj * HW + R.offset(ry, rx, W)];
          ok[u] = true;
        }
      }
    }
    PS_UNROLL
    for (int u = 0; u < kLoadBatch; ++u) {
      if (!ok[u]) continue;
      const int idx = base + u * kTileThreads;
      const int pj = idx / R.RR, i = idx - pj * R.RR;
      plane_slots<T>(vals, j + pj, R.RR, slot)[i] = static_cast<acc_t>(v[u]);
    }
  }
}

// The planes of chunk K (starting at plane j0) from img (image plane c at img + c * HW) and dsp (disparity).
template <typename img_t, typename disp_t, typename Pred>
__device__ __forceinline__ void load_chunk(unsigned char* vals, int64_t j0, Chunk K, int slot, const img_t* img,
                                           const disp_t* dsp, int64_t HW, const TileRegion& R, int64_t W,
                                           const uint8_t* lev, Pred pred) {
  if (K.n_img > 0) load_planes<img_t>(vals, 0, K.n_img, slot, img + j0 * HW, HW, R, W, lev, pred);
  if (K.n_img < K.np) load_planes<disp_t>(vals, K.n_img, 1, slot, dsp, HW, R, W, lev, pred);
}

// ---- forward ----

// Writes the tile's holes of planes [j, j + n) of the chunk to n consecutive planes of dst: the filled value,
// or the source pixel (src) where the hole is still unfilled. The source loads go kLoadBatch at a time, as in
// load_planes (a tile can be all unfilled holes, as at the image border a wide shift leaves empty).
template <typename T>
__device__ __forceinline__ void store_holes(unsigned char* vals, int j, int n, int slot, T* dst, const T* src,
                                            int64_t HW, const TileRegion& R, int64_t W, const uint8_t* lev) {
  const int total = n * R.RR;
  for (int base = threadIdx.x; base < total; base += kLoadBatch * kTileThreads) {
    T v[kLoadBatch];
    int64_t at[kLoadBatch];  // -1: nothing to write
    PS_UNROLL
    for (int u = 0; u < kLoadBatch; ++u) {
      const int idx = base + u * kTileThreads;
      at[u] = -1;
      if (idx >= total) continue;
      const int pj = idx / R.RR, i = idx - pj * R.RR;
      const uint8_t l = lev[i];
      if (l == 0 || l == kOutside) continue;
      const int ry = i / R.RW, rx = i - ry * R.RW;
      if (!R.in_tile(ry, rx, 0)) continue;
      at[u] = pj * HW + R.offset(ry, rx, W);
      v[u] = l == kUnfilled ? src[at[u]] : static_cast<T>(plane_slots<T>(vals, j + pj, R.RR, slot)[i]);
    }
    PS_UNROLL
    for (int u = 0; u < kLoadBatch; ++u)
      if (at[u] >= 0) dst[at[u]] = v[u];
  }
}

template <typename T>
__device__ __forceinline__ void tile_fill_mean(at::opmath_type<T>* v, int i, int RW, uint32_t m) {
  using acc_t = at::opmath_type<T>;
  const acc_t n = static_cast<acc_t>(popcount8(m));
  acc_t s = acc_t(0);
  PS_UNROLL
  for (int q = 0; q < 8; ++q)
    if ((m >> q) & 1u) s += v[i + nb_dy(q) * RW + nb_dx(q)];
  v[i] = static_cast<acc_t>(static_cast<T>(s / n));  // stored in T between passes, as in fill_mean
}

template <typename img_t, typename disp_t>
__global__ void __launch_bounds__(kTileThreads)
    fill_tiles_kernel(const img_t* __restrict__ image, const disp_t* __restrict__ disp, img_t* out, disp_t* rdisp,
                      const bool* __restrict__ hole, int64_t B, int64_t C, int64_t H, int64_t W, int F,
                      int planes_per_chunk, int slot) {
  extern __shared__ __align__(16) unsigned char tile_smem[];
  const int64_t tiles_y = tiles_y_of(H), tiles_x = tiles_x_of(W), tiles = B * tiles_y * tiles_x;
  const int64_t HW = H * W;
  for (int64_t tile = blockIdx.x; tile < tiles; tile += gridDim.x) {
    const TileRegion R(tile, tiles_y, tiles_x, F);
    uint8_t* lev = tile_smem;
    unsigned char* vals = tile_smem + round_up16(R.RR);
    if (!load_region_levels(R, hole + R.b * HW, H, W, lev, 0)) continue;
    region_level_passes(R, lev, F);
    for (int64_t j0 = 0; j0 < C + 1; j0 += planes_per_chunk) {
      const Chunk K = chunk_at(C, j0, planes_per_chunk);
      const int np = K.np;
      // landed pixels: the splat's values
      load_chunk<img_t, disp_t>(vals, j0, K, slot, out + R.b * C * HW, rdisp + R.b * HW, HW, R, W, lev,
                                [](uint8_t l) { return l == 0; });
      __syncthreads();
      for (int k = 1; k <= F; ++k) {  // pass k writes level-k slots and reads level < k slots only
        for (int i = threadIdx.x; i < R.RR; i += kTileThreads) {
          if (lev[i] != k) continue;
          const int ry = i / R.RW, rx = i - ry * R.RW;
          const uint32_t m = region_neighbours(lev, R.RH, R.RW, ry, rx, [k](uint8_t l) { return l < k; });
          for (int j = 0; j < np; ++j) {
            if (j0 + j < C)
              tile_fill_mean<img_t>(plane_slots<img_t>(vals, j, R.RR, slot), i, R.RW, m);
            else
              tile_fill_mean<disp_t>(plane_slots<disp_t>(vals, j, R.RR, slot), i, R.RW, m);
          }
        }
        __syncthreads();
      }
      // the tile's holes: the filled value, or the source pixel where still unfilled
      if (K.n_img > 0)
        store_holes<img_t>(vals, 0, K.n_img, slot, out + (R.b * C + j0) * HW, image + (R.b * C + j0) * HW, HW, R,
                           W, lev);
      if (K.n_img < np)
        store_holes<disp_t>(vals, K.n_img, 1, slot, rdisp + R.b * HW, disp + R.b * HW, HW, R, W, lev);
      __syncthreads();  // the next chunk (or tile) reuses the slots and levels
    }
  }
}

// ---- backward ----

// Flags the backward tiles write for the gather (one byte per pixel):
constexpr uint8_t kHasExtra = 1;  // landed pixel that received an extra gradient from filled pixels
constexpr uint8_t kFallback = 2;  // hole left unfilled after the passes (filled from the source pixel)

// Per region pixel (aux byte): bit 0 = receives an extra gradient (it has a neighbour one level above it),
// bits 4-7 = n_q, the number of neighbours one level below (the pixels its mean was taken over).
__device__ __forceinline__ int aux_count(uint8_t a) { return a >> 4; }

template <typename T>
__device__ __forceinline__ void tile_fill_backward(at::opmath_type<T>* v, const uint8_t* aux, int i, int RW,
                                                   uint32_t m, bool landed) {
  using acc_t = at::opmath_type<T>;
  acc_t s = acc_t(0);
  PS_UNROLL
  for (int q = 0; q < 8; ++q) {
    if ((m >> q) & 1u) {
      const int iq = i + nb_dy(q) * RW + nb_dx(q);
      // v[iq] = grad[q] (+ E[q] when q received one): render_common.h's gq
      s += v[iq] * (acc_t(1) / static_cast<acc_t>(aux_count(aux[iq])));
    }
  }
  v[i] = landed ? s : v[i] + s;  // a landed pixel keeps E alone; a filled one holds grad + E for the next pass
}

template <typename img_t, typename disp_t>
__global__ void __launch_bounds__(kTileThreads)
    fill_backward_tiles_kernel(const img_t* __restrict__ grad, const disp_t* __restrict__ grad_d,
                               at::opmath_type<img_t>* __restrict__ extra, at::opmath_type<disp_t>* __restrict__ extra_d,
                               const bool* __restrict__ hole, uint8_t* __restrict__ flags, int64_t B, int64_t C,
                               int64_t H, int64_t W, int F, int planes_per_chunk, int slot) {
  extern __shared__ __align__(16) unsigned char tile_smem[];
  const int64_t tiles_y = tiles_y_of(H), tiles_x = tiles_x_of(W), tiles = B * tiles_y * tiles_x;
  const int64_t HW = H * W;
  for (int64_t tile = blockIdx.x; tile < tiles; tile += gridDim.x) {
    const TileRegion R(tile, tiles_y, tiles_x, 2 * F + 1);
    uint8_t* lev = tile_smem;
    uint8_t* aux = tile_smem + round_up16(R.RR);
    unsigned char* vals = tile_smem + 2 * round_up16(R.RR);
    if (!load_region_levels(R, hole + R.b * HW, H, W, lev, 1)) {
      // no hole in the tile or next to it: no extra gradient, no fallback
      for (int i = threadIdx.x; i < kTile * kTile; i += kTileThreads) {
        const int ry = R.halo + i / kTile, rx = R.halo + i % kTile;
        if (R.in_image(ry, rx, H, W)) flags[R.b * HW + R.offset(ry, rx, W)] = 0;
      }
      continue;
    }
    region_level_passes(R, lev, F);
    for (int i = threadIdx.x; i < R.RR; i += kTileThreads) {
      const uint8_t l = lev[i];
      const int ry = i / R.RW, rx = i - ry * R.RW;
      uint8_t a = 0;
      if (l >= 1 && l <= F) {
        const uint8_t below = static_cast<uint8_t>(l - 1);
        a |= static_cast<uint8_t>(
            popcount8(region_neighbours(lev, R.RH, R.RW, ry, rx, [below](uint8_t v) { return v == below; })) << 4);
      }
      if (l < F) {
        const uint8_t above = static_cast<uint8_t>(l + 1);
        if (region_neighbours(lev, R.RH, R.RW, ry, rx, [above](uint8_t v) { return v == above; }) != 0) a |= 1;
      }
      aux[i] = a;
      if (R.in_tile(ry, rx, 0) && l != kOutside) {
        const uint8_t f = (l == 0 && (a & 1)) ? kHasExtra : (l == kUnfilled ? kFallback : uint8_t(0));
        flags[R.b * HW + R.offset(ry, rx, W)] = f;
      }
    }
    __syncthreads();
    for (int64_t j0 = 0; j0 < C + 1; j0 += planes_per_chunk) {
      const Chunk K = chunk_at(C, j0, planes_per_chunk);
      const int np = K.np;
      // filled pixels: their own gradient
      load_chunk<img_t, disp_t>(vals, j0, K, slot, grad + R.b * C * HW, grad_d + R.b * HW, HW, R, W, lev,
                                [F](uint8_t l) { return l >= 1 && l <= F; });
      __syncthreads();
      for (int k = F; k >= 1; --k) {  // pass k writes level-(k-1) slots and reads level-k slots only
        const uint8_t lk = static_cast<uint8_t>(k);
        for (int i = threadIdx.x; i < R.RR; i += kTileThreads) {
          if (lev[i] != k - 1 || !(aux[i] & 1)) continue;
          const int ry = i / R.RW, rx = i - ry * R.RW;
          const uint32_t m = region_neighbours(lev, R.RH, R.RW, ry, rx, [lk](uint8_t v) { return v == lk; });
          for (int j = 0; j < np; ++j) {
            if (j0 + j < C)
              tile_fill_backward<img_t>(plane_slots<img_t>(vals, j, R.RR, slot), aux, i, R.RW, m, k == 1);
            else
              tile_fill_backward<disp_t>(plane_slots<disp_t>(vals, j, R.RR, slot), aux, i, R.RW, m, k == 1);
          }
        }
        __syncthreads();
      }
      // the tile's landed pixels with an extra gradient
      for (int i = threadIdx.x; i < R.RR; i += kTileThreads) {
        if (lev[i] != 0 || !(aux[i] & 1)) continue;
        const int ry = i / R.RW, rx = i - ry * R.RW;
        if (!R.in_tile(ry, rx, 0)) continue;
        const int64_t g = R.offset(ry, rx, W);
        for (int j = 0; j < np; ++j) {
          const int64_t c = j0 + j;
          if (c < C)
            extra[(R.b * C + c) * HW + g] = plane_slots<img_t>(vals, j, R.RR, slot)[i];
          else
            extra_d[R.b * HW + g] = plane_slots<disp_t>(vals, j, R.RR, slot)[i];
        }
      }
      __syncthreads();
    }
  }
}

// Final gather, one block per image row (no index divisions): a winning source takes its target's gradient
// plus the target's extra gradient, and a source under an unfilled hole adds that hole's gradient
// (render_common.h's gather_backward_pixel, in the same order). flags == nullptr when F == 0.
template <typename img_t, typename disp_t>
__global__ void gather_rows_kernel(const img_t* __restrict__ grad, const disp_t* __restrict__ grad_d,
                                   const at::opmath_type<img_t>* __restrict__ extra,
                                   const at::opmath_type<disp_t>* __restrict__ extra_d,
                                   const disp_t* __restrict__ disp, const bool* __restrict__ valid,
                                   const uint8_t* __restrict__ flags, img_t* __restrict__ gimg,
                                   disp_t* __restrict__ gdisp, int64_t rows, int64_t C, int64_t H, int64_t W,
                                   float baseline) {
  using ia = at::opmath_type<img_t>;
  using da = at::opmath_type<disp_t>;
  const int64_t HW = H * W;
  for (int64_t r = blockIdx.x; r < rows; r += gridDim.x) {
    const int64_t b = r / H, y = r - b * H;
    for (int64_t x = threadIdx.x; x < W; x += blockDim.x) {
      const int64_t i = r * W + x;
      const bool v = valid[i];
      const float d = static_cast<float>(disp[i]);
      const uint8_t fp = flags != nullptr ? flags[i] : uint8_t(0);
      const int64_t t = v ? target_column(x, baseline, d, W) : -1;
      const bool won = t >= 0;
      const bool fallback = (fp & kFallback) != 0;
      const int64_t p = y * W + x, q = y * W + (won ? t : x);
      const bool ext = won && flags != nullptr && (flags[r * W + t] & kHasExtra);
      // all loads of a pixel are issued before its arithmetic (channels in groups of kGatherGroup)
      const int64_t bd = b * HW;
      const da gdq = won ? static_cast<da>(grad_d[bd + q]) : da(0);
      const da gdp = fallback ? static_cast<da>(grad_d[bd + p]) : da(0);
      for (int64_t c0 = 0; c0 < C; c0 += kGatherGroup) {
        ia gq[kGatherGroup], gp[kGatherGroup], eq[kGatherGroup];
        PS_UNROLL
        for (int u = 0; u < kGatherGroup; ++u) {
          const int64_t base = (b * C + c0 + u) * HW;
          const bool in = c0 + u < C;
          gq[u] = in && won ? static_cast<ia>(grad[base + q]) : ia(0);
          gp[u] = in && fallback ? static_cast<ia>(grad[base + p]) : ia(0);
          eq[u] = in && ext ? extra[base + q] : ia(0);
        }
        PS_UNROLL
        for (int u = 0; u < kGatherGroup; ++u) {
          if (c0 + u >= C) break;
          gimg[(b * C + c0 + u) * HW + p] = static_cast<img_t>(gather_sum(won, gq[u], ext, eq[u], fallback, gp[u]));
        }
      }
      const da edq = ext ? extra_d[bd + q] : da(0);
      gdisp[bd + p] = static_cast<disp_t>(gather_sum(won, gdq, ext, edq, fallback, gdp));
    }
  }
}

// Launch of a tile kernel (host side): its grid, its shared memory and the planes it processes at once.
struct TileLaunch {
  int64_t grid;
  int planes_per_chunk;
  int slot;  // bytes per region pixel and plane: the larger of the two accumulation types
  size_t smem;
};

template <typename img_t, typename disp_t>
TileLaunch tile_launch(int64_t B, int64_t C, int64_t H, int64_t W, int halo, int byte_maps) {
  const int slot = static_cast<int>(std::max(sizeof(at::opmath_type<img_t>), sizeof(at::opmath_type<disp_t>)));
  const int64_t side = kTile + 2 * halo, rr = side * side;
  const int64_t fixed = byte_maps * round_up16(rr), per_plane = rr * slot;
  const int64_t budget = 48 * 1024;  // the default dynamic shared-memory limit: no opt-in needed
  const int64_t fit = (budget - fixed) / per_plane;
  const int planes = static_cast<int>(std::max<int64_t>(1, std::min<int64_t>(fit, C + 1)));
  const int64_t tiles = B * tiles_y_of(H) * tiles_x_of(W);
  return {std::min<int64_t>(tiles, int64_t(1) << 20), planes, slot, static_cast<size_t>(fixed + planes * per_plane)};
}

}  // namespace pseudostereo
