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

// landed_out (the split forward's splat at wide rows, render_kernel.cu's render_split; fill_iters > 0): each row's
// landed mask, ceil(W / 32) words a row ([B, H, ceil(W / 32)]; bit x of word x / 32 set where a source landed at
// column x, bits from W on 0), what render_fused_kernel<..., true> writes, and the holes start as their source
// pixels, as in the term mode.
// kBatch: the columns a thread handles at once (splat_rows_kernel_for's choice). kSplatRowsBatch, all of a
// 2048-column row with 256 threads, for rows wider than kSplatRowsBatchWidth: on an H200 (2026-12-24,
// docs/benchmarks.md, "The split forward's row splat") it took the term forward at 16x3x1024x2048 from 882.9 to
// 816.6 us (the splat 568 -> 512 us) and 4 columns 837.2; at W = 512 it was 1.22x slower than 1 (93.9 against
// 77.0 us at 8x3x256x512: 72 registers a thread against 40 leave half the blocks an SM, for 2 columns a thread).
// Launched with at most kSplatRowsMaxThreads threads a block (render_kernel.cu: min(kThreads, W rounded up to 32)),
// the 8-column instance bounded to 4 blocks an SM (64 registers a thread, no spills, sm_90), the 1-column one to 6
// (36, as without a bound): with the bound the 8-column forward took 0.912x its time at 16x3x1024x2048 on an H200
// (519.1 against 569.3 us under auto), 0.918x at 4x3x1024x2048, 0.976x at 2x3x375x1242 (docs/benchmarks.md, "The
// split forward's row splat").
constexpr int kSplatRowsBatch = 8;
constexpr int64_t kSplatRowsBatchWidth = 1024;
constexpr int kSplatRowsMaxThreads = 256;

template <typename img_t, typename disp_t, int kBatch>
__global__ void __launch_bounds__(kSplatRowsMaxThreads, kBatch > 1 ? 4 : 6)
splat_rows_kernel(const img_t* __restrict__ image, const disp_t* __restrict__ disp,
                  img_t* __restrict__ out, disp_t* __restrict__ rdisp, bool* __restrict__ hole,
                  bool* __restrict__ valid, uint8_t* __restrict__ level,
                  unsigned long long* __restrict__ gkeys, int* __restrict__ hole_list,
                  int* __restrict__ hole_count, uint8_t* __restrict__ hd, int64_t rows, int64_t C,
                  int64_t H, int64_t W, float baseline, bool write_holes, int F,
                  uint32_t* __restrict__ landed_out) {
  extern __shared__ unsigned long long smem_keys[];
  PS_BLOCK_SHARED int row_holes;  // hole_list: the entries of this row so far
  const int64_t HW = H * W;
  const int lane = threadIdx.x & 31;
  // the row's won bits (splat_smem_bytes), after the keys when they are in shared memory: bit x of word x / 32 is
  // set when source x won its target, which makes it valid
  uint32_t* const won = reinterpret_cast<uint32_t*>(gkeys ? smem_keys : smem_keys + W);
  // the split forward's fill (landed_out set) waits for this launch's end before it reads anything
  if (landed_out != nullptr) pdl_launch_dependents();
  for (int64_t r = blockIdx.x; r < rows; r += gridDim.x) {
    unsigned long long* keys = gkeys ? gkeys + r * W : smem_keys;
    const int64_t b = r / H, y = r - b * H;
    const disp_t* drow = disp + r * W;
    for (int64_t t = threadIdx.x; t < W; t += blockDim.x) keys[t] = 0ull;
    for (int64_t w = threadIdx.x; w < (W + 31) / 32; w += blockDim.x) won[w] = 0u;
    if (threadIdx.x == 0) row_holes = 0;
    __syncthreads();
    // a thread's columns in batches of kBatch, each batch's global loads issued before their atomics or
    // stores, so that a thread keeps several loads in flight (one at a time, their latency is the kernel's time)
    for (int64_t x0 = threadIdx.x; x0 < W; x0 += static_cast<int64_t>(blockDim.x) * kBatch) {
      float d[kBatch];
      PS_UNROLL
      for (int i = 0; i < kBatch; ++i) {
        const int64_t x = x0 + static_cast<int64_t>(i) * blockDim.x;
        d[i] = x < W ? static_cast<float>(drow[x]) : 0.f;
      }
      PS_UNROLL
      for (int i = 0; i < kBatch; ++i) {
        const int64_t x = x0 + static_cast<int64_t>(i) * blockDim.x;
        const int64_t t = x < W ? target_column(x, baseline, d[i], W) : -1;
        if (t >= 0) atomicMax(keys + t, static_cast<unsigned long long>(zkey(d[i], x)));
      }
    }
    __syncthreads();
    const img_t* irow = image + b * C * HW + y * W;
    img_t* orow = out + b * C * HW + y * W;
    // a hole takes its source pixel (term, split: what it keeps if no pass reaches it) or 0 (the per-pass
    // variants), or is left to the fill (!write_holes: the bits fill writes every hole)
    const bool hole_source = hd != nullptr || landed_out != nullptr;
    // blockDim.x is a multiple of 32, so every lane of a warp runs the same iterations (the ballots' full mask)
    const int64_t step = blockDim.x;
    for (int64_t t00 = 0; t00 < W; t00 += step * kBatch) {
      // the column whose values target i takes (its winner, or itself), -1 for 0, -2 for nothing to write
      int64_t from[kBatch];
      PS_UNROLL
      for (int i = 0; i < kBatch; ++i) {
        const int64_t t = t00 + i * step + threadIdx.x;
        const unsigned long long key = t < W ? keys[t] : 1ull;
        if (landed_out) {  // the split fill's landed mask: a warp's 32 targets are one word (t00 + i * step is a
                           // multiple of 32)
          const unsigned ballot = __ballot_sync(0xffffffffu, t < W && key != 0ull);
          if (lane == 0 && t < W) landed_out[r * ((W + 31) / 32) + t / 32] = ballot;
        }
        if (hole_list) {  // append the row's holes, in any order (the passes' results do not depend on it)
          const unsigned ballot = __ballot_sync(0xffffffffu, key == 0ull);
          int base = 0;
          if (lane == 0 && ballot != 0u) base = atomicAdd(&row_holes, __popc(ballot));
          base = __shfl_sync(0xffffffffu, base, 0);
          if (key == 0ull) hole_list[r * W + base + __popc(ballot & ((1u << lane) - 1u))] = static_cast<int>(t);
        }
        from[i] = -2;
        if (t >= W) continue;
        if (key == 0ull) {
          hole[r * W + t] = true;
          if (level) level[r * W + t] = kUnfilled;
          if (hd) hd[r * W + t] = row_distance_if([keys](int64_t j) { return keys[j] == 0ull; }, W, t, F);
          if (write_holes) from[i] = hole_source ? t : -1;
        } else {
          const int64_t xs = key_source(key);
          atomicOr(won + (xs >> 5), 1u << (xs & 31));  // a source lands at one target, so it wins at most once
          hole[r * W + t] = false;
          if (level) level[r * W + t] = 0;
          if (hd) hd[r * W + t] = 0;
          from[i] = xs;
        }
      }
      disp_t dv[kBatch];
      PS_UNROLL
      for (int i = 0; i < kBatch; ++i) dv[i] = from[i] >= 0 ? drow[from[i]] : disp_t(0);
      PS_UNROLL
      for (int i = 0; i < kBatch; ++i)
        if (from[i] >= -1) rdisp[r * W + t00 + i * step + threadIdx.x] = dv[i];
      for (int64_t c = 0; c < C; ++c) {
        img_t v[kBatch];
        PS_UNROLL
        for (int i = 0; i < kBatch; ++i) v[i] = from[i] >= 0 ? irow[c * HW + from[i]] : img_t(0);
        PS_UNROLL
        for (int i = 0; i < kBatch; ++i)
          if (from[i] >= -1) orow[c * HW + t00 + i * step + threadIdx.x] = v[i];
      }
    }
    __syncthreads();
    // valid: the source landed and its key is its target's (keys are unique), which is its won bit
    for (int64_t x = threadIdx.x; x < W; x += blockDim.x) valid[r * W + x] = ((won[x >> 5] >> (x & 31)) & 1u) != 0u;
    __syncthreads();  // the next row reuses the keys and won bits (and row_holes, reset by thread 0 after this)
    if (hole_list && threadIdx.x == 0) hole_count[r] = row_holes;
  }
}

// splat_rows_kernel with the batch for rows of width W (all instances have one signature)
template <typename img_t, typename disp_t>
auto splat_rows_kernel_for(int64_t W) {
  return W > kSplatRowsBatchWidth ? splat_rows_kernel<img_t, disp_t, kSplatRowsBatch>
                                   : splat_rows_kernel<img_t, disp_t, 1>;
}

}  // namespace pseudostereo
