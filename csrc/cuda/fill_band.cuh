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

#include "render_common.h"

namespace pseudostereo {

// The band fill serves fill_iters 1 .. kBandMaxFill (the halo grows with it; larger fill_iters use the term
// mode's per-pass kernels).
constexpr int kBandMaxFill = 8;
constexpr int kBandThreads = 256;

// Geometry of one launch: R own rows per band, halo_rows = 2 (F - 1) scratch rows per band, ext_rows = R +
// halo_rows the most rows of one band's level map, smem its bytes.
struct BandLaunch {
  int64_t R = 0, bands_per_image = 0, bands = 0, halo_rows = 0, ext_rows = 0;
  size_t smem = 0;
};

// rows: PSEUDOSTEREO_CUDA_BAND_ROWS when set (> 0), else 8, halved (down to 2) while the launch would have fewer
// than two bands per SM: at the training size the work per band is a few hundred holes, so more blocks, each with
// more halo, finish sooner than fewer (a guess to be timed: docs/benchmarks.md).
inline BandLaunch band_launch(int64_t B, int64_t H, int64_t W, int F, int64_t sms, int64_t rows) {
  BandLaunch L;
  L.R = rows > 0 ? rows : 8;
  if (rows <= 0)
    while (L.R > 2 && B * ((H + L.R - 1) / L.R) < 2 * sms) L.R /= 2;
  L.bands_per_image = (H + L.R - 1) / L.R;
  L.bands = B * L.bands_per_image;
  L.halo_rows = 2 * (F - 1);
  L.ext_rows = L.R + L.halo_rows;
  L.smem = static_cast<size_t>((L.ext_rows * W + 15) / 16 * 16);
  return L;
}

// Bit i set when neighbour i of (y, x) lies in the extended rows [e0, e1) and the columns [0, W) and has level
// `want` in the band's level map (row y - e0 at lev + (y - e0) * W).
PS_HD uint32_t band_neighbours_with_level(const uint8_t* lev, int64_t e0, int64_t e1, int64_t W, int64_t y,
                                          int64_t x, uint8_t want) {
  uint32_t mask = 0;
  PS_UNROLL
  for (int i = 0; i < 8; ++i) {
    const int64_t yy = y + nb_dy(i), xx = x + nb_dx(i);
    if (yy >= e0 && yy < e1 && xx >= 0 && xx < W && lev[(yy - e0) * W + xx] == want) mask |= (1u << i);
  }
  return mask;
}

// fill_mean's arithmetic with the neighbours read through row(yy) (a pointer to row yy of the plane) and the
// result stored at *dst: the sum in acc_t in neighbour order, over the count, in scalar_t.
template <typename scalar_t, typename acc_t, typename Row>
PS_HD void band_mean(const Row& row, int64_t y, int64_t x, uint32_t mask, scalar_t* dst) {
  const acc_t n = static_cast<acc_t>(popcount8(mask));
  acc_t s = acc_t(0);
  PS_UNROLL
  for (int i = 0; i < 8; ++i)
    if ((mask >> i) & 1u) s += static_cast<acc_t>(row(y + nb_dy(i))[x + nb_dx(i)]);
  *dst = static_cast<scalar_t>(s / n);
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
  const int64_t HW = H * W, HR = 2 * (F - 1);
  const int warps = blockDim.x / 32, warp = threadIdx.x / 32, lane = threadIdx.x & 31;
  for (int64_t g = blockIdx.x; g < B * bands_per_image; g += gridDim.x) {
    const int64_t b = g / bands_per_image, y0 = (g - b * bands_per_image) * R;
    const int64_t y1 = y0 + R < H ? y0 + R : H;
    const int64_t e0 = y0 - (F - 1) > 0 ? y0 - (F - 1) : 0, e1 = y1 + (F - 1) < H ? y1 + (F - 1) : H;
    const int64_t ext = e1 - e0;
    // rows outside the band: how far out (0 inside), and their scratch row
    auto dist = [&](int64_t y) -> int64_t { return y < y0 ? y0 - y : (y >= y1 ? y - y1 + 1 : 0); };
    auto halo = [&](int64_t y) -> int64_t { return y < y0 ? y0 - 1 - y : (F - 1) + (y - y1); };
    auto img_row = [&](int64_t c) {
      return [&, c](int64_t y) -> img_t* {
        return dist(y) == 0 ? out + (b * C + c) * HW + y * W : simg + ((g * HR + halo(y)) * C + c) * W;
      };
    };
    auto disp_row = [&](int64_t y) -> disp_t* {
      return dist(y) == 0 ? rdisp + b * HW + y * W : sdisp + (g * HR + halo(y)) * W;
    };
    // calls body(y, x) at the listed holes of the extended rows at most `reach` rows outside the band, a warp per
    // row, its lanes on the row's holes
    auto for_each_hole = [&](int64_t reach, auto body) {
      for (int64_t y = e0 + warp; y < e1; y += warps) {
        if (dist(y) > reach) continue;
        const int64_t r = b * H + y;
        const int n = hole_count[r];
        for (int j = lane; j < n; j += 32) body(y, static_cast<int64_t>(hole_list[r * W + j]));
      }
    };

    // the level map: 0 (landed) everywhere, then each hole's level
    {
      uint4* v = reinterpret_cast<uint4*>(band_levels);
      const int64_t n16 = ext * W / 16;
      for (int64_t i = threadIdx.x; i < n16; i += blockDim.x) v[i] = uint4{0u, 0u, 0u, 0u};
      for (int64_t i = n16 * 16 + threadIdx.x; i < ext * W; i += blockDim.x) band_levels[i] = 0;
    }
    __syncthreads();
    for_each_hole(F - 1, [&](int64_t y, int64_t x) {
      band_levels[(y - e0) * W + x] = level_from_rows(hd + b * HW, H, W, y, x, F);
    });
    __syncthreads();

    // pass 1, from the landed neighbours (final since the splat)
    for_each_hole(F - 1, [&](int64_t y, int64_t x) {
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
      for_each_hole(F - k, [&](int64_t y, int64_t x) {
        if (band_levels[(y - e0) * W + x] != k) return;
        const uint32_t m = band_neighbours_with_level(band_levels, e0, e1, W, y, x, static_cast<uint8_t>(k - 1));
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

}  // namespace pseudostereo
