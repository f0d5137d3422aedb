// CUDA kernels of pseudostereo::render_backward (deterministic, gathers only; see render_kernel.cu for the
// forward and render_common.h for the per-pixel code):
//   1. level_kernel: levels from the hole mask (chessboard distance, capped), the forward's levels exactly;
//      it also clears the flags of written extra-gradients.
//   2. fill_backward_kernel (k = F..1): transposed hole filling into an fp32/fp64 scratch buffer, at each
//      level-(k-1) pixel from its level-k neighbours (counting each neighbour's own neighbours again).
//   3. gather_backward_kernel: each winning source pixel gathers the gradient of its target.
// With PSEUDOSTEREO_CUDA_FILL=term or band (launch.cuh), row_list_kernel lists each row's holes and level_list_kernel
// computes their levels in two separable steps, and 2 and 3 are in term form: fill_backward_term_list_kernel lets
// each level-k pixel store its own term once (render_common.h's fill_backward_term), walking the hole lists, and
// gather_backward_term_kernel sums a target's extra gradient from the terms of its level-1 neighbours; no flags.
// With band, row_list_kernel and then fill_band_backward_kernel (fill_band.cuh): the term passes and the gather in
// one launch, a block per band of rows.
// With fused, render_fused_backward_kernel (fused_backward.cuh) does all of it in one launch, from the masks.
// With split and PSEUDOSTEREO_CUDA_SPLIT_FILL=warp, render_warp_terms_kernel (a block of two warps a tile: levels,
// term passes, the edge pixels' extra gradients) and render_warp_gather_kernel (fill_warp_backward.cuh).
// With PSEUDOSTEREO_CUDA_FILL=tile (launch.cuh), fill_backward_tiles_kernel replaces 1-2 and gather_rows_kernel
// replaces 3 (fill_tiles.cuh); with bits, fill_bits_backward_kernel replaces 1-2 and gather_rows_smem_kernel 3
// (fill_bits.cuh; gather_rows_kernel where one plane of a row does not fit 48 KB). The results are bitwise the
// same.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/OpMathType.h>
#include <c10/cuda/CUDAException.h>
#include <c10/cuda/CUDAGuard.h>
#include <c10/cuda/CUDAStream.h>
#include <torch/library.h>

#include <tuple>

#include "cuda/fill_band.cuh"
#include "cuda/fill_bits.cuh"
#include "cuda/fill_tiles.cuh"
#include "cuda/fill_warp_backward.cuh"
#include "cuda/fused_backward.cuh"
#include "cuda/hole_lists.cuh"
#include "cuda/launch.cuh"
#include "render_checks.h"
#include "render_common.h"

namespace pseudostereo {
namespace {

// Levels from the hole mask; also clears the flags of written extra-gradients (saves a memset launch).
// early_exit (every mode but group, launch.cuh): a landed pixel is written without the index divisions.
__global__ void level_kernel(const bool* __restrict__ hole, uint8_t* __restrict__ level, uint8_t* __restrict__ eflag,
                             int64_t N, int64_t H, int64_t W, int F, bool early_exit) {
  const int64_t HW = H * W;
  for (int64_t i = blockIdx.x * int64_t(blockDim.x) + threadIdx.x; i < N; i += int64_t(gridDim.x) * blockDim.x) {
    if (early_exit && !hole[i]) {  // fill_level's first test, on the same byte (hole + b * HW + p = hole + i)
      level[i] = 0;
      eflag[i] = 0;
      continue;
    }
    const int64_t b = i / HW, p = i - b * HW, y = p / W, x = p - y * W;
    level[i] = fill_level(hole + b * HW, H, W, y, x, F);
    eflag[i] = 0;
  }
}

// The levels of term mode (hole_lists.cuh): the row's hole list, row distances and landed levels, then the
// listed holes' levels.
__global__ void row_list_kernel(const bool* __restrict__ hole, uint8_t* __restrict__ hd, uint8_t* __restrict__ level,
                                int* __restrict__ hole_list, int* __restrict__ hole_count, int64_t rows, int64_t W,
                                int F) {
  list_row_holes(hole, hd, level, hole_list, hole_count, rows, W, F);
}

__global__ void level_list_kernel(const uint8_t* __restrict__ hd, uint8_t* __restrict__ level,
                                  const int* __restrict__ hole_list, const int* __restrict__ hole_count, int64_t rows,
                                  int64_t H, int64_t W, int F) {
  list_hole_levels(hd, level, hole_list, hole_count, rows, H, W, F);
}

template <typename img_t, typename disp_t>
__global__ void fill_backward_kernel(const img_t* __restrict__ grad, const disp_t* __restrict__ grad_d,
                                     at::opmath_type<img_t>* extra, at::opmath_type<disp_t>* extra_d,
                                     const uint8_t* __restrict__ level, uint8_t* eflag, int64_t N, int64_t C,
                                     int64_t H, int64_t W, int k, bool early_exit) {
  const int64_t HW = H * W;
  for (int64_t i = blockIdx.x * int64_t(blockDim.x) + threadIdx.x; i < N; i += int64_t(gridDim.x) * blockDim.x) {
    if (early_exit && level[i] != k - 1) continue;  // the test below, before the index divisions
    const int64_t b = i / HW, p = i - b * HW;
    const uint8_t* lev = level + b * HW;
    if (lev[p] != k - 1) continue;
    const int64_t y = p / W, x = p - y * W;
    fill_backward_pixel<img_t, at::opmath_type<img_t>>(grad + b * C * HW, extra + b * C * HW, C, HW, lev,
                                                       eflag + b * HW, H, W, y, x, k);
    fill_backward_pixel<disp_t, at::opmath_type<disp_t>>(grad_d + b * HW, extra_d + b * HW, 1, HW, lev,
                                                         eflag + b * HW, H, W, y, x, k);
  }
}

// The gather after the term passes (render_common.h's gather_backward_term_pixel).
template <typename img_t, typename disp_t>
__global__ void gather_backward_term_kernel(const img_t* __restrict__ grad, const disp_t* __restrict__ grad_d,
                                            const at::opmath_type<img_t>* term,
                                            const at::opmath_type<disp_t>* term_d, const disp_t* __restrict__ disp,
                                            const bool* __restrict__ valid, const uint8_t* __restrict__ level,
                                            img_t* __restrict__ gimg, disp_t* __restrict__ gdisp, int64_t B, int64_t C,
                                            int64_t H, int64_t W, float baseline, int F) {
  const int64_t HW = H * W;
  // a 3D grid (columns, rows, images) with stride loops: no index divisions
  for (int64_t b = blockIdx.z; b < B; b += gridDim.z)
  for (int64_t y = blockIdx.y; y < H; y += gridDim.y)
  for (int64_t x = blockIdx.x * int64_t(blockDim.x) + threadIdx.x; x < W; x += int64_t(gridDim.x) * blockDim.x) {
    const int64_t i = b * HW + y * W + x;
    const int64_t t = valid[i] ? target_column(x, baseline, static_cast<float>(disp[i]), W) : -1;
    const uint8_t* lev = level + b * HW;
    gather_backward_term_pixel<img_t, at::opmath_type<img_t>>(grad + b * C * HW, term + b * C * HW,
                                                              gimg + b * C * HW, C, HW, lev, H, W, y, x, t, F);
    gather_backward_term_pixel<disp_t, at::opmath_type<disp_t>>(grad_d + b * HW, term_d + b * HW, gdisp + b * HW, 1,
                                                                HW, lev, H, W, y, x, t, F);
  }
}

template <typename img_t, typename disp_t>
__global__ void gather_backward_kernel(const img_t* __restrict__ grad, const disp_t* __restrict__ grad_d,
                                       const at::opmath_type<img_t>* extra, const at::opmath_type<disp_t>* extra_d,
                                       const disp_t* __restrict__ disp, const bool* __restrict__ valid,
                                       const uint8_t* __restrict__ level, const uint8_t* __restrict__ eflag,
                                       img_t* __restrict__ gimg,
                                       disp_t* __restrict__ gdisp, int64_t N, int64_t C, int64_t H, int64_t W,
                                       float baseline, int F) {
  const int64_t HW = H * W;
  for (int64_t i = blockIdx.x * int64_t(blockDim.x) + threadIdx.x; i < N; i += int64_t(gridDim.x) * blockDim.x) {
    const int64_t b = i / HW, p = i - b * HW, y = p / W, x = p - y * W;
    const int64_t t = valid[i] ? target_column(x, baseline, static_cast<float>(disp[i]), W) : -1;
    const uint8_t* lev = level + b * HW;
    const uint8_t* ef = eflag + b * HW;
    gather_backward_pixel<img_t, at::opmath_type<img_t>>(grad + b * C * HW, extra + b * C * HW, gimg + b * C * HW,
                                                         C, HW, lev, ef, W, y, x, t, F);
    gather_backward_pixel<disp_t, at::opmath_type<disp_t>>(grad_d + b * HW, extra_d + b * HW, gdisp + b * HW, 1,
                                                           HW, lev, ef, W, y, x, t, F);
  }
}

static_assert(kAutoFusedMaxFill <= kFusedMaxFill, "auto picks the fused backward only within its fill_iters range");

// PSEUDOSTEREO_CUDA_FILL=fused (or auto's choice): the whole backward in one launch of
// render_fused_backward_kernel, when fill_iters and its shared memory are within range; returns false otherwise
// (the caller then runs auto's per-pass choice, or the pixel kernels when fused was named). The grid is what fits
// on the GPU at once, each block looping over bands with term scratch of its own.
bool render_backward_fused(const at::Tensor& grad, const at::Tensor& grad_d, const at::Tensor& disparity,
                           const at::Tensor& hole, const at::Tensor& valid, at::Tensor& gimg, at::Tensor& gdisp,
                           double baseline, int F) {
  const int64_t B = grad.size(0), C = grad.size(1), H = grad.size(2), W = grad.size(3);
  if (F > kFusedMaxFill) return false;
  int smem_optin = 0, sms = 0;
  C10_CUDA_CHECK(cudaDeviceGetAttribute(&smem_optin, cudaDevAttrMaxSharedMemoryPerBlockOptin, grad.get_device()));
  C10_CUDA_CHECK(cudaDeviceGetAttribute(&sms, cudaDevAttrMultiProcessorCount, grad.get_device()));
  const int64_t rows = cuda_band_rows();
  cudaStream_t stream = c10::cuda::getCurrentCUDAStream();
  bool fits = false;
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, grad.scalar_type(), "render_backward_fused_image", [&] {
    using img_t = scalar_t;
    using img_acc = at::opmath_type<img_t>;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disparity.scalar_type(), "render_backward_fused_disp",
                                    [&] {
      using disp_t = scalar_t;
      using disp_acc = at::opmath_type<disp_t>;
      auto kernel = render_fused_backward_kernel<img_t, disp_t>;
      const FusedBackwardLaunch L = fused_backward_launch(B, H, W, F, rows, sms, [&](size_t smem) {
        return fused_blocks_per_sm(kernel, kFusedThreads, smem, smem_optin);
      });
      if (L.smem > static_cast<size_t>(smem_optin)) return;
      fits = true;
      const int64_t grid = fused_grid(kernel, L.smem, smem_optin, kFusedThreads, L.bands, sms);
      const at::Tensor st = at::empty({F > 0 ? grid * L.term_rows * C * W : 0},
                                      grad.options().dtype(c10::CppTypeToScalarType<img_acc>::value));
      const at::Tensor st_d = at::empty({F > 0 ? grid * L.term_rows * W : 0},
                                        grad_d.options().dtype(c10::CppTypeToScalarType<disp_acc>::value));
      kernel<<<grid, kFusedThreads, L.smem, stream>>>(
          grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(), disparity.data_ptr<disp_t>(), hole.data_ptr<bool>(),
          valid.data_ptr<bool>(), st.data_ptr<img_acc>(), st_d.data_ptr<disp_acc>(), gimg.data_ptr<img_t>(),
          gdisp.data_ptr<disp_t>(), B, C, H, W, static_cast<float>(baseline), F, L.R, L.bands_per_image,
          L.masks_offset, L.counts_offset);
      C10_CUDA_KERNEL_LAUNCH_CHECK();
    });
  });
  return fits;
}

// The split backward with the warp fill (PSEUDOSTEREO_CUDA_SPLIT_FILL=warp, fill_warp_backward.cuh): the term
// launch, then the gather as its programmatic dependent launch where the device has them (cuda_pdl), for
// 1 <= F <= kWarpBackwardMaxFill and B * H < 2^31 (the gather's 32-bit rows); returns false otherwise.
bool render_backward_warp(const at::Tensor& grad, const at::Tensor& grad_d, const at::Tensor& disparity,
                          const at::Tensor& hole, const at::Tensor& valid, at::Tensor& gimg, at::Tensor& gdisp,
                          double baseline, int F) {
  if (F < 1 || F > kWarpBackwardMaxFill || grad.size(0) * grad.size(2) >= (int64_t{1} << 31)) return false;
  const int64_t B = grad.size(0), C = grad.size(1), H = grad.size(2), W = grad.size(3);
  int major = 0;
  C10_CUDA_CHECK(cudaDeviceGetAttribute(&major, cudaDevAttrComputeCapabilityMajor, grad.get_device()));
  cudaStream_t stream = c10::cuda::getCurrentCUDAStream();
  const int64_t words = (W + 31) / 32;
  const at::Tensor masks = at::empty({2 * B * H * words}, hole.options().dtype(at::kInt));
  uint32_t* const edge = reinterpret_cast<uint32_t*>(masks.data_ptr<int>());
  uint32_t* const fallback = edge + B * H * words;
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, grad.scalar_type(), "render_backward_warp_image", [&] {
    using img_t = scalar_t;
    using img_acc = at::opmath_type<img_t>;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disparity.scalar_type(), "render_backward_warp_disp",
                                    [&] {
      using disp_t = scalar_t;
      using disp_acc = at::opmath_type<disp_t>;
      TORCH_CHECK(grad_d.scalar_type() == disparity.scalar_type(),
                  "grad_rendered_disparity must have the disparity's dtype ", disparity.scalar_type());
      // only entries the term launch writes are read
      const at::Tensor term = at::empty({B, C, H, W}, grad.options().dtype(c10::CppTypeToScalarType<img_acc>::value));
      const at::Tensor term_d =
          at::empty({B, 1, H, W}, grad_d.options().dtype(c10::CppTypeToScalarType<disp_acc>::value));
      const int64_t tiles = warp_backward_tiles(B, H, W, F).tiles;
      const bool slots = cuda_fill_slots() && (C == 1 || C == 3);
      const size_t smem = warp_backward_smem_layout(C, sizeof(img_acc), sizeof(disp_acc), slots).bytes;
      auto terms =
          slots ? render_warp_terms_kernel<img_t, disp_t, true> : render_warp_terms_kernel<img_t, disp_t, false>;
      if (smem > 48 * 1024) allow_optin_smem(terms);  // (double gradients with slots)
      terms<<<std::min<int64_t>(tiles, int64_t(1) << 20), 32 * kWarpFillTileWarps, smem, stream>>>(
          grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(), hole.data_ptr<bool>(), term.data_ptr<img_acc>(),
          term_d.data_ptr<disp_acc>(), edge, fallback, B, C, H, W, F);
      C10_CUDA_KERNEL_LAUNCH_CHECK();
      const int64_t rb = warp_gather_rows(W);
      const int64_t gather_grid = std::min<int64_t>((B * H + rb - 1) / rb, int64_t(1) << 20);
      launch_maybe_dependent(major >= 9 && cuda_pdl(), render_warp_gather_kernel<img_t, disp_t>, gather_grid,
                             kWarpGatherThreads, 0, stream, grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(),
                             disparity.data_ptr<disp_t>(), valid.data_ptr<bool>(),
                             static_cast<const img_acc*>(term.data_ptr<img_acc>()),
                             static_cast<const disp_acc*>(term_d.data_ptr<disp_acc>()),
                             static_cast<const uint32_t*>(edge), static_cast<const uint32_t*>(fallback),
                             gimg.data_ptr<img_t>(), gdisp.data_ptr<disp_t>(), B, C, H, W,
                             static_cast<float>(baseline), F);
    });
  });
  return true;
}

std::tuple<at::Tensor, at::Tensor> render_backward_cuda(const at::Tensor& grad_rendered_in,
                                                        const at::Tensor& grad_rdisp_in,
                                                        const at::Tensor& disparity_in, const at::Tensor& hole_in,
                                                        const at::Tensor& valid_in, double baseline,
                                                        int64_t fill_iters) {
  check_render_backward_inputs(grad_rendered_in, grad_rdisp_in, disparity_in, hole_in, valid_in, fill_iters);
  const c10::cuda::CUDAGuard guard(disparity_in.device());
  const at::Tensor grad = grad_rendered_in.contiguous();
  const at::Tensor grad_d = grad_rdisp_in.contiguous();
  const at::Tensor disparity = disparity_in.contiguous();
  const at::Tensor hole = hole_in.contiguous();
  const at::Tensor valid = valid_in.contiguous();
  const int64_t B = grad.size(0), C = grad.size(1), H = grad.size(2), W = grad.size(3);
  at::Tensor gimg = at::empty({B, C, H, W}, grad.options());
  at::Tensor gdisp = at::empty({B, 1, H, W}, grad_d.options());
  const int64_t N = B * H * W;
  if (N == 0) return {gimg, gdisp};
  const int F = effective_fill_iters(fill_iters, H, W);
  cudaStream_t stream = c10::cuda::getCurrentCUDAStream();
  FillMode mode = cuda_fill_mode(B * H, W, F, true);
  if (mode == FillMode::kSplit) {  // the warp backward where PSEUDOSTEREO_CUDA_SPLIT_FILL is warp, else fused's
    if (cuda_split_warp_backward() &&
        render_backward_warp(grad, grad_d, disparity, hole, valid, gimg, gdisp, baseline, F))
      return {gimg, gdisp};
    mode = FillMode::kFused;
  }
  if (mode == FillMode::kFused) {
    if (render_backward_fused(grad, grad_d, disparity, hole, valid, gimg, gdisp, baseline, F)) return {gimg, gdisp};
    // beyond the fused kernel's range: auto's per-pass choice, else (fused named) the pixel kernels
    mode = cuda_fill_is_auto() ? cuda_fill_mode_unfused(B * H, true) : FillMode::kPixel;
  }
  // tile and bits modes: one kernel for all passes (F <= kTileMaxFill, kBitsMaxFill) and a row gather;
  // otherwise levels, F passes and a pixel gather
  const bool tiles = (mode == FillMode::kTile && F <= kTileMaxFill) || (mode == FillMode::kBits && F <= kBitsMaxFill);
  const bool bits = mode == FillMode::kBits;  // with tiles: the bits kernel, not the tile kernel, before the gather
  const bool early_exit = mode != FillMode::kGroup;  // tile mode beyond kTileMaxFill passes: per pixel
  const bool term = mode == FillMode::kTerm || mode == FillMode::kBand;  // the per-pixel passes in term form
  // band mode: the term passes and the gather in one launch after the row lists, when F and the band's level
  // map fit (else the term kernels)
  BandLaunch band;
  bool use_band = false;
  if (mode == FillMode::kBand && F >= 1 && F <= kBandMaxFill) {
    int sms = 0, smem_optin = 0;
    C10_CUDA_CHECK(cudaDeviceGetAttribute(&sms, cudaDevAttrMultiProcessorCount, grad.get_device()));
    C10_CUDA_CHECK(cudaDeviceGetAttribute(&smem_optin, cudaDevAttrMaxSharedMemoryPerBlockOptin, grad.get_device()));
    band = band_launch(B, H, W, F, sms, cuda_band_rows(), true);
    use_band = band.smem <= static_cast<size_t>(smem_optin);
  }
  at::Tensor level, eflag, flags, hd;
  HoleLists hl;  // term and band modes
  if (tiles) {
    if (F > 0) flags = at::empty({B, 1, H, W}, hole.options().dtype(at::kByte));
  } else {
    if (!use_band) level = at::empty({B, 1, H, W}, hole.options().dtype(at::kByte));
    if (term) {  // separable levels over per-row hole lists; the term form has no flags
      hl = empty_hole_lists(B * H, W, hole, "render_backward");
      hd = at::empty({B, 1, H, W}, hole.options().dtype(at::kByte));
      row_list_kernel<<<blocks_for_rows(B * H), kThreads, 0, stream>>>(
          hole.data_ptr<bool>(), hd.data_ptr<uint8_t>(), use_band ? nullptr : level.data_ptr<uint8_t>(),
          hl.list.data_ptr<int>(), hl.count.data_ptr<int>(), B * H, W, F);
      C10_CUDA_KERNEL_LAUNCH_CHECK();
      if (!use_band) {
        level_list_kernel<<<blocks_for_rows(B * H), kThreads, 0, stream>>>(
            hd.data_ptr<uint8_t>(), level.data_ptr<uint8_t>(), hl.list.data_ptr<int>(), hl.count.data_ptr<int>(),
            B * H, H, W, F);
        C10_CUDA_KERNEL_LAUNCH_CHECK();
      }
    } else {
      eflag = at::empty({B, 1, H, W}, hole.options().dtype(at::kByte));
      level_kernel<<<blocks_for(N), kThreads, 0, stream>>>(hole.data_ptr<bool>(), level.data_ptr<uint8_t>(),
                                                            eflag.data_ptr<uint8_t>(), N, H, W, F, early_exit);
      C10_CUDA_KERNEL_LAUNCH_CHECK();
    }
  }

  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, grad.scalar_type(), "render_backward_cuda_image", [&] {
    using img_t = scalar_t;
    using img_acc = at::opmath_type<img_t>;
    AT_DISPATCH_FLOATING_TYPES_AND2(
        at::kHalf, at::kBFloat16, disparity.scalar_type(), "render_backward_cuda_disp", [&] {
          using disp_t = scalar_t;
          using disp_acc = at::opmath_type<disp_t>;
          TORCH_CHECK(grad_d.scalar_type() == disparity.scalar_type(),
                      "grad_rendered_disparity must have the disparity's dtype ", disparity.scalar_type());
          // Only entries that a pass writes are ever read, so the scratch needs no initialisation.
          at::Tensor e_img;
          at::Tensor e_disp;
          if (F > 0) {
            e_img = at::empty({B, C, H, W}, grad.options().dtype(c10::CppTypeToScalarType<img_acc>::value));
            e_disp = at::empty({B, 1, H, W}, grad.options().dtype(c10::CppTypeToScalarType<disp_acc>::value));
          }
          img_acc* e_p = F > 0 ? e_img.data_ptr<img_acc>() : nullptr;
          disp_acc* ed_p = F > 0 ? e_disp.data_ptr<disp_acc>() : nullptr;
          if (tiles) {
            if (F > 0 && bits) {
              const BitsLaunch L = bits_launch<img_t, disp_t>(B, H, W, F, 2 * F + 1);
              auto fill = fill_bits_backward_kernel<img_t, disp_t>;
              if (L.smem > 48 * 1024)
                allow_optin_smem(fill);
              fill<<<L.grid, kBitsThreads, L.smem, stream>>>(
                  grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(), e_p, ed_p, hole.data_ptr<bool>(),
                  flags.data_ptr<uint8_t>(), B, C, H, W, F, L.values_bytes, L.slot);
              C10_CUDA_KERNEL_LAUNCH_CHECK();
            } else if (F > 0) {
              const TileLaunch L = tile_launch<img_t, disp_t>(B, C, H, W, 2 * F + 1, 2);
              fill_backward_tiles_kernel<img_t, disp_t><<<L.grid, kTileThreads, L.smem, stream>>>(
                      grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(), e_p, ed_p, hole.data_ptr<bool>(),
                      flags.data_ptr<uint8_t>(), B, C, H, W, F, L.planes_per_chunk, L.slot);
              C10_CUDA_KERNEL_LAUNCH_CHECK();
            }
            const int64_t rows = B * H;
            const int threads = static_cast<int>(std::min<int64_t>(kThreads, ((W + 31) / 32) * 32));
            const int64_t grid = std::min<int64_t>(rows, int64_t(1) << 20);
            if (bits) {  // the shared-memory gather where one plane of a row fits the default 48 KB
              const GatherLaunch G = gather_launch<img_t, disp_t>(C, W, 48 * 1024);
              if (G.planes_per_chunk > 0) {
                gather_rows_smem_kernel<img_t, disp_t><<<grid, threads, G.smem, stream>>>(
                    grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(), e_p, ed_p, disparity.data_ptr<disp_t>(),
                    valid.data_ptr<bool>(), F > 0 ? flags.data_ptr<uint8_t>() : nullptr, gimg.data_ptr<img_t>(),
                    gdisp.data_ptr<disp_t>(), rows, C, H, W, static_cast<float>(baseline), G.planes_per_chunk,
                    G.slot);
                C10_CUDA_KERNEL_LAUNCH_CHECK();
                return;
              }
            }
            gather_rows_kernel<img_t, disp_t><<<grid, threads, 0, stream>>>(
                grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(), e_p, ed_p, disparity.data_ptr<disp_t>(),
                valid.data_ptr<bool>(), F > 0 ? flags.data_ptr<uint8_t>() : nullptr, gimg.data_ptr<img_t>(),
                gdisp.data_ptr<disp_t>(), rows, C, H, W, static_cast<float>(baseline));
            C10_CUDA_KERNEL_LAUNCH_CHECK();
            return;
          }
          if (use_band) {
            const at::Tensor st = at::empty({band.bands * band.halo_rows * C * W}, e_img.options());
            const at::Tensor st_d = at::empty({band.bands * band.halo_rows * W}, e_disp.options());
            auto fill = fill_band_backward_kernel<img_t, disp_t>;
            if (band.smem > 48 * 1024)
              allow_optin_smem(fill);
            fill<<<blocks_for(band.bands, 1), kBandThreads, band.smem, stream>>>(
                grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(), disparity.data_ptr<disp_t>(),
                valid.data_ptr<bool>(), hd.data_ptr<uint8_t>(), hl.list.data_ptr<int>(), hl.count.data_ptr<int>(),
                e_p, ed_p, st.data_ptr<img_acc>(), st_d.data_ptr<disp_acc>(), gimg.data_ptr<img_t>(),
                gdisp.data_ptr<disp_t>(), B, C, H, W, F, band.R, band.bands_per_image, static_cast<float>(baseline));
            C10_CUDA_KERNEL_LAUNCH_CHECK();
            return;
          }
          if (term) {  // the term form: F passes over their own level's pixels, then the gather
            for (int k = F; k >= 1; --k) {
              fill_backward_term_list_kernel<img_t, disp_t><<<blocks_for_rows(B * H), kThreads, 0, stream>>>(
                  grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(), e_p, ed_p, level.data_ptr<uint8_t>(),
                  hl.list.data_ptr<int>(), hl.count.data_ptr<int>(), B * H, C, H, W, k, F);
              C10_CUDA_KERNEL_LAUNCH_CHECK();
            }
            const dim3 grid(static_cast<unsigned>(blocks_for(W)), static_cast<unsigned>(std::min<int64_t>(H, 65535)),
                            static_cast<unsigned>(std::min<int64_t>(B, 65535)));
            gather_backward_term_kernel<img_t, disp_t><<<grid, kThreads, 0, stream>>>(
                grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(), e_p, ed_p, disparity.data_ptr<disp_t>(),
                valid.data_ptr<bool>(), level.data_ptr<uint8_t>(), gimg.data_ptr<img_t>(), gdisp.data_ptr<disp_t>(), B,
                C, H, W, static_cast<float>(baseline), F);
            C10_CUDA_KERNEL_LAUNCH_CHECK();
            return;
          }
          for (int k = F; k >= 1; --k) {
            fill_backward_kernel<img_t, disp_t><<<blocks_for(N), kThreads, 0, stream>>>(
                grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(), e_p, ed_p, level.data_ptr<uint8_t>(),
                eflag.data_ptr<uint8_t>(), N, C, H, W, k, early_exit);
            C10_CUDA_KERNEL_LAUNCH_CHECK();
          }
          gather_backward_kernel<img_t, disp_t><<<blocks_for(N), kThreads, 0, stream>>>(
              grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(), e_p, ed_p, disparity.data_ptr<disp_t>(),
              valid.data_ptr<bool>(), level.data_ptr<uint8_t>(), eflag.data_ptr<uint8_t>(), gimg.data_ptr<img_t>(),
              gdisp.data_ptr<disp_t>(),
              N, C, H, W, static_cast<float>(baseline), F);
          C10_CUDA_KERNEL_LAUNCH_CHECK();
        });
  });
  return {gimg, gdisp};
}

}  // namespace

TORCH_LIBRARY_IMPL(pseudostereo, CUDA, m) { m.impl("render_backward", &render_backward_cuda); }

}  // namespace pseudostereo
