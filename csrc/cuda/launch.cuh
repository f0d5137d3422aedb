// Launch geometry shared by the CUDA kernels of the render op.
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <cstring>

namespace pseudostereo {

constexpr int kThreads = 256;

// Blocks for n work items; grid-stride loops cover the rest, so 1<<20 blocks keeps every launch within limits
// for any size.
inline int64_t blocks_for(int64_t n, int threads = kThreads) {
  return std::max<int64_t>(1, std::min<int64_t>((n + threads - 1) / threads, int64_t(1) << 20));
}

// PSEUDOSTEREO_CUDA_FILL=pixel selects the hole-filling kernels that map one pixel to a thread and leave
// early (forward fill passes; backward levels and passes). They compute exactly what the default kernels
// compute, but have not yet run on a GPU: the default stays until they have passed the CUDA tests and the
// sanitizers there (docs/benchmarks.md). Read at every call, so tests can switch it.
inline bool cuda_fill_per_pixel() {
  const char* v = std::getenv("PSEUDOSTEREO_CUDA_FILL");
  return v != nullptr && std::strcmp(v, "pixel") == 0;
}

}  // namespace pseudostereo
