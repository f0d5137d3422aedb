// Per-row hole lists of the term mode (launch.cuh): row r of the B*H image rows has hole_count[r] hole columns
// in hole_list[r * W ...]. The splat (render_kernel.cu) and row_list_kernel (render_backward_kernel.cu) write
// them; the passes walk them with one warp per row, so they touch no landed pixel and divide one index per row.
// Everything here but the splat also compiles for the host (tests/emulated_cuda), where it runs as one block.
#pragma once

#include <ATen/ATen.h>
#include <ATen/OpMathType.h>

#include <cstdint>
#include <limits>

#include "cuda/launch.cuh"
#include "render_common.h"

namespace pseudostereo {

// Blocks of kThreads for one warp per row.
inline int64_t blocks_for_rows(int64_t rows) { return blocks_for(rows * 32); }

// Uninitialised lists for `rows` rows of W columns (int32 columns, at most W per row) on the device of `like`;
// the kernel that lists the holes writes every count and every entry that is read.
struct HoleLists {
  at::Tensor list, count;
};
inline HoleLists empty_hole_lists(int64_t rows, int64_t W, const at::Tensor& like, const char* op) {
  TORCH_CHECK(W <= std::numeric_limits<int>::max(), op, ": W = ", W, " is too large for the hole lists");
  return {at::empty({rows * W}, like.options().dtype(at::kInt)), at::empty({rows}, like.options().dtype(at::kInt))};
}

// Calls body(r, lane) for the rows r of one warp, every lane of the warp on the same row (so the body may use
// full-warp ballots); a kernel launched with blocks_for_rows(rows) blocks of a multiple of 32 threads.
template <typename Body>
__device__ __forceinline__ void for_each_row_of_warp(int64_t rows, Body body) {
  const int warps_per_block = blockDim.x / 32, lane = threadIdx.x & 31;
  for (int64_t r = blockIdx.x * int64_t(warps_per_block) + threadIdx.x / 32; r < rows;
       r += int64_t(gridDim.x) * warps_per_block)
    body(r, lane);
}

// Calls body(b, y, x) at every listed hole, the lanes of a warp on the holes of one row (in list order, 32 at a
// time).
template <typename Body>
__device__ __forceinline__ void for_each_listed_hole(const int* __restrict__ hole_list,
                                                     const int* __restrict__ hole_count, int64_t rows, int64_t H,
                                                     int64_t W, Body body) {
  for_each_row_of_warp(rows, [&](int64_t r, int lane) {
    const int n = hole_count[r];
    if (n == 0) return;
    const int64_t b = r / H, y = r - b * H;
    for (int j = lane; j < n; j += 32) body(b, y, static_cast<int64_t>(hole_list[r * W + j]));
  });
}

// The levels of term mode, in two separable steps (render_common.h's row_distance and level_from_rows) with
// independent loads, where level_kernel's ring scan tests each of up to (2F + 1)^2 - 1 bytes before the next; and
// only at holes, from per-row hole lists. One warp per row: list_row_holes lists the row's holes (column indices,
// in increasing order), writes their row distances (0 at landed pixels) and level 0 at landed pixels;
// list_hole_levels then gives each listed hole its level.
__device__ __forceinline__ void list_row_holes(const bool* __restrict__ hole, uint8_t* __restrict__ hd,
                                               uint8_t* __restrict__ level, int* __restrict__ hole_list,
                                               int* __restrict__ hole_count, int64_t rows, int64_t W, int F) {
  for_each_row_of_warp(rows, [&](int64_t r, int lane) {
    const bool* hrow = hole + r * W;
    int n = 0;
    for (int64_t x0 = 0; x0 < W; x0 += 32) {
      const int64_t x = x0 + lane;
      const bool h = x < W && hrow[x];
      const unsigned ballot = __ballot_sync(0xffffffffu, h);
      if (h) hole_list[r * W + n + __popc(ballot & ((1u << lane) - 1u))] = static_cast<int>(x);
      n += __popc(ballot);
      if (x < W) {
        hd[r * W + x] = h ? row_distance(hrow, W, 0, x, F) : uint8_t(0);
        if (!h && level != nullptr) level[r * W + x] = 0;  // the band backward keeps its levels in the block
      }
    }
    if (lane == 0) hole_count[r] = n;
  });
}

__device__ __forceinline__ void list_hole_levels(const uint8_t* __restrict__ hd, uint8_t* __restrict__ level,
                                                 const int* __restrict__ hole_list,
                                                 const int* __restrict__ hole_count, int64_t rows, int64_t H,
                                                 int64_t W, int F) {
  for_each_listed_hole(hole_list, hole_count, rows, H, W, [&](int64_t b, int64_t y, int64_t x) {
    level[(b * H + y) * W + x] = level_from_rows(hd + b * H * W, H, W, y, x, F);
  });
}

// The term forward's fill (PSEUDOSTEREO_CUDA_FILL=term) over the splat's per-row hole lists, one warp per image
// row, its lanes on the row's holes, so no pass reads the level map of landed pixels or divides flat indices. As in
// the CPU kernel, the levels come first and each pass visits only its own level's holes: the splat starts every
// hole as its source pixel (what it keeps when its level is beyond F) and writes the row distances hd; then
// fill_list_levels_kernel gives each listed hole its level and fills the level-1 holes from their landed
// neighbours (final since the splat; read through the hole mask, which nothing writes here), and
// fill_list_pass_kernel (k = 2..F) fills the level-k holes from their level-(k-1) neighbours, final since pass
// k - 1. No pass reads a byte or a value that the same pass writes.
template <typename img_t, typename disp_t>
__global__ void fill_list_levels_kernel(const bool* __restrict__ hole, const uint8_t* __restrict__ hd, img_t* out,
                                        disp_t* rdisp, uint8_t* __restrict__ level,
                                        const int* __restrict__ hole_list, const int* __restrict__ hole_count,
                                        int64_t rows, int64_t C, int64_t H, int64_t W, int F) {
  const int64_t HW = H * W;
  for_each_listed_hole(hole_list, hole_count, rows, H, W, [&](int64_t b, int64_t y, int64_t x) {
    const int64_t p = y * W + x;
    const uint8_t lv = level_from_rows(hd + b * HW, H, W, y, x, F);
    level[b * HW + p] = lv;
    if (lv != 1) return;
    const uint32_t m = neighbours_landed(hole + b * HW, H, W, y, x);
    fill_mean<img_t, at::opmath_type<img_t>>(out + b * C * HW, C, HW, W, p, m);
    fill_mean<disp_t, at::opmath_type<disp_t>>(rdisp + b * HW, 1, HW, W, p, m);
  });
}

// Pass k >= 2 of the term forward. A level-k pixel's neighbours have levels k - 1, k or above (chessboard
// distances of neighbours differ by at most 1), so its neighbours of level k - 1 are those below k, the CPU
// kernel's neighbours_below.
template <typename img_t, typename disp_t>
__global__ void fill_list_pass_kernel(img_t* out, disp_t* rdisp, const uint8_t* __restrict__ level,
                                      const int* __restrict__ hole_list, const int* __restrict__ hole_count,
                                      int64_t rows, int64_t C, int64_t H, int64_t W, int k) {
  const int64_t HW = H * W;
  for_each_listed_hole(hole_list, hole_count, rows, H, W, [&](int64_t b, int64_t y, int64_t x) {
    const uint8_t* lev = level + b * HW;
    const int64_t p = y * W + x;
    if (lev[p] != k) return;
    const uint32_t m = neighbours_with_level(lev, H, W, y, x, static_cast<uint8_t>(k - 1));
    fill_mean<img_t, at::opmath_type<img_t>>(out + b * C * HW, C, HW, W, p, m);
    fill_mean<disp_t, at::opmath_type<disp_t>>(rdisp + b * HW, 1, HW, W, p, m);
  });
}

// Pass k of the transposed filling in term form (PSEUDOSTEREO_CUDA_FILL=term; render_common.h's fill_backward_term):
// only the level-k pixels work, each storing its own term once; they are holes, so a warp per row walks the row's
// hole list.
template <typename img_t, typename disp_t>
__global__ void fill_backward_term_list_kernel(const img_t* __restrict__ grad, const disp_t* __restrict__ grad_d,
                                               at::opmath_type<img_t>* term, at::opmath_type<disp_t>* term_d,
                                               const uint8_t* __restrict__ level, const int* __restrict__ hole_list,
                                               const int* __restrict__ hole_count, int64_t rows, int64_t C, int64_t H,
                                               int64_t W, int k, int F) {
  const int64_t HW = H * W;
  for_each_listed_hole(hole_list, hole_count, rows, H, W, [&](int64_t b, int64_t y, int64_t x) {
    const uint8_t* lev = level + b * HW;
    if (lev[y * W + x] != k) return;
    fill_backward_term<img_t, at::opmath_type<img_t>>(grad + b * C * HW, term + b * C * HW, C, HW, lev, H, W, y, x,
                                                      k, F);
    fill_backward_term<disp_t, at::opmath_type<disp_t>>(grad_d + b * HW, term_d + b * HW, 1, HW, lev, H, W, y, x, k,
                                                        F);
  });
}

}  // namespace pseudostereo
