// Host stand-ins for the CUDA features used by csrc/cuda/fill_tiles.cuh, fill_bits.cuh, hole_lists.cuh, splat.cuh,
// fused_forward.cuh and fused_backward.cuh,
// so that their kernels compile with g++ and run on the CPU: a kernel is called once per thread of one block (real
// std::threads), __syncthreads is a std::barrier, a warp ballot or shuffle a barrier of its 32 threads, atomics are
// std::atomic_ref, a block-scope __shared__ variable (PS_BLOCK_SHARED) is a function-local static, and a launch
// covers the whole grid through the kernels' own grid-stride loops (gridDim = 1).
// Used only by tests/test_cuda_tiles_emulated.py; it checks the tiles' index and halo logic and the
// per-pixel arithmetic on machines without a GPU. Races between blocks, and timing, are the device's to test.
#pragma once

#include <atomic>
#include <barrier>
#include <cstdint>
#include <cstdio>
#include <cstdlib>

#define __global__
#define __device__
#define __forceinline__ inline
#define __launch_bounds__(...)
#define __shared__
#define __align__(x)
#define PS_BLOCK_SHARED static

struct emu_dim3 {
  unsigned x = 0, y = 0, z = 0;
};
inline thread_local emu_dim3 threadIdx;
inline emu_dim3 blockIdx{0, 0, 0}, gridDim{1, 1, 1}, blockDim{256, 1, 1};
inline std::barrier<>* emu_barrier = nullptr;
inline std::atomic<int> emu_or{0};
// one barrier and one ballot word per warp of 32 threads (run_block sets them up)
constexpr int kEmuMaxWarps = 32;
inline std::barrier<>* emu_warp_barrier[kEmuMaxWarps] = {};
inline std::atomic<uint32_t> emu_ballot[kEmuMaxWarps];

inline void __syncthreads() { emu_barrier->arrive_and_wait(); }

inline int __popc(uint32_t v) { return __builtin_popcount(v); }
inline int __ffs(int v) { return __builtin_ffs(v); }

// A barrier of the calling thread's warp (the kernels call it with every lane of the warp).
inline void __syncwarp(uint32_t mask = 0xffffffffu) {
  if (mask != 0xffffffffu) {
    std::fprintf(stderr, "__syncwarp: only the full mask is emulated\n");
    std::abort();
  }
  emu_warp_barrier[threadIdx.x / 32]->arrive_and_wait();
}

// The full-warp ballot (the kernels here call it with every lane of the warp): lane i's predicate in bit i.
inline uint32_t __ballot_sync(uint32_t mask, int pred) {
  if (mask != 0xffffffffu) {
    std::fprintf(stderr, "__ballot_sync: only the full mask is emulated\n");
    std::abort();
  }
  const unsigned w = threadIdx.x / 32, lane = threadIdx.x % 32;
  std::barrier<>& bar = *emu_warp_barrier[w];
  if (pred) emu_ballot[w].fetch_or(1u << lane);
  bar.arrive_and_wait();
  const uint32_t v = emu_ballot[w].load();
  bar.arrive_and_wait();  // every lane has read v
  if (lane == 0) emu_ballot[w].store(0);
  bar.arrive_and_wait();  // cleared before the next ballot
  return v;
}

struct uint4 {
  uint32_t x, y, z, w;
};

inline int __syncthreads_or(int v) {
  if (v) emu_or.fetch_or(1);
  emu_barrier->arrive_and_wait();
  const int r = emu_or.load();
  emu_barrier->arrive_and_wait();  // everyone has read r
  if (threadIdx.x == 0) emu_or.store(0);
  emu_barrier->arrive_and_wait();  // reset before the next call
  return r;
}

// lane srcLane's value of v, for every lane of the (full) warp
inline int emu_shfl_slot[kEmuMaxWarps][32];
inline int __shfl_sync(uint32_t mask, int v, int srcLane) {
  if (mask != 0xffffffffu) {
    std::fprintf(stderr, "__shfl_sync: only the full mask is emulated\n");
    std::abort();
  }
  const unsigned w = threadIdx.x / 32, lane = threadIdx.x % 32;
  std::barrier<>& bar = *emu_warp_barrier[w];
  emu_shfl_slot[w][lane] = v;
  bar.arrive_and_wait();
  const int r = emu_shfl_slot[w][srcLane & 31];
  bar.arrive_and_wait();  // every lane has read before the next shuffle writes
  return r;
}

inline unsigned long long atomicMax(unsigned long long* p, unsigned long long v) {
  std::atomic_ref<unsigned long long> a(*p);
  unsigned long long old = a.load();
  while (old < v && !a.compare_exchange_weak(old, v)) {
  }
  return old;
}

inline int atomicAdd(int* p, int v) { return std::atomic_ref<int>(*p).fetch_add(v); }
inline uint32_t atomicOr(uint32_t* p, uint32_t v) { return std::atomic_ref<uint32_t>(*p).fetch_or(v); }
