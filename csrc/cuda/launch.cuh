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
//          (cuda_fill_mode below): the forward split for kAutoSplitMinFill <= fill_iters <= kAutoFusedMaxFill at
//          W <= kAutoSplitWidth up to kAutoSplitRows rows, kAutoSplitWideRows at W > kSplitRowsSplatWidth
//          (narrow small batches from kAutoSplitNarrowFill passes),
//          else fused for fill_iters <= kAutoFusedMaxFill at W <=
//          kAutoFusedNarrowWidth from kAutoFusedForwardRows to kAutoFusedNarrowRows rows and at W <=
//          kAutoFusedWideWidth from kAutoFusedForwardWideRows to kAutoFusedWideRows rows, else term where
//          B * H reaches kAutoTermRowsForward, pixel below; the backward fused for fill_iters <=
//          kAutoFusedMaxFill at W <= kAutoFusedBackwardWidth, else term where B * H reaches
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
//          PSEUDOSTEREO_CUDA_BAND_ROWS sets a band's rows (default: fused_band_rows's choice);
//   split: the forward in two launches: the fused splat alone on bands without halo rows, writing every row's
//          values and landed mask, then the fused forward's levels and passes, a block per band that reads its rows'
//          landed masks where fused splats its halo rows again (fused_forward.cuh, render_split_fill_kernel), for
//          fill_iters <= 8 and W <= 65535 (else as fused; auto's forward where it was measured fastest, above);
//          the backward runs fused's. PSEUDOSTEREO_CUDA_BAND_ROWS sets the splat's band rows,
//          PSEUDOSTEREO_CUDA_FILL_ROWS the fill's (default: fused_band_rows's choice). From 3 million pixels
//          (or with PSEUDOSTEREO_CUDA_SPLIT_FILL=warp, cuda_split_warp_fill below) the fill is a block of two
//          warps a tile instead (fill_warp.cuh, any W); with PSEUDOSTEREO_CUDA_SPLIT_FILL=warp the backward for
//          fill_iters <= 7 is the warp backward's two launches (fill_warp_backward.cuh).
// The forward and the backward choose on their own: the backward reads only the hole and valid masks, so any
// forward pairs with any backward. Timings per variant and shape: docs/benchmarks.md. Read at every call, so
// tests and benchmarks can switch it.
enum class FillMode { kGroup, kPixel, kTile, kBits, kTerm, kBand, kFused, kSplit };

// auto's thresholds on B * H, from the H200 run of 2026-12-19 (docs/benchmarks.md, "term and band on a GPU"):
// term's passes run one warp per row, so they need many rows to fill the GPU, and then skip the landed pixels
// that pixel's passes visit.
constexpr int64_t kAutoTermRowsForward = 8192;
constexpr int64_t kAutoTermRowsBackward = 1536;
// auto's ranges for the fused kernels. kAutoFusedMaxFill is at most the fused kernels' kFusedMaxFill
// (render_backward_kernel.cu checks it); where a band does not fit in shared memory, an auto fused launch falls back
// to cuda_fill_mode_unfused's choice. History (docs/benchmarks.md): the fused backward was the fastest at W = 512
// from 256 to 8192 rows on the H200 (2026-12-20), at W = 1242 up to 3000 rows on the H100 (2026-12-21), at
// W = 2048 never until the gather of 8187def. The fused forward was the fastest at W = 512 from 1024 rows and at
// W = 1242 at 1500 and 3000 rows (H200, 2026-12-22), not at 256 and 750 rows, and at W = 2048 never.
// The ranges now come from the H100 sweep of 2026-12-22 on 6b1acae's kernels (docs/benchmarks.md, "The lean gather
// on the H100, and auto's ranges from it", sweep_fill.py's 12 shapes, 3 rounds):
//  - backward: fused was the fastest at all 12, from 256 to 16384 rows and at W = 512, 1242 and 2048, at 0.25-0.57x
//    pixel's time and 0.29-0.78x term's (16x3x1024x2048: 1.44 against term's 1.85 ms; 2x3x1024x2048: 209.8
//    against 373.3 us). A band's work does not depend on the batch, so no row bound: only W, to 2048.
//  - forward: fused was the fastest at W = 512 from 1024 to 8192 rows (8x3x256x512: 38.1 against pixel's 65.5 us),
//    not at 256 (25.4 against 23.3); at W = 1242 at 1500 and 3000 rows (77.2 against 96.2 us; 143.3 against 175.6),
//    not at 750 (58.4 against 54.5); at W = 2048 at 2048 and 4096 rows (157.9 against 182.3 us; 312.3 against
//    term's 316.0), not at 16384 (1.12 ms against term's 0.96). The wide range joins the W = 1242 and W = 2048 ones.
constexpr int kAutoFusedMaxFill = 8;
constexpr int64_t kAutoFusedBackwardWidth = 2048;
constexpr int64_t kAutoFusedNarrowWidth = 640;
constexpr int64_t kAutoFusedNarrowRows = 8192;
constexpr int64_t kAutoFusedForwardRows = 1024;
constexpr int64_t kAutoFusedWideWidth = 2048;
constexpr int64_t kAutoFusedForwardWideRows = 1500;
constexpr int64_t kAutoFusedWideRows = 4096;
// The split forward's splat (render_kernel.cu, render_split): render_fused_kernel<..., true> ("band": a block per
// band of rows, a warp a row, the warps' z-buffers in one block's shared memory) or splat_rows_kernel ("rows": a
// block a row, the term mode's splat). PSEUDOSTEREO_CUDA_SPLIT_SPLAT names one; unset or empty, rows for W >
// kSplitRowsSplatWidth, and for W > kSplitBandSplatWidth below kSplitRowsSplatFewRows rows (B * H), else band.
// From the H200 sweeps of 2026-12-24 (docs/benchmarks.md, "The split forward's row splat", fill_iters 2, 4 and 8):
// at W = 2048 the band splat's z-buffers (8 warps x W x 8 bytes, 128 KB) leave one block an SM, and rows took
// 0.59x band's time at 16x3x1024x2048 (571.5 against 963.5 us) and 0.78-0.90x at 2048 to 8192 rows; at W = 1242
// rows was faster at 750 rows (42.2 against 44.8 us at 2x3x375x1242) and slower from 1500 (63.4 against 56.0);
// at W = 512 band was faster from 1024 rows (32.5 against 55.1 us at 8x3x256x512). Read at every call, like the
// mode.
constexpr int64_t kSplitBandSplatWidth = 1024;
constexpr int64_t kSplitRowsSplatWidth = 1536;
constexpr int64_t kSplitRowsSplatFewRows = 1024;
inline bool cuda_split_rows_splat(int64_t rows, int64_t W) {
  const char* v = std::getenv("PSEUDOSTEREO_CUDA_SPLIT_SPLAT");
  if (v == nullptr || *v == '\0')
    return W > kSplitRowsSplatWidth || (W > kSplitBandSplatWidth && rows < kSplitRowsSplatFewRows);
  TORCH_CHECK(std::strcmp(v, "band") == 0 || std::strcmp(v, "rows") == 0,
              "PSEUDOSTEREO_CUDA_SPLIT_SPLAT must be band or rows, got '", v, "'");
  return std::strcmp(v, "rows") == 0;
}

// The split forward's fill (render_kernel.cu, render_split): render_split_fill_kernel ("band": a block a band of
// rows, fused_forward.cuh) or render_warp_fill_kernel ("warp": a block of two warps a tile, fill_warp.cuh).
// PSEUDOSTEREO_CUDA_SPLIT_FILL names one; unset or empty, warp from kSplitWarpFillPixels pixels (B * H * W), band
// below. From the H100 sweeps of 2026-12-25 (docs/benchmarks.md, "The warp fill and the warp backward"): the warp fill
// took 0.91-0.97x the band fill's forward at 3.7 to 33.6 million pixels (8x3x375x1242: 97.4 against 100.7 us;
// 16x3x1024x2048: 531.1 against 559.8 us) and 1.02-1.20x at 0.13 to 2.1 million (8x3x256x512: 37.8 against 32.9 us;
// 16x3x256x512: 58.3 against 56.3 us). Read at every call, like the mode.
constexpr int64_t kSplitWarpFillPixels = 3000000;
inline const char* cuda_split_fill_setting() {
  const char* v = std::getenv("PSEUDOSTEREO_CUDA_SPLIT_FILL");
  TORCH_CHECK(v == nullptr || *v == '\0' || std::strcmp(v, "band") == 0 || std::strcmp(v, "warp") == 0,
              "PSEUDOSTEREO_CUDA_SPLIT_FILL must be band or warp, got '", v, "'");
  return v;
}
inline bool cuda_split_warp_fill(int64_t pixels) {
  const char* v = cuda_split_fill_setting();
  if (v == nullptr || *v == '\0') return pixels >= kSplitWarpFillPixels;
  return std::strcmp(v, "warp") == 0;
}
// The split backward: the warp backward (fill_warp_backward.cuh, render_backward_kernel.cu) only where
// PSEUDOSTEREO_CUDA_SPLIT_FILL is warp, else fused's: it was slower than fused's at every shape measured (1.22-2.63x
// on an H100, 2026-12-25), and is kept as an option to time.
inline bool cuda_split_warp_backward() {
  const char* v = cuda_split_fill_setting();
  return v != nullptr && std::strcmp(v, "warp") == 0;
}

// auto's range for the split forward, from the H200 sweep of 2026-12-24 on a0a381d's kernels (docs/benchmarks.md,
// "auto takes the split forward", sweep_fill.py's 12 shapes, 3 rounds): at fill_iters 4 split was the fastest at
// every shape of W <= 2048 up to 8192 rows, at 0.82-0.98x auto's time then (2x3x375x1242: 44.2 against pixel's
// 54.7 us; 8x3x256x512: 33.7 against fused's 35.2; 1x3x256x512: 24.0 against pixel's 24.5; 16x3x256x512 55.0
// against 54.9, a tie), not at 16384 rows (16x3x1024x2048: 1.11 ms against term's 0.885); at fill_iters 8 the
// fastest at all 6 such shapes (0.71-0.90x), not at 16384 rows (1.67 against term's 1.17 ms); at fill_iters 1
// slower than fused or pixel at 5 of 7 (its second launch costs more than one pass). At fill_iters 2 and 3 (6 shapes)
// it was the fastest or within 3 % of it, 0.90x fused's time at 4x3x1024x2048, except at 1x3x256x512, where pixel
// took 0.88-0.94x its time: narrow rows (W <= kAutoFusedNarrowWidth) below kAutoFusedForwardRows rows keep the old
// choice below kAutoSplitNarrowFill passes (at 4, 24.0 against pixel's 24.3 us; at 8, 37.4 against 41.7).
constexpr int kAutoSplitMinFill = 2;
constexpr int kAutoSplitNarrowFill = 4;
constexpr int64_t kAutoSplitWidth = 2048;
constexpr int64_t kAutoSplitRows = 8192;
// ... and up to kAutoSplitWideRows rows where its splat is the row splat by width (W > kSplitRowsSplatWidth, below):
// at 16x3x1024x2048 (16384 rows) it took 0.70x term's time at fill_iters 4 (571.7 against 815.5 us), 0.78x at 2,
// 0.64x at 8 (H200, 2026-12-24, docs/benchmarks.md, "The split forward's row splat").
constexpr int64_t kAutoSplitWideRows = 16384;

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
    if (backward && F <= kAutoFusedMaxFill && W <= kAutoFusedBackwardWidth) return FillMode::kFused;
    if (!backward && F >= kAutoSplitMinFill && F <= kAutoFusedMaxFill && W <= kAutoSplitWidth &&
        (rows <= kAutoSplitRows || (W > kSplitRowsSplatWidth && rows <= kAutoSplitWideRows)) &&
        !(F < kAutoSplitNarrowFill && W <= kAutoFusedNarrowWidth && rows < kAutoFusedForwardRows))
      return FillMode::kSplit;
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
  if (std::strcmp(v, "split") == 0) return FillMode::kSplit;
  TORCH_CHECK(false, "PSEUDOSTEREO_CUDA_FILL must be auto, pixel, bits, tile, group, term, band, fused or split, got '",
              v, "'");
}

// The band rows set by the environment variable `name`, 1 to 256; 0 when unset or empty. Read at every call,
// like the mode.
inline int64_t cuda_rows_setting(const char* name) {
  const char* v = std::getenv(name);
  if (v == nullptr || *v == '\0') return 0;
  char* end = nullptr;
  const long r = std::strtol(v, &end, 10);
  TORCH_CHECK(*end == '\0' && r >= 1 && r <= 256, name, " must be an integer from 1 to 256, got '", v, "'");
  return r;
}
// PSEUDOSTEREO_CUDA_BAND_ROWS: the own rows of one band of the band fill and the fused kernels (and the split
// forward's splat); 0 for band_launch's (fused_band_rows') choice.
inline int64_t cuda_band_rows() { return cuda_rows_setting("PSEUDOSTEREO_CUDA_BAND_ROWS"); }
// PSEUDOSTEREO_CUDA_FILL_ROWS: the own rows of one band of the split forward's fill; 0 for fused_band_rows' choice.
inline int64_t cuda_fill_rows() { return cuda_rows_setting("PSEUDOSTEREO_CUDA_FILL_ROWS"); }
// A switch read from the environment variable `name` at every call: unset or empty (the default) or 1 is on, 0 off,
// anything else an error that names the variable.
inline bool cuda_switch(const char* name) {
  const char* v = std::getenv(name);
  if (v == nullptr || *v == '\0') return true;
  TORCH_CHECK(std::strcmp(v, "0") == 0 || std::strcmp(v, "1") == 0, name, " must be 0 or 1, got '", v, "'");
  return std::strcmp(v, "1") == 0;
}
// PSEUDOSTEREO_CUDA_PDL: on (the default) launches the split forward's fill as a programmatic dependent launch
// (sm_90 and later; pdl_launch_dependents, pdl_wait in render_common.h): its blocks may start as the splat's blocks
// finish and wait in the kernel (griddepcontrol.wait) for the splat's writes, where a plain launch starts them only
// after the splat has ended, a launch latency later. 0 launches it plainly (to time the two).
inline bool cuda_pdl() { return cuda_switch("PSEUDOSTEREO_CUDA_PDL"); }
// PSEUDOSTEREO_CUDA_FILL_SLOTS: on (the default) keeps the split fill's filled values in shared memory for the next
// pass where they fit (fused_forward.cuh's kSplitSlotCap), 0 reads them from global memory (to time the two).
inline bool cuda_fill_slots() { return cuda_switch("PSEUDOSTEREO_CUDA_FILL_SLOTS"); }
// PSEUDOSTEREO_CUDA_FILL_THREADS: the threads of a block of the split forward's fill, 128 or 256; `fallback` when
// unset or empty. Read at every call, like the mode.
inline int cuda_fill_threads(int fallback) {
  const char* v = std::getenv("PSEUDOSTEREO_CUDA_FILL_THREADS");
  if (v == nullptr || *v == '\0') return fallback;
  TORCH_CHECK(std::strcmp(v, "128") == 0 || std::strcmp(v, "256") == 0,
              "PSEUDOSTEREO_CUDA_FILL_THREADS must be 128 or 256, got '", v, "'");
  return std::atoi(v);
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

// Launches kernel<<<grid, block, smem, stream>>>(args...) as a programmatic dependent launch of the stream's previous
// launch where `dependent` (the caller's: sm_90 and later, cuda_pdl()), else plainly. A dependent launch's blocks
// may start before the previous launch ends and must wait in the kernel (pdl_wait, render_common.h) before they read
// what it wrote.
template <typename Kernel, typename... Args>
void launch_maybe_dependent(bool dependent, Kernel kernel, int64_t grid, int block, size_t smem, cudaStream_t stream,
                            Args... args) {
  cudaLaunchConfig_t config = {};
  config.gridDim = dim3(static_cast<unsigned>(grid));
  config.blockDim = dim3(static_cast<unsigned>(block));
  config.dynamicSmemBytes = smem;
  config.stream = stream;
  cudaLaunchAttribute attribute = {};
  attribute.id = cudaLaunchAttributeProgrammaticStreamSerialization;
  attribute.val.programmaticStreamSerializationAllowed = 1;
  if (dependent) {
    config.attrs = &attribute;
    config.numAttrs = 1;
  }
  C10_CUDA_CHECK(cudaLaunchKernelEx(&config, kernel, args...));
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
