// Per-row hole lists of the term mode (launch.cuh): row r of the B*H image rows has hole_count[r] hole columns
// in hole_list[r * W ...]. The splat (render_kernel.cu) and row_list_kernel (render_backward_kernel.cu) write
// them; the passes walk them with one warp per row, so they touch no landed pixel and divide one index per row.
#pragma once

#include <cstdint>

#include "cuda/launch.cuh"

namespace pseudostereo {

// Blocks of kThreads for one warp per row.
inline int64_t blocks_for_rows(int64_t rows) { return blocks_for(rows * 32); }

// Calls body(b, y, x) at every listed hole, the lanes of a warp on the holes of one row (in list order, 32 at a
// time); a kernel launched with blocks_for_rows(rows) blocks of a multiple of 32 threads.
template <typename Body>
__device__ __forceinline__ void for_each_listed_hole(const int* __restrict__ hole_list,
                                                     const int* __restrict__ hole_count, int64_t rows, int64_t H,
                                                     int64_t W, Body body) {
  const int warps_per_block = blockDim.x / 32, lane = threadIdx.x & 31;
  for (int64_t r = blockIdx.x * int64_t(warps_per_block) + threadIdx.x / 32; r < rows;
       r += int64_t(gridDim.x) * warps_per_block) {
    const int n = hole_count[r];
    if (n == 0) continue;
    const int64_t b = r / H, y = r - b * H;
    for (int j = lane; j < n; j += 32) body(b, y, static_cast<int64_t>(hole_list[r * W + j]));
  }
}

}  // namespace pseudostereo
