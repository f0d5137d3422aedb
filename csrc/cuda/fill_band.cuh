// The band fill of the term forward (PSEUDOSTEREO_CUDA_FILL=band, launch.cuh): every pass of the hole filling
// in one launch after the splat, where the term mode's fill takes 1 + F launches, each a chain of dependent loads
// that the GPU spends mostly waiting on (docs/benchmarks.md).
//
// One block per band of R image rows (its own rows), all W columns. A level-k hole depends on holes up to k - 1
// rows away, so the block also fills the holes of up to F - 1 rows above and below its band (its halo rows),
// those another band owns, once more, into scratch of its own; a hole e rows outside the band matters to the
// band only if its level is at most F - e (a level-k hole's neighbours of level k - 1 are at most one row
// further out), so only those are filled. From the splat (splat.cuh, term mode) it reads the per-row hole lists,
// each hole's row distance hd, the hole mask and the landed pixels' values, all final before this launch; the
// splat has also started every hole as its source pixel, what it keeps when its level is beyond F.
//   1. the levels of every listed hole of the extended rows (render_common.h's level_from_rows over hd) into a
//      shared level map (0 at landed pixels);
//   2. pass 1: each level-1 hole takes the mean of its landed neighbours (the hole mask, in global memory, as a
//      level-1 hole at the halo's edge has neighbours beyond it);
//   3. pass k = 2..F: each level-k hole at most F - k rows outside the band takes the mean of its level-(k-1)
//      neighbours (the shared level map), all filled by pass k - 1 of this block: in the band's own rows in
//      `out` and `rdisp` (this block is their only writer), in the halo rows in the block's scratch.
// __syncthreads between the steps makes a pass's global and shared writes visible to the next; no value is read
// in the pass that writes it. The sums run in neighbour order in the op's accumulation type and are stored in
// the value dtype, as fill_mean does, so the result is bitwise the CPU kernel's.
//
// Compiles for the host too (tests/emulated_cuda), where the grid-stride band loop runs every band in one block.
#pragma once

#include <ATen/OpMathType.h>

#include <cstdint>
#include <type_traits>

#include "render_common.h"

namespace pseudostereo {

// The band fill serves fill_iters 1 .. kBandMaxFill (the halo grows with it; larger fill_iters use the term
// mode's per-pass kernels).
constexpr int kBandMaxFill = 8;
constexpr int kBandThreads = 256;
// pixels a thread of the band backward's gather loads at a time
constexpr int kBandGatherBatch = 4;

// Geometry of one launch: R own rows per band, halo_rows scratch rows per band (forward 2 (F - 1), backward 2F),
// ext_rows the most rows of one band's level map (forward R + 2 (F - 1), backward R + 2F + 2), smem its bytes.
struct BandLaunch {
  int64_t R = 0, bands_per_image = 0, bands = 0, halo_rows = 0, ext_rows = 0;
  size_t smem = 0;
};

// rows: PSEUDOSTEREO_CUDA_BAND_ROWS when set (> 0), else 8, halved (down to 2) while the launch would have fewer
// than two bands per SM: at the training size the work per band is a few hundred holes, so more blocks, each with
// more halo, finish sooner than fewer (docs/benchmarks.md has the timings per band height). The fused kernels
// choose their own (fused_forward.cuh's fused_band_rows).
inline BandLaunch band_launch(int64_t B, int64_t H, int64_t W, int F, int64_t sms, int64_t rows, bool backward) {
  BandLaunch L;
  L.R = rows > 0 ? rows : 8;
  if (rows <= 0)
    while (L.R > 2 && B * ((H + L.R - 1) / L.R) < 2 * sms) L.R /= 2;
  L.bands_per_image = (H + L.R - 1) / L.R;
  L.bands = B * L.bands_per_image;
  L.halo_rows = backward ? 2 * F : 2 * (F - 1);
  L.ext_rows = backward ? L.R + 2 * F + 2 : L.R + L.halo_rows;
  L.smem = static_cast<size_t>((L.ext_rows * W + 15) / 16 * 16);
  return L;
}

// fill_mean's arithmetic with the neighbours read through row(yy) (a pointer to row yy of the plane) and the
// result stored at *dst: render_common.h's neighbour sum, over the count, in scalar_t.
template <typename scalar_t, typename acc_t, typename Row>
PS_HD void band_mean(const Row& row, int64_t y, int64_t x, uint32_t mask, scalar_t* dst) {
  const acc_t n = static_cast<acc_t>(popcount8(mask));
  *dst = static_cast<scalar_t>(neighbour_sum_rows<acc_t>(row, y, x, mask) / n);
}

// Band g of a launch: image b, own rows [y0, y1), level-map rows [l0, l1) (`reach` rows beyond the band on each
// side, within the image) and `side` scratch rows on each side (halo row h < side is row y0 - 1 - h, h >= side
// is row y1 + h - side).
struct Band {
  int64_t b, y0, y1, l0, l1, side;
  PS_HD Band(int64_t g, int64_t bands_per_image, int64_t R, int64_t H, int64_t reach, int64_t side_rows) {
    b = g / bands_per_image;
    y0 = (g - b * bands_per_image) * R;
    y1 = y0 + R < H ? y0 + R : H;
    l0 = y0 - reach > 0 ? y0 - reach : 0;
    l1 = y1 + reach < H ? y1 + reach : H;
    side = side_rows;
  }
  // how many rows outside the band row y lies (0 inside)
  PS_HD int64_t dist(int64_t y) const { return y < y0 ? y0 - y : (y >= y1 ? y - y1 + 1 : 0); }
  PS_HD int64_t halo(int64_t y) const { return y < y0 ? y0 - 1 - y : side + (y - y1); }
  // Row y of plane c (of C) of image b for this band, band g of its launch: in `own` ([B, C, H, W]) in the band's
  // own rows, in `scratch` ([bands, 2 * side, C, W]) in its halo rows.
  template <typename T>
  PS_HD T* row(T* own, T* scratch, int64_t g, int64_t C, int64_t c, int64_t H, int64_t W, int64_t y) const {
    return dist(y) == 0 ? own + ((b * C + c) * H + y) * W : scratch + ((g * 2 * side + halo(y)) * C + c) * W;
  }
};

// Calls body(y, x) at the listed holes of the band's level-map rows at most `reach` rows outside the band, a warp
// per row, its lanes on the row's holes.
template <typename Body>
__device__ __forceinline__ void for_each_band_hole(const Band& band, int64_t reach, const int* __restrict__ hole_list,
                                                   const int* __restrict__ hole_count, int64_t H, int64_t W,
                                                   Body body) {
  const int warps = blockDim.x / 32, warp = threadIdx.x / 32, lane = threadIdx.x & 31;
  for (int64_t y = band.l0 + warp; y < band.l1; y += warps) {
    if (band.dist(y) > reach) continue;
    const int64_t r = band.b * H + y;
    const int n = hole_count[r];
    for (int j = lane; j < n; j += 32) body(y, static_cast<int64_t>(hole_list[r * W + j]));
  }
}

// The band's level map in shared memory (row y at lev + (y - l0) * W, so that render_common.h's
// neighbours_with_level reads it as a plane of l1 - l0 rows at row y - l0): 0 (landed) everywhere, then each
// listed hole's level from the row distances hd (level_from_rows). Ends with a block barrier.
__device__ __forceinline__ void band_level_map(uint8_t* lev, const Band& band, const uint8_t* __restrict__ hd,
                                               const int* __restrict__ hole_list, const int* __restrict__ hole_count,
                                               int64_t H, int64_t W, int F) {
  const int64_t n = (band.l1 - band.l0) * W, n16 = n / 16;
  uint4* v = reinterpret_cast<uint4*>(lev);  // the dynamic shared memory is 16-byte aligned
  for (int64_t i = threadIdx.x; i < n16; i += blockDim.x) v[i] = uint4{0u, 0u, 0u, 0u};
  for (int64_t i = n16 * 16 + threadIdx.x; i < n; i += blockDim.x) lev[i] = 0;
  __syncthreads();
  const uint8_t* hdb = hd + band.b * H * W;
  for_each_band_hole(band, band.l1 - band.l0, hole_list, hole_count, H, W, [&](int64_t y, int64_t x) {
    lev[(y - band.l0) * W + x] = level_from_rows(hdb, H, W, y, x, F);
  });
  __syncthreads();
}

// simg: [bands, halo_rows, C, W] and sdisp: [bands, halo_rows, W], the halo values of each band (halo row h < F - 1
// is row y0 - 1 - h, h >= F - 1 is row y1 + h - (F - 1)); only the entries of filled holes are written and read.
template <typename img_t, typename disp_t>
__global__ void __launch_bounds__(kBandThreads)
fill_band_kernel(const bool* __restrict__ hole, const uint8_t* __restrict__ hd, img_t* out, disp_t* rdisp,
                 img_t* simg, disp_t* sdisp, const int* __restrict__ hole_list, const int* __restrict__ hole_count,
                 int64_t B, int64_t C, int64_t H, int64_t W, int F, int64_t R, int64_t bands_per_image) {
  using img_acc = at::opmath_type<img_t>;
  using disp_acc = at::opmath_type<disp_t>;
  extern __shared__ __align__(16) uint8_t band_levels[];
  const int64_t HW = H * W;
  for (int64_t g = blockIdx.x; g < B * bands_per_image; g += gridDim.x) {
    const Band band(g, bands_per_image, R, H, F - 1, F - 1);
    const int64_t b = band.b, e0 = band.l0, e1 = band.l1;
    // the values of row y: the output in the band's own rows, the scratch in its halo rows
    auto img_row = [&](int64_t c) { return [&, c](int64_t y) { return band.row(out, simg, g, C, c, H, W, y); }; };
    auto disp_row = [&](int64_t y) { return band.row(rdisp, sdisp, g, 1, 0, H, W, y); };
    band_level_map(band_levels, band, hd, hole_list, hole_count, H, W, F);

    // pass 1, from the landed neighbours (final since the splat)
    for_each_band_hole(band, F - 1, hole_list, hole_count, H, W, [&](int64_t y, int64_t x) {
      if (band_levels[(y - e0) * W + x] != 1) return;
      const uint32_t m = neighbours_landed(hole + b * HW, H, W, y, x);
      for (int64_t c = 0; c < C; ++c) {
        const img_t* plane = out + (b * C + c) * HW;
        band_mean<img_t, img_acc>([&](int64_t yy) { return plane + yy * W; }, y, x, m, img_row(c)(y) + x);
      }
      const disp_t* dplane = rdisp + b * HW;
      band_mean<disp_t, disp_acc>([&](int64_t yy) { return dplane + yy * W; }, y, x, m, disp_row(y) + x);
    });
    // passes 2..F, from the level-(k-1) holes of the previous pass
    for (int k = 2; k <= F; ++k) {
      __syncthreads();
      for_each_band_hole(band, F - k, hole_list, hole_count, H, W, [&](int64_t y, int64_t x) {
        if (band_levels[(y - e0) * W + x] != k) return;
        const uint32_t m = neighbours_with_level(band_levels, e1 - e0, W, y - e0, x, static_cast<uint8_t>(k - 1));
        for (int64_t c = 0; c < C; ++c) {
          const auto row = img_row(c);
          band_mean<img_t, img_acc>(row, y, x, m, row(y) + x);
        }
        band_mean<disp_t, disp_acc>(disp_row, y, x, m, disp_row(y) + x);
      });
    }
    __syncthreads();  // the next band rewrites the level map
  }
}

// The band backward (PSEUDOSTEREO_CUDA_FILL=band): the term backward's passes (render_common.h's
// fill_backward_term, k = F..1) and its gather (gather_backward_term_pixel) in one launch after row_list_kernel,
// a block per band of R rows. A source pixel of the band gathers its target's gradient and the terms of the
// target's level-1 neighbours, up to one row outside the band; a level-k term sums the level-(k+1) terms around
// it, one row further out. So the block computes the terms of the holes up to F rows outside (a hole e rows out
// only if its level is at least e), those of its own rows into `term` and `term_d` (which only this block
// writes), those of the halo rows into its scratch, and keeps the levels of one row more on each side (a term
// counts its level-(k-1) neighbours). Between the passes and before the gather, a block barrier.
// sterm: [bands, 2F, C, W], sterm_d: [bands, 2F, W] (halo row h < F is row y0 - 1 - h, h >= F is row y1 + h - F).
template <typename img_t, typename disp_t>
__global__ void __launch_bounds__(kBandThreads)
fill_band_backward_kernel(const img_t* __restrict__ grad, const disp_t* __restrict__ grad_d,
                          const disp_t* __restrict__ disp, const bool* __restrict__ valid,
                          const uint8_t* __restrict__ hd, const int* __restrict__ hole_list,
                          const int* __restrict__ hole_count, at::opmath_type<img_t>* term,
                          at::opmath_type<disp_t>* term_d, at::opmath_type<img_t>* sterm,
                          at::opmath_type<disp_t>* sterm_d, img_t* __restrict__ gimg, disp_t* __restrict__ gdisp,
                          int64_t B, int64_t C, int64_t H, int64_t W, int F, int64_t R, int64_t bands_per_image,
                          float baseline) {
  using img_acc = at::opmath_type<img_t>;
  using disp_acc = at::opmath_type<disp_t>;
  extern __shared__ __align__(16) uint8_t band_levels[];
  const int64_t HW = H * W;
  for (int64_t g = blockIdx.x; g < B * bands_per_image; g += gridDim.x) {
    // the level map's rows: the term rows [y0 - F, y1 + F) and one more on each side
    const Band band(g, bands_per_image, R, H, F + 1, F);
    const int64_t b = band.b, l0 = band.l0, l1 = band.l1, y0 = band.y0, y1 = band.y1;
    // the terms of row y: `term` in the band's own rows, the scratch in its halo rows
    auto img_terms = [&](int64_t c) { return [&, c](int64_t y) { return band.row(term, sterm, g, C, c, H, W, y); }; };
    auto disp_terms = [&](int64_t y) { return band.row(term_d, sterm_d, g, 1, 0, H, W, y); };
    const uint8_t* lev = band_levels;
    auto level_at = [&](int64_t y, int64_t x) -> uint8_t { return lev[(y - l0) * W + x]; };
    band_level_map(band_levels, band, hd, hole_list, hole_count, H, W, F);

    // passes k = F..1: a level-k hole at most k rows out stores its term, (its gradient + the level-(k+1) terms
    // around it) / its number of level-(k-1) neighbours, as fill_backward_term
    for (int k = F; k >= 1; --k) {
      if (k < F) __syncthreads();
      for_each_band_hole(band, k, hole_list, hole_count, H, W, [&](int64_t y, int64_t x) {
        if (level_at(y, x) != k) return;
        const uint32_t below = neighbours_with_level(lev, l1 - l0, W, y - l0, x, static_cast<uint8_t>(k - 1));
        const uint32_t above =
            k < F ? neighbours_with_level(lev, l1 - l0, W, y - l0, x, static_cast<uint8_t>(k + 1)) : 0u;
        const int64_t p = y * W + x;
        {
          const img_acc w = img_acc(1) / static_cast<img_acc>(popcount8(below));
          for (int64_t c = 0; c < C; ++c) {
            const auto rows = img_terms(c);
            img_acc v = static_cast<img_acc>(grad[(b * C + c) * HW + p]);
            if (above != 0u) v += neighbour_sum_rows<img_acc>(rows, y, x, above);
            rows(y)[x] = v * w;
          }
        }
        const disp_acc w = disp_acc(1) / static_cast<disp_acc>(popcount8(below));
        disp_acc v = static_cast<disp_acc>(grad_d[b * HW + p]);
        if (above != 0u) v += neighbour_sum_rows<disp_acc>(disp_terms, y, x, above);
        disp_terms(y)[x] = v * w;
      });
    }
    __syncthreads();

    // the gather over the band's own source pixels, as gather_backward_term_pixel, kBandGatherBatch pixels a
    // thread at a time (x, x + blockDim.x, ...: each a coalesced row segment), their loads issued before any is
    // used: at two blocks per SM (the kernel's registers allow no more), one pixel at a time would leave a thread
    // waiting on memory two to three times per pixel (its disparity, then its target's gradient), far fewer bytes
    // in flight than the bandwidth needs (docs/benchmarks.md, "The band gather, batched")
    constexpr int K = kBandGatherBatch;
    const int64_t step = blockDim.x;
    for (int64_t y = y0; y < y1; ++y)
      for (int64_t x0 = threadIdx.x; x0 < W; x0 += K * step) {
        int64_t t[K];  // slot k is pixel x0 + k * step: its target column (-1: did not win), ...
        bool fallback[K];  // ... whether its own target pixel stayed unfilled, ...
        uint32_t m[K];  // ... and its target's level-1 neighbours
        bool vk[K];
        float dk[K];
#pragma unroll
        for (int k = 0; k < K; ++k) {
          const int64_t x = x0 + k * step;
          vk[k] = x < W && valid[b * HW + y * W + x];
          dk[k] = x < W ? static_cast<float>(disp[b * HW + y * W + x]) : 0.f;
        }
#pragma unroll
        for (int k = 0; k < K; ++k) {
          const int64_t x = x0 + k * step;
          t[k] = vk[k] ? target_column(x, baseline, dk[k], W) : -1;
          fallback[k] = x < W && level_at(y, x) == kUnfilled;
          m[k] = t[k] >= 0 ? neighbours_with_level(lev, l1 - l0, W, y - l0, t[k], 1) : 0u;
        }
        // one plane: g and dst its row y of the output gradient and of the input gradient, terms(yy) its terms'
        // row yy; `zero` gives the accumulation type
        auto gather_plane = [&](auto zero, const auto* g, auto* dst, const auto& terms) {
          using acc_t = decltype(zero);
          acc_t gq[K], gp[K];
#pragma unroll
          for (int k = 0; k < K; ++k) {
            gq[k] = t[k] >= 0 ? static_cast<acc_t>(g[t[k]]) : zero;
            gp[k] = fallback[k] ? static_cast<acc_t>(g[x0 + k * step]) : zero;
          }
#pragma unroll
          for (int k = 0; k < K; ++k)
            if (x0 + k * step < W) {
              const acc_t eq = m[k] != 0u ? neighbour_sum_rows<acc_t>(terms, y, t[k], m[k]) : zero;
              dst[x0 + k * step] = static_cast<std::remove_pointer_t<decltype(dst)>>(
                  gather_sum(t[k] >= 0, gq[k], m[k] != 0u, eq, fallback[k], gp[k]));
            }
        };
        for (int64_t c = 0; c < C; ++c)
          gather_plane(img_acc(0), grad + (b * C + c) * HW + y * W, gimg + (b * C + c) * HW + y * W, img_terms(c));
        gather_plane(disp_acc(0), grad_d + b * HW + y * W, gdisp + b * HW + y * W, disp_terms);
      }
    __syncthreads();  // the next band rewrites the level map
  }
}

}  // namespace pseudostereo
