// The forward splat of the CUDA render op: splat_rows_kernel (render_kernel.cu launches it; what it writes is
// described there, step 1). In its own header, free of ATen's CUDA headers, so that it also compiles for the host:
// tests/test_cuda_tiles_emulated.py runs it as one emulated block (tests/emulated_cuda/shim.h), z-buffer atomics,
// ballots and the term mode's hole lists included, and compares it with the CPU kernel.
#pragma once

#include <cstdint>

#include "render_common.h"

// A block-scope __shared__ variable; the host emulation defines it as `static` (one copy for its one block).
#ifndef PS_BLOCK_SHARED
#define PS_BLOCK_SHARED __shared__
#endif

namespace pseudostereo {

// splat_rows_kernel's dynamic shared memory: the row's keys (when keys_in_smem) and its won bits
inline size_t splat_smem_bytes(int64_t W, bool keys_in_smem) {
  return (keys_in_smem ? static_cast<size_t>(W) * sizeof(unsigned long long) : 0) +
         static_cast<size_t>((W + 31) / 32) * sizeof(uint32_t);
}

template <typename img_t, typename disp_t>
__global__ void splat_rows_kernel(const img_t* __restrict__ image, const disp_t* __restrict__ disp,
                                  img_t* __restrict__ out, disp_t* __restrict__ rdisp, bool* __restrict__ hole,
                                  bool* __restrict__ valid, uint8_t* __restrict__ level,
                                  unsigned long long* __restrict__ gkeys, int* __restrict__ hole_list,
                                  int* __restrict__ hole_count, uint8_t* __restrict__ hd, int64_t rows, int64_t C,
                                  int64_t H, int64_t W, float baseline, bool write_holes, int F) {
  extern __shared__ unsigned long long smem_keys[];
  PS_BLOCK_SHARED int row_holes;  // hole_list: the entries of this row so far
  const int64_t HW = H * W;
  const int lane = threadIdx.x & 31;
  // the row's won bits (splat_smem_bytes), after the keys when they are in shared memory: bit x of word x / 32 is
  // set when source x won its target, which makes it valid
  uint32_t* const won = reinterpret_cast<uint32_t*>(gkeys ? smem_keys : smem_keys + W);
  for (int64_t r = blockIdx.x; r < rows; r += gridDim.x) {
    unsigned long long* keys = gkeys ? gkeys + r * W : smem_keys;
    const int64_t b = r / H, y = r - b * H;
    const disp_t* drow = disp + r * W;
    for (int64_t t = threadIdx.x; t < W; t += blockDim.x) keys[t] = 0ull;
    for (int64_t w = threadIdx.x; w < (W + 31) / 32; w += blockDim.x) won[w] = 0u;
    if (threadIdx.x == 0) row_holes = 0;
    __syncthreads();
    for (int64_t x = threadIdx.x; x < W; x += blockDim.x) {
      const float d = static_cast<float>(drow[x]);
      const int64_t t = target_column(x, baseline, d, W);
      if (t >= 0) atomicMax(keys + t, static_cast<unsigned long long>(zkey(d, x)));
    }
    __syncthreads();
    const img_t* irow = image + b * C * HW + y * W;
    img_t* orow = out + b * C * HW + y * W;
    // blockDim.x is a multiple of 32, so every lane of a warp runs the same iterations (the ballot's full mask)
    for (int64_t t0 = 0; t0 < W; t0 += blockDim.x) {
      const int64_t t = t0 + threadIdx.x;
      const unsigned long long key = t < W ? keys[t] : 1ull;
      if (hole_list) {  // append the row's holes, in any order (the passes' results do not depend on it)
        const unsigned ballot = __ballot_sync(0xffffffffu, key == 0ull);
        int base = 0;
        if (lane == 0 && ballot != 0u) base = atomicAdd(&row_holes, __popc(ballot));
        base = __shfl_sync(0xffffffffu, base, 0);
        if (key == 0ull) hole_list[r * W + base + __popc(ballot & ((1u << lane) - 1u))] = static_cast<int>(t);
      }
      if (t >= W) continue;
      if (key == 0ull) {
        hole[r * W + t] = true;
        if (level) level[r * W + t] = kUnfilled;
        if (hd) hd[r * W + t] = row_distance_if([keys](int64_t i) { return keys[i] == 0ull; }, W, t, F);
        if (!write_holes) continue;  // the bits fill writes every hole
        if (hd) {  // term mode: the source pixel at its own place, what a hole keeps if no pass reaches it
          rdisp[r * W + t] = drow[t];
          for (int64_t c = 0; c < C; ++c) orow[c * HW + t] = irow[c * HW + t];
        } else {
          rdisp[r * W + t] = disp_t(0);
          for (int64_t c = 0; c < C; ++c) orow[c * HW + t] = img_t(0);
        }
      } else {
        const int64_t xs = key_source(key);
        atomicOr(won + (xs >> 5), 1u << (xs & 31));  // a source lands at one target, so it wins at most once
        hole[r * W + t] = false;
        if (level) level[r * W + t] = 0;
        if (hd) hd[r * W + t] = 0;
        rdisp[r * W + t] = drow[xs];
        for (int64_t c = 0; c < C; ++c) orow[c * HW + t] = irow[c * HW + xs];
      }
    }
    __syncthreads();
    // valid: the source landed and its key is its target's (keys are unique), which is its won bit
    for (int64_t x = threadIdx.x; x < W; x += blockDim.x) valid[r * W + x] = ((won[x >> 5] >> (x & 31)) & 1u) != 0u;
    __syncthreads();  // the next row reuses the keys and won bits (and row_holes, reset by thread 0 after this)
    if (hole_list && threadIdx.x == 0) hole_count[r] = row_holes;
  }
}

}  // namespace pseudostereo
