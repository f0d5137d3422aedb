// Launch geometry shared by the CUDA kernels of the render op.
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#if defined(__CUDACC__)
#include <map>
#include <mutex>
#include <set>
#include <tuple>
#endif

#include <c10/util/Exception.h>
#if defined(__CUDACC__)
#include <c10/cuda/CUDAException.h>
#include <c10/cuda/CUDAFunctions.h>
#endif

namespace pseudostereo {

constexpr int kThreads = 256;

// Blocks for n work items; grid-stride loops cover the rest, so 1<<20 blocks keeps every launch within limits
// for any size.
inline int64_t blocks_for(int64_t n, int threads = kThreads) {
  return std::max<int64_t>(1, std::min<int64_t>((n + threads - 1) / threads, int64_t(1) << 20));
}

// PSEUDOSTEREO_CUDA_FILL selects the hole-filling kernels; all compute the same bits (tests/test_render.py):
//   auto (default, also when unset): per direction, the variant measured fastest for the batch's shape
//          (cuda_fill_mode below): the forward fused for fill_iters <= kAutoFusedMaxFill at W <=
//          kAutoFusedNarrowWidth from kAutoFusedForwardRows to kAutoFusedNarrowRows rows, else term where
//          B * H reaches kAutoTermRowsForward, pixel below; the backward fused for fill_iters <=
//          kAutoFusedMaxFill on narrow images (W <= kAutoFusedNarrowWidth up to kAutoFusedNarrowRows rows,
//          W <= kAutoFusedWideWidth up to kAutoFusedWideRows rows), else term where B * H reaches
//          kAutoTermRowsBackward, pixel below;
//   pixel: one launch per pass, one pixel per thread, early exits;
//   bits:  all passes of a 16x64 tile in one block, on bit masks, touching only fillable holes
//          (fill_bits.cuh), for fill_iters <= 8 (larger fill_iters use the pixel kernels);
//   tile:  all passes of a 32x32 tile in one block, in shared memory (fill_tiles.cuh), for fill_iters <= 8
//          (larger fill_iters use the pixel kernels);
//   group: one launch per pass, each thread scans 16 pixels (the first CUDA kernels);
//   term:  the passes, forward and backward, on per-row hole lists, one warp per row, with the levels computed
//          first (separable), so each pass works only at its own level's pixels; the backward passes in term form
//          (render_common.h's fill_backward_term), each term computed once;
//   band:  the term splat and row lists, then one launch for all forward passes and one for all backward passes
//          with the gather, a block per band of rows that redoes its halo rows' holes in scratch of its own
//          (fill_band.cuh), for fill_iters <= 8 (larger fill_iters use the term passes);
//          PSEUDOSTEREO_CUDA_BAND_ROWS sets a band's rows (default: band_launch's choice);
//   fused: one launch a direction: the splat and all passes (fused_forward.cuh), the masks, the term passes and
//          the gather (fused_backward.cuh), a block per band of rows that redoes its halo rows, for fill_iters <= 8
//          (forward also W <= 65535) and what fits in shared memory (else the pixel kernels);
//          PSEUDOSTEREO_CUDA_BAND_ROWS sets a band's rows (default: fused_band_rows's choice).
// The forward and the backward choose on their own: the backward reads only the hole and valid masks, so any
// forward pairs with any backward. Timings per variant and shape: docs/benchmarks.md. Read at every call, so
// tests and benchmarks can switch it.
enum class FillMode { kGroup, kPixel, kTile, kBits, kTerm, kBand, kFused };

// auto's thresholds on B * H, from the H200 run of 2026-12-19 (docs/benchmarks.md, "term and band on a GPU"):
// term's passes run one warp per row, so they need many rows to fill the GPU, and then skip the landed pixels
// that pixel's passes visit.
constexpr int64_t kAutoTermRowsForward = 8192;
constexpr int64_t kAutoTermRowsBackward = 1536;
// auto's range for the fused backward, from the H200 sweep of 2026-12-20 (docs/benchmarks.md, "fused on a GPU"):
// at W = 512 it was the fastest backward from 256 to 8192 rows (0.42-0.61x pixel, 0.59-0.81x term), at W = 1242
// at 750 and 1500 rows but not at 3000, at W = 2048 never (its bands' shared memory leaves few blocks per SM).
// The bounds stay within what was measured. kAutoFusedMaxFill is at most the fused kernels' kFusedMaxFill
// (render_backward_kernel.cu checks it); where a band does not fit in shared memory, an auto fused backward falls
// back to cuda_fill_mode_unfused's choice.
constexpr int kAutoFusedMaxFill = 8;
constexpr int64_t kAutoFusedNarrowWidth = 640;
constexpr int64_t kAutoFusedNarrowRows = 8192;
constexpr int64_t kAutoFusedWideWidth = 1280;
// kAutoFusedWideRows was 1536 until the H100 runs of 2026-12-21: with its bands from fused_band_rows the fused
// backward took 243.7-244.8 us at 8x3x375x1242 (3000 rows) against term's 335.2-337.3 (docs/benchmarks.md, "Band
// heights from the blocks that fit").
constexpr int64_t kAutoFusedWideRows = 3000;
// auto's range for the fused forward. From the H100 runs of 2026-12-21 (docs/benchmarks.md, "Band heights from the
// blocks that fit"), with its bands from fused_band_rows, it was the fastest forward at W = 512 from 4096 rows
// (16x3x256x512: 96.8-98.0 us against pixel's 119.3 and term's 115.4; 32x3x256x512: 177.4-178.6 us against
// term's 187.2) and neither at W = 1242 nor at 2048. Since its passes load a batch of planes before their stores
// (2026-12-22, H200, "The fused forward's passes, a batch of planes at once") it is also the fastest at W = 512
// from 1536 rows (6x3x256x512: 49.6 us against pixel's 55.8; 8x3x256x512: 58.9 against 64.5), not at 1024 rows
// (46.3 against 43.5). Held to 2 blocks an SM, with each level listed during the pass before (2026-12-22, H200,
// "Fewer barriers a band"), it was the fastest forward at W = 512 from 1024 rows (4x3x256x512: 32.3 us against
// pixel's 42.7) but not at 256 (27.2 against 22.9), and at W = 1242 at 1500 and 3000 rows (83.6 against 91.9 and
// 159.8 against 168.5) but not at 750 (63.9 against 53.7); at W = 2048 never.
constexpr int64_t kAutoFusedForwardRows = 1024;
constexpr int64_t kAutoFusedForwardWideRows = 1500;

// auto's choice among the per-pass variants: also what an auto fused forward or backward falls back to where its
// band does not fit in a block's shared memory (GPUs with less of it than an H100's).
inline FillMode cuda_fill_mode_unfused(int64_t rows, bool backward) {
  return rows >= (backward ? kAutoTermRowsBackward : kAutoTermRowsForward) ? FillMode::kTerm : FillMode::kPixel;
}

// PSEUDOSTEREO_CUDA_FILL is auto (or unset, or empty)
inline bool cuda_fill_is_auto(const char* v) { return v == nullptr || *v == '\0' || std::strcmp(v, "auto") == 0; }
inline bool cuda_fill_is_auto() { return cuda_fill_is_auto(std::getenv("PSEUDOSTEREO_CUDA_FILL")); }

// The variant for a batch of `rows` rows (B * H) of width W with F fill passes, in the given direction.
inline FillMode cuda_fill_mode(int64_t rows, int64_t W, int F, bool backward) {
  const char* v = std::getenv("PSEUDOSTEREO_CUDA_FILL");
  if (cuda_fill_is_auto(v)) {
    if (backward && F <= kAutoFusedMaxFill &&
        ((W <= kAutoFusedNarrowWidth && rows <= kAutoFusedNarrowRows) ||
         (W <= kAutoFusedWideWidth && rows <= kAutoFusedWideRows)))
      return FillMode::kFused;
    if (!backward && F <= kAutoFusedMaxFill &&
        ((W <= kAutoFusedNarrowWidth && rows >= kAutoFusedForwardRows && rows <= kAutoFusedNarrowRows) ||
         (W <= kAutoFusedWideWidth && rows >= kAutoFusedForwardWideRows && rows <= kAutoFusedWideRows)))
      return FillMode::kFused;
    return cuda_fill_mode_unfused(rows, backward);
  }
  if (std::strcmp(v, "pixel") == 0) return FillMode::kPixel;
  if (std::strcmp(v, "tile") == 0) return FillMode::kTile;
  if (std::strcmp(v, "group") == 0) return FillMode::kGroup;
  if (std::strcmp(v, "bits") == 0) return FillMode::kBits;
  if (std::strcmp(v, "term") == 0) return FillMode::kTerm;
  if (std::strcmp(v, "band") == 0) return FillMode::kBand;
  if (std::strcmp(v, "fused") == 0) return FillMode::kFused;
  TORCH_CHECK(false, "PSEUDOSTEREO_CUDA_FILL must be auto, pixel, bits, tile, group, term, band or fused, got '", v,
              "'");
}

// PSEUDOSTEREO_CUDA_BAND_ROWS: the own rows of one band of the band fill, 1 to 256; unset or empty for
// band_launch's choice. Read at every call, like the mode.
inline int64_t cuda_band_rows() {
  const char* v = std::getenv("PSEUDOSTEREO_CUDA_BAND_ROWS");
  if (v == nullptr || *v == '\0') return 0;
  char* end = nullptr;
  const long r = std::strtol(v, &end, 10);
  TORCH_CHECK(*end == '\0' && r >= 1 && r <= 256,
              "PSEUDOSTEREO_CUDA_BAND_ROWS must be an integer from 1 to 256, got '", v, "'");
  return r;
}

#if defined(__CUDACC__)
// Raises `kernel`'s dynamic shared-memory limit on the current device to the most it may have: the device's most
// for one block (cudaDevAttrMaxSharedMemoryPerBlockOptin) less the kernel's static shared memory (a larger value is
// invalid), once per device and kernel, so that any launch or occupancy query within it is valid; every kernel that
// may need more than the default 48 KB calls it before its launch. Setting the limit to each launch's size instead
// would let two host threads launching one kernel with different sizes undo each other's limit between setting it
// and launching.
template <typename Kernel>
void allow_optin_smem(Kernel kernel) {
  using Key = std::tuple<int, const void*>;
  static std::mutex mutex;
  static std::set<Key> done;
  const int device = c10::cuda::current_device();
  const Key key{device, reinterpret_cast<const void*>(kernel)};
  const std::lock_guard<std::mutex> lock(mutex);
  if (done.count(key)) return;
  int optin = 0;
  C10_CUDA_CHECK(cudaDeviceGetAttribute(&optin, cudaDevAttrMaxSharedMemoryPerBlockOptin, device));
  cudaFuncAttributes attributes{};
  C10_CUDA_CHECK(cudaFuncGetAttributes(&attributes, kernel));
  const int dynamic_max = optin - static_cast<int>(attributes.sharedSizeBytes);
  C10_CUDA_CHECK(cudaFuncSetAttribute(kernel, cudaFuncAttributeMaxDynamicSharedMemorySize, dynamic_max));
  done.insert(key);
}

// Blocks of `kernel` (threads a block, smem bytes of dynamic shared memory) that fit on one SM of the current
// device, 0 beyond smem_optin. Cached per device, kernel, threads and smem: fused_band_rows asks for up to
// kFusedMaxBandRows sizes at every launch.
template <typename Kernel>
int fused_blocks_per_sm(Kernel kernel, int threads, size_t smem, int smem_optin) {
  if (smem > static_cast<size_t>(smem_optin)) return 0;
  using Key = std::tuple<int, const void*, int, size_t>;
  static std::mutex mutex;
  static std::map<Key, int> cache;
  const Key key{c10::cuda::current_device(), reinterpret_cast<const void*>(kernel), threads, smem};
  {
    const std::lock_guard<std::mutex> lock(mutex);
    const auto it = cache.find(key);
    if (it != cache.end()) return it->second;
  }
  allow_optin_smem(kernel);
  int per_sm = 0;
  C10_CUDA_CHECK(cudaOccupancyMaxActiveBlocksPerMultiprocessor(&per_sm, kernel, threads, smem));
  const std::lock_guard<std::mutex> lock(mutex);
  if (cache.size() > 4096) cache.clear();  // bounded: a few sizes per (W, fill_iters) in practice
  cache[key] = per_sm;
  return per_sm;
}

// The grid of a fused kernel (fused_forward.cuh, fused_backward.cuh) launched with smem <= smem_optin bytes: the
// blocks that fit on the GPU at once, at least one and at most `bands` (each block loops over bands, with scratch
// of its own).
template <typename Kernel>
int64_t fused_grid(Kernel kernel, size_t smem, int smem_optin, int threads, int64_t bands, int sms) {
  const int per_sm = fused_blocks_per_sm(kernel, threads, smem, smem_optin);
  return std::max<int64_t>(1, std::min<int64_t>(bands, int64_t(std::max(per_sm, 1)) * sms));
}
#endif

}  // namespace pseudostereo
