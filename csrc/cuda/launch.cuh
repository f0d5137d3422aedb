// Launch geometry shared by the CUDA kernels of the render op.
#pragma once

#include <algorithm>
#include <cstdint>

namespace pseudostereo {

constexpr int kThreads = 256;

// Blocks for n work items; grid-stride loops cover the rest, so 1<<20 blocks keeps every launch within limits
// for any size.
inline int64_t blocks_for(int64_t n, int threads = kThreads) {
  return std::max<int64_t>(1, std::min<int64_t>((n + threads - 1) / threads, int64_t(1) << 20));
}

}  // namespace pseudostereo
