// Launch geometry shared by the CUDA kernels of the render op.
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <cstring>

#include <c10/util/Exception.h>

namespace pseudostereo {

constexpr int kThreads = 256;

// Blocks for n work items; grid-stride loops cover the rest, so 1<<20 blocks keeps every launch within limits
// for any size.
inline int64_t blocks_for(int64_t n, int threads = kThreads) {
  return std::max<int64_t>(1, std::min<int64_t>((n + threads - 1) / threads, int64_t(1) << 20));
}

// PSEUDOSTEREO_CUDA_FILL selects the hole-filling kernels; all compute the same bits (tests/test_render.py):
//   pixel (default): one launch per pass, one pixel per thread, early exits;
//   bits:  all passes of a 16x64 tile in one block, on bit masks, touching only fillable holes
//          (fill_bits.cuh), for fill_iters <= 8 (larger fill_iters use the pixel kernels);
//   tile:  all passes of a 32x32 tile in one block, in shared memory (fill_tiles.cuh), for fill_iters <= 8
//          (larger fill_iters use the pixel kernels);
//   group: one launch per pass, each thread scans 16 pixels (the first CUDA kernels);
//   term:  the passes, forward and backward, on per-row hole lists, one warp per row, with the levels computed
//          first (separable), so each pass works only at its own level's pixels; the backward passes in term form
//          (render_common.h's fill_backward_term), each term computed once (2026-12-15/17/18; bitwise equal to
//          the CPU kernel in the host emulation, not yet run on a GPU);
//   band:  the term splat and row lists, then one launch for all forward passes and one for all backward passes
//          with the gather, a block per band of rows that redoes its halo rows' holes in scratch of its own
//          (fill_band.cuh), for fill_iters <= 8 (larger fill_iters use the term passes);
//          PSEUDOSTEREO_CUDA_BAND_ROWS sets a band's rows (default: band_launch's choice) (2026-12-18; bitwise
//          equal to the CPU kernel in the host emulation, not yet run on a GPU).
// On one H100 the pixel kernels have the fastest forward at every benchmark shape, and the pixel, group and tile
// backwards are within 3 % at the training size; both versions of the bits kernels (H100, H200) were slower
// than pixel except for the backward at 16x3x1024x2048, bound by instructions and barriers, not memory
// (docs/benchmarks.md). Read at every call, so tests can switch it.
enum class FillMode { kGroup, kPixel, kTile, kBits, kTerm, kBand };

inline FillMode cuda_fill_mode() {
  const char* v = std::getenv("PSEUDOSTEREO_CUDA_FILL");
  if (v == nullptr || *v == '\0' || std::strcmp(v, "pixel") == 0) return FillMode::kPixel;
  if (std::strcmp(v, "tile") == 0) return FillMode::kTile;
  if (std::strcmp(v, "group") == 0) return FillMode::kGroup;
  if (std::strcmp(v, "bits") == 0) return FillMode::kBits;
  if (std::strcmp(v, "term") == 0) return FillMode::kTerm;
  if (std::strcmp(v, "band") == 0) return FillMode::kBand;
  TORCH_CHECK(false, "PSEUDOSTEREO_CUDA_FILL must be pixel, bits, tile, group, term or band, got '", v, "'");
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

}  // namespace pseudostereo
