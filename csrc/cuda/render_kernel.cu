// CUDA kernels of pseudostereo::render and pseudostereo::render_backward.
//
// Forward:
//   1. splat_rows_kernel (splat.cuh): one block per image row. The row's z-buffer (W uint64 keys) lives in shared
//      memory (global scratch when W*8 bytes exceed the block's shared-memory limit); sources atomicMax
//      their key into it, then the block resolves every target (gathers the winner's channels and
//      disparity), marks the winners' sources in a shared bit mask (the won bits), writes hole, valid (the won
//      bits) and the initial level map (0 landed, kUnfilled hole). No global atomics, no memset.
//   2. the hole filling, one of six variants (PSEUDOSTEREO_CUDA_FILL, launch.cuh; bitwise the same):
//      fill_pixel_pass_kernel (pixel; auto's choice below its row threshold) or fill_pass_kernel, one launch per
//      pass k = 1..F: an unfilled pixel with a neighbour of level < k takes their mean and becomes level k. The
//      level map is updated in place: a neighbour written in the same pass reads as kUnfilled or k, never < k,
//      so the result does not depend on timing. The last pass copies the source into pixels that are still
//      unfilled.
//      With PSEUDOSTEREO_CUDA_FILL=term (auto's choice from its row threshold), the fill works as the CPU
//      kernel's, levels first (hole_lists.cuh): the splat also lists each row's holes, writes their row
//      distances and starts them as their source pixels;
//      fill_list_levels_kernel gives the listed holes their levels and fills level 1, and fill_list_pass_kernel
//      fills level k = 2..F, one warp per row on the lists only.
//      With PSEUDOSTEREO_CUDA_FILL=band, the same splat, then fill_band_kernel (fill_band.cuh) does every pass in
//      one launch, a block per band of rows, its halo rows' holes filled again in scratch of its own.
//      fill_bits_kernel (fill_bits.cuh): all passes of a tile on bit masks, only at fillable holes; the splat
//      then leaves the holes unwritten, as this kernel writes each of them.
//      fill_tiles_kernel (fill_tiles.cuh): all passes of a tile in shared memory, from the hole mask.
//   With PSEUDOSTEREO_CUDA_FILL=fused, render_fused_kernel (fused_forward.cuh) does steps 1 and 2 in one launch, a
//   block per band of rows that splats its halo rows again. With PSEUDOSTEREO_CUDA_FILL=split, the same kernel
//   without halo rows (or, at wide rows, splat_rows_kernel) does step 1 and writes the landed masks, and
//   render_split_fill_kernel (a block a band of rows) or, from 3 million pixels, render_warp_fill_kernel
//   (fill_warp.cuh, a block of two warps a tile; PSEUDOSTEREO_CUDA_SPLIT_FILL, launch.cuh) does step 2.
// The backward is in render_backward_kernel.cu (a second translation unit, so the two compile in parallel).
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
#include "cuda/fill_warp.cuh"
#include "cuda/fused_forward.cuh"
#include "cuda/hole_lists.cuh"
#include "cuda/launch.cuh"
#include "cuda/splat.cuh"
#include "render_checks.h"
#include "render_common.h"

namespace pseudostereo {
namespace {

static_assert(kThreads <= kSplatRowsMaxThreads, "splat_rows_kernel's launch bound is below its launches' blocks");

// Pass k at the unfilled pixel with flat index i over B*H*W: the mean of its neighbours filled before pass k, or,
// in the last pass, the source pixel when none is.
template <typename img_t, typename disp_t>
__device__ __forceinline__ void fill_unfilled_pixel(const img_t* image, const disp_t* disp, img_t* out,
                                                    disp_t* rdisp, uint8_t* level, int64_t i, int64_t C, int64_t H,
                                                    int64_t W, int k, bool last) {
  const int64_t HW = H * W;
  const int64_t b = i / HW, p = i - b * HW, y = p / W, x = p - y * W;
  uint8_t* lev = level + b * HW;
  const uint32_t m = neighbours_below(lev, H, W, y, x, k);
  if (m != 0) {
    fill_mean<img_t, at::opmath_type<img_t>>(out + b * C * HW, C, HW, W, p, m);
    fill_mean<disp_t, at::opmath_type<disp_t>>(rdisp + b * HW, 1, HW, W, p, m);
    level_store(lev + p, static_cast<uint8_t>(k));
  } else if (last) {
    copy_pixel(out + b * C * HW, image + b * C * HW, C, HW, p);
    copy_pixel(rdisp + b * HW, disp + b * HW, 1, HW, p);
  }
}

// One fill pass. Each thread scans 16 consecutive level bytes with one 16-byte load (the level map is
// allocated by us, so aligned) and works only on the unfilled pixels among them.
template <typename img_t, typename disp_t>
__global__ void fill_pass_kernel(const img_t* __restrict__ image, const disp_t* __restrict__ disp,
                                 img_t* out, disp_t* rdisp, uint8_t* level, int64_t N,
                                 int64_t C, int64_t H, int64_t W, int k, bool last) {
  const int64_t groups = (N + 15) / 16;
  for (int64_t g = blockIdx.x * int64_t(blockDim.x) + threadIdx.x; g < groups; g += int64_t(gridDim.x) * blockDim.x) {
    const int64_t i0 = g * 16;
    uint32_t todo = 0;  // bit j: pixel i0 + j is unfilled
    if (i0 + 16 <= N) {
      // a plain 16-byte load: bytes that other threads set to k in this pass may read either way (see top)
      const uint4 v = __ldcg(reinterpret_cast<const uint4*>(level + i0));
      const uint32_t words[4] = {v.x, v.y, v.z, v.w};
      PS_UNROLL
      for (int j = 0; j < 16; ++j)
        if (((words[j / 4] >> (8 * (j % 4))) & 0xffu) == kUnfilled) todo |= 1u << j;
    } else {
      for (int j = 0; j < 16 && i0 + j < N; ++j)
        if (LevelLoad()(level + i0 + j) == kUnfilled) todo |= 1u << j;
    }
    while (todo != 0) {
      const int j = __ffs(todo) - 1;
      todo &= todo - 1;
      fill_unfilled_pixel(image, disp, out, rdisp, level, i0 + j, C, H, W, k, last);
    }
  }
}

// One fill pass, one pixel per thread (PSEUDOSTEREO_CUDA_FILL=pixel, the default; docs/benchmarks.md has the
// timings of the variants). The pass above gives each thread 16 pixels, which it fills one after the other, each
// after a chain of dependent loads, so a thread in a run of 16 holes sets the pass's duration. Here a thread
// reads its own level byte and leaves unless the pixel is unfilled; the per-pixel work is the same.
template <typename img_t, typename disp_t>
__global__ void fill_pixel_pass_kernel(const img_t* __restrict__ image, const disp_t* __restrict__ disp,
                                       img_t* out, disp_t* rdisp, uint8_t* level, int64_t N, int64_t C, int64_t H,
                                       int64_t W, int k, bool last) {
  for (int64_t i = blockIdx.x * int64_t(blockDim.x) + threadIdx.x; i < N; i += int64_t(gridDim.x) * blockDim.x) {
    if (LevelLoad()(level + i) != kUnfilled) continue;
    fill_unfilled_pixel(image, disp, out, rdisp, level, i, C, H, W, k, last);
  }
}

// PSEUDOSTEREO_CUDA_FILL=fused: the whole forward in one launch of render_fused_kernel (fused_forward.cuh), when
// fill_iters, W and the shared memory it needs are within its range; returns false otherwise (the caller then runs
// the pixel kernels). The grid is what fits on the GPU at once (at least one block), each block looping over
// bands, so the halo scratch is one block's per resident block.
bool render_fused(const at::Tensor& image, const at::Tensor& disparity, at::Tensor& out, at::Tensor& rdisp,
                  at::Tensor& hole, at::Tensor& valid, double baseline, int F) {
  const int64_t B = image.size(0), C = image.size(1), H = image.size(2), W = image.size(3);
  if (F > kFusedMaxFill || W > kFusedMaxWidth) return false;
  int smem_optin = 0, sms = 0;
  C10_CUDA_CHECK(cudaDeviceGetAttribute(&smem_optin, cudaDevAttrMaxSharedMemoryPerBlockOptin, image.get_device()));
  C10_CUDA_CHECK(cudaDeviceGetAttribute(&sms, cudaDevAttrMultiProcessorCount, image.get_device()));
  const int64_t rows = cuda_band_rows();
  cudaStream_t stream = c10::cuda::getCurrentCUDAStream();
  bool fits = false;
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, image.scalar_type(), "render_fused_image", [&] {
    using img_t = scalar_t;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disparity.scalar_type(), "render_fused_disp", [&] {
      using disp_t = scalar_t;
      auto kernel = render_fused_kernel<img_t, disp_t>;
      const FusedLaunch L = fused_launch(B, H, W, F, rows, sms, [&](size_t smem) {
        return fused_blocks_per_sm(kernel, kFusedThreads, smem, smem_optin);
      });
      if (L.smem > static_cast<size_t>(smem_optin)) return;
      fits = true;
      const int64_t grid = fused_grid(kernel, L.smem, smem_optin, kFusedThreads, L.bands, sms);
      const int64_t side = F > 0 ? 2 * (F - 1) : 0;
      const at::Tensor simg = at::empty({grid * side * C * W}, image.options());
      const at::Tensor sdisp = at::empty({grid * side * W}, disparity.options());
      kernel<<<grid, kFusedThreads, L.smem, stream>>>(
          image.data_ptr<img_t>(), disparity.data_ptr<disp_t>(), out.data_ptr<img_t>(), rdisp.data_ptr<disp_t>(),
          hole.data_ptr<bool>(), valid.data_ptr<bool>(), simg.data_ptr<img_t>(), sdisp.data_ptr<disp_t>(), B, C, H,
          W, static_cast<float>(baseline), F, L.R, L.bands_per_image, L.winners_offset, L.masks_offset,
          L.counts_offset, nullptr);
      C10_CUDA_KERNEL_LAUNCH_CHECK();
    });
  });
  return fits;
}

// splat_rows_kernel (step 1) over the B * H rows, a block a row (at most 2^20 blocks, each looping over rows), with
// the row's z-buffer keys in shared memory when they fit the block's opt-in limit (the kernel's static shared
// memory, row_holes, comes out of the same limit; the won bits are always there), else in global scratch. level,
// the hole lists, hd and landed_out are the kernel's (nullptr where the caller's fill does not want them).
template <typename img_t, typename disp_t>
void launch_splat_rows(const at::Tensor& image, const at::Tensor& disparity, at::Tensor& out, at::Tensor& rdisp,
                       at::Tensor& hole, at::Tensor& valid, uint8_t* level, int* hole_list, int* hole_count,
                       uint8_t* hd, double baseline, bool write_holes, int F, uint32_t* landed_out, int smem_optin,
                       cudaStream_t stream) {
  const int64_t C = image.size(1), H = image.size(2), W = image.size(3), rows = image.size(0) * H;
  const bool use_smem = splat_smem_bytes(W, true) + 16 <= static_cast<size_t>(smem_optin);
  at::Tensor scratch;
  if (!use_smem) scratch = at::empty({rows * W}, image.options().dtype(at::kLong));
  auto kernel = splat_rows_kernel_for<img_t, disp_t>(W);
  const size_t smem = splat_smem_bytes(W, use_smem);
  if (smem > 48 * 1024) allow_optin_smem(kernel);
  const int threads = static_cast<int>(std::min<int64_t>(kThreads, ((W + 31) / 32) * 32));
  kernel<<<std::min<int64_t>(rows, int64_t(1) << 20), threads, smem, stream>>>(
      image.data_ptr<img_t>(), disparity.data_ptr<disp_t>(), out.data_ptr<img_t>(), rdisp.data_ptr<disp_t>(),
      hole.data_ptr<bool>(), valid.data_ptr<bool>(), level,
      use_smem ? nullptr : reinterpret_cast<unsigned long long*>(scratch.data_ptr<int64_t>()), hole_list, hole_count,
      hd, rows, C, H, W, static_cast<float>(baseline), write_holes, F, landed_out);
  C10_CUDA_KERNEL_LAUNCH_CHECK();
}

// PSEUDOSTEREO_CUDA_FILL=split: the forward in two launches (launch.cuh), the splat with the landed masks
// (render_fused_kernel<..., true>, or splat_rows_kernel at wide rows: cuda_split_rows_splat) and
// render_split_fill_kernel (the levels and the passes), when fill_iters and W are
// within the fused kernels' range and both launches' shared memory fits; returns false otherwise. With fill_iters 0
// the fused forward is the splat alone, so it runs that.
bool render_split(const at::Tensor& image, const at::Tensor& disparity, at::Tensor& out, at::Tensor& rdisp,
                  at::Tensor& hole, at::Tensor& valid, double baseline, int F) {
  if (F == 0) return render_fused(image, disparity, out, rdisp, hole, valid, baseline, F);
  const int64_t B = image.size(0), C = image.size(1), H = image.size(2), W = image.size(3);
  if (F > kFusedMaxFill || W > kFusedMaxWidth) return false;
  int smem_optin = 0, sms = 0;
  C10_CUDA_CHECK(cudaDeviceGetAttribute(&smem_optin, cudaDevAttrMaxSharedMemoryPerBlockOptin, image.get_device()));
  C10_CUDA_CHECK(cudaDeviceGetAttribute(&sms, cudaDevAttrMultiProcessorCount, image.get_device()));
  int major = 0;
  C10_CUDA_CHECK(cudaDeviceGetAttribute(&major, cudaDevAttrComputeCapabilityMajor, image.get_device()));
  cudaStream_t stream = c10::cuda::getCurrentCUDAStream();
  bool fits = false;
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, image.scalar_type(), "render_split_image", [&] {
    using img_t = scalar_t;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disparity.scalar_type(), "render_split_disp", [&] {
      using disp_t = scalar_t;
      auto splat = render_fused_kernel<img_t, disp_t, true>;
      const int threads = cuda_fill_threads(kFusedThreads);
      // with the value slots where the geometry has them (split_fill_launch below); both forms have the same
      // registers (the launch bounds) and so the same blocks an SM for a given shared memory
      auto fill_with = [&](bool slots) {
        if (threads == kFusedThreads)
          return slots ? render_split_fill_kernel<img_t, disp_t, kFusedThreads, true>
                       : render_split_fill_kernel<img_t, disp_t, kFusedThreads, false>;
        return slots ? render_split_fill_kernel<img_t, disp_t, kSplitFillSmallThreads, true>
                     : render_split_fill_kernel<img_t, disp_t, kSplitFillSmallThreads, false>;
      };
      const bool slots = cuda_fill_slots();
      auto fill = fill_with(slots);
      const FusedLaunch S = fused_launch(B, H, W, 0, cuda_band_rows(), sms, [&](size_t smem) {
        return fused_blocks_per_sm(splat, kFusedThreads, smem, smem_optin);
      });
      const bool rows_splat = cuda_split_rows_splat(B * H, W);
      const bool warp_fill = cuda_split_warp_fill(B * H * W) && F <= kWarpFillMaxFill;
      // the band fill's geometry (none for the warp fill)
      const FusedLaunch L =
          warp_fill ? FusedLaunch{}
                    : split_fill_launch(
                          B, H, W, F, cuda_fill_rows(), sms,
                          [&](size_t smem) { return fused_blocks_per_sm(fill, threads, smem, smem_optin); }, threads,
                          slots ? C * sizeof(img_t) : 0, slots ? sizeof(disp_t) : 0);
      if (!warp_fill && L.slot_cap == 0) fill = fill_with(false);
      if ((!rows_splat && S.smem > static_cast<size_t>(smem_optin)) ||
          (!warp_fill && L.smem > static_cast<size_t>(smem_optin)))
        return;
      fits = true;
      const int64_t words = (W + 31) / 32;
      const at::Tensor landed = at::empty({B * H * words}, image.options().dtype(at::kInt));
      uint32_t* const landed_p = reinterpret_cast<uint32_t*>(landed.data_ptr<int>());
      if (rows_splat) {  // the term mode's splat, which also writes the landed masks and starts holes as sources
        launch_splat_rows<img_t, disp_t>(image, disparity, out, rdisp, hole, valid, nullptr, nullptr, nullptr,
                                         nullptr, baseline, true, F, landed_p, smem_optin, stream);
      } else {
        const int64_t splat_grid = fused_grid(splat, S.smem, smem_optin, kFusedThreads, S.bands, sms);
        splat<<<splat_grid, kFusedThreads, S.smem, stream>>>(
            image.data_ptr<img_t>(), disparity.data_ptr<disp_t>(), out.data_ptr<img_t>(), rdisp.data_ptr<disp_t>(),
            hole.data_ptr<bool>(), valid.data_ptr<bool>(), nullptr, nullptr, B, C, H, W,
            static_cast<float>(baseline), F, S.R, S.bands_per_image, S.winners_offset, S.masks_offset,
            S.counts_offset, landed_p);
        C10_CUDA_KERNEL_LAUNCH_CHECK();
      }
      // the fill as a programmatic dependent launch where the device has them (cuda_pdl, launch.cuh): its blocks
      // wait in the kernel (pdl_wait) for the splat's writes
      const bool dependent = major >= 9 && cuda_pdl();
      if (warp_fill) {  // a block of kWarpFillTileWarps warps a tile, with value slots for C = 1 and 3
        const int64_t tiles = warp_fill_tiles(B, H, W, F).tiles;
        const int64_t grid = std::min<int64_t>(tiles, int64_t(1) << 20);
        const bool warp_slots = slots && (C == 1 || C == 3);
        const size_t smem = warp_fill_smem_layout(C, sizeof(img_t), sizeof(disp_t), warp_slots).bytes;
        auto kernel = warp_slots ? render_warp_fill_kernel<img_t, disp_t, true>
                                 : render_warp_fill_kernel<img_t, disp_t, false>;
        if (smem > 48 * 1024) allow_optin_smem(kernel);  // (double images with slots)
        launch_maybe_dependent(dependent, kernel, grid, 32 * kWarpFillTileWarps, smem, stream,
                               static_cast<const uint32_t*>(landed_p), out.data_ptr<img_t>(),
                               rdisp.data_ptr<disp_t>(), B, C, H, W, F);
        return;
      }
      const int64_t grid = fused_grid(fill, L.smem, smem_optin, threads, L.bands, sms);
      const at::Tensor simg = at::empty({grid * 2 * (F - 1) * C * W}, image.options());
      const at::Tensor sdisp = at::empty({grid * 2 * (F - 1) * W}, disparity.options());
      launch_maybe_dependent(dependent, fill, grid, threads, L.smem, stream, static_cast<const uint32_t*>(landed_p),
                             out.data_ptr<img_t>(), rdisp.data_ptr<disp_t>(), simg.data_ptr<img_t>(),
                             sdisp.data_ptr<disp_t>(), B, C, H, W, F, L.R, L.bands_per_image, L.masks_offset,
                             L.counts_offset, L.list_cap, L.slot_cap, L.map_offset, L.slot_img_offset,
                             L.slot_disp_offset);
    });
  });
  return fits;
}

std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor> render_cuda(const at::Tensor& image_in,
                                                                       const at::Tensor& disparity_in,
                                                                       double baseline, int64_t fill_iters) {
  check_render_inputs(image_in, disparity_in, baseline, fill_iters);
  TORCH_CHECK(image_in.is_cuda(), "image must be a CUDA tensor for the CUDA kernel");
  const c10::cuda::CUDAGuard guard(image_in.device());
  const at::Tensor image = image_in.contiguous();
  const at::Tensor disparity = disparity_in.contiguous();
  const int64_t B = image.size(0), C = image.size(1), H = image.size(2), W = image.size(3);
  at::Tensor out, rdisp, hole, valid;
  std::tie(out, rdisp, hole, valid) = empty_render_outputs(image, disparity);
  const int64_t N = B * H * W;
  if (N == 0) return {out, rdisp, hole, valid};
  const int F = effective_fill_iters(fill_iters, H, W);
  FillMode mode = cuda_fill_mode(B * H, W, F, false);
  if (mode == FillMode::kSplit) {
    if (render_split(image, disparity, out, rdisp, hole, valid, baseline, F)) return {out, rdisp, hole, valid};
    mode = FillMode::kFused;  // beyond the split forward's range: fused's (whose range is no wider: the pixel kernels)
  }
  if (mode == FillMode::kFused) {
    if (render_fused(image, disparity, out, rdisp, hole, valid, baseline, F)) return {out, rdisp, hole, valid};
    // beyond the fused kernel's range: auto's per-pass choice, else (fused named) the pixel kernels
    mode = cuda_fill_is_auto() ? cuda_fill_mode_unfused(B * H, false) : FillMode::kPixel;
  }
  const bool tiles = mode == FillMode::kTile && F <= kTileMaxFill;  // the tiles read the hole mask, no level map
  const bool bits = mode == FillMode::kBits && F >= 1 && F <= kBitsMaxFill;  // so do the bits kernels
  cudaStream_t stream = c10::cuda::getCurrentCUDAStream();

  int smem_optin = 0;
  C10_CUDA_CHECK(cudaDeviceGetAttribute(&smem_optin, cudaDevAttrMaxSharedMemoryPerBlockOptin, image.get_device()));
  const int64_t rows = B * H;
  // term and band modes: the splat lists each row's holes (column indices, at most W per row) for the passes
  const bool lists = (mode == FillMode::kTerm || mode == FillMode::kBand) && F > 0;
  // band mode: every pass in one launch, when F and the band's level map fit (else the term passes)
  BandLaunch band;
  bool use_band = false;
  if (mode == FillMode::kBand && F >= 1 && F <= kBandMaxFill) {
    int sms = 0;
    C10_CUDA_CHECK(cudaDeviceGetAttribute(&sms, cudaDevAttrMultiProcessorCount, image.get_device()));
    band = band_launch(B, H, W, F, sms, cuda_band_rows(), false);
    use_band = band.smem <= static_cast<size_t>(smem_optin);
  }
  at::Tensor band_img, band_disp;  // the bands' halo values
  if (use_band) {
    band_img = at::empty({band.bands * band.halo_rows * C * W}, image.options());
    band_disp = at::empty({band.bands * band.halo_rows * W}, disparity.options());
  }
  at::Tensor level;  // the per-pass kernels' level map (the tile, bits and band kernels keep theirs in the block)
  if (!tiles && !bits && !use_band) level = at::empty({B, 1, H, W}, image.options().dtype(at::kByte));
  HoleLists hl;
  at::Tensor hd;  // term and band modes: the holes' row distances, from the splat
  if (lists) {
    hl = empty_hole_lists(rows, W, image, "render");
    hd = at::empty({B, 1, H, W}, image.options().dtype(at::kByte));
  }

  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, image.scalar_type(), "render_cuda_image", [&] {
    using img_t = scalar_t;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disparity.scalar_type(), "render_cuda_disp", [&] {
      using disp_t = scalar_t;
      launch_splat_rows<img_t, disp_t>(
          image, disparity, out, rdisp, hole, valid, (tiles || bits || use_band) ? nullptr : level.data_ptr<uint8_t>(),
          lists ? hl.list.data_ptr<int>() : nullptr, lists ? hl.count.data_ptr<int>() : nullptr,
          lists ? hd.data_ptr<uint8_t>() : nullptr, baseline, !bits, F, nullptr, smem_optin, stream);
      if (bits) {
        const BitsLaunch L = bits_launch<img_t, disp_t>(B, H, W, F, F);
        auto fill = fill_bits_kernel<img_t, disp_t>;
        if (L.smem > 48 * 1024)
          allow_optin_smem(fill);
        fill<<<L.grid, kBitsThreads, L.smem, stream>>>(image.data_ptr<img_t>(), disparity.data_ptr<disp_t>(),
                                                       out.data_ptr<img_t>(), rdisp.data_ptr<disp_t>(),
                                                       hole.data_ptr<bool>(), B, C, H, W, F, L.values_bytes, L.slot);
        C10_CUDA_KERNEL_LAUNCH_CHECK();
        return;
      }
      if (tiles) {
        if (F > 0) {
          const TileLaunch L = tile_launch<img_t, disp_t>(B, C, H, W, F, 1);
          fill_tiles_kernel<img_t, disp_t><<<L.grid, kTileThreads, L.smem, stream>>>(
              image.data_ptr<img_t>(), disparity.data_ptr<disp_t>(), out.data_ptr<img_t>(), rdisp.data_ptr<disp_t>(),
              hole.data_ptr<bool>(), B, C, H, W, F, L.planes_per_chunk, L.slot);
          C10_CUDA_KERNEL_LAUNCH_CHECK();
        }
        return;
      }
      if (use_band) {
        auto fill = fill_band_kernel<img_t, disp_t>;
        if (band.smem > 48 * 1024)
          allow_optin_smem(fill);
        fill<<<blocks_for(band.bands, 1), kBandThreads, band.smem, stream>>>(
            hole.data_ptr<bool>(), hd.data_ptr<uint8_t>(), out.data_ptr<img_t>(), rdisp.data_ptr<disp_t>(),
            band_img.data_ptr<img_t>(), band_disp.data_ptr<disp_t>(), hl.list.data_ptr<int>(),
            hl.count.data_ptr<int>(), B, C, H, W, F, band.R, band.bands_per_image);
        C10_CUDA_KERNEL_LAUNCH_CHECK();
        return;
      }
      if (lists) {  // term: the levels with pass 1, then passes 2..F
        fill_list_levels_kernel<img_t, disp_t><<<blocks_for_rows(rows), kThreads, 0, stream>>>(
            hole.data_ptr<bool>(), hd.data_ptr<uint8_t>(), out.data_ptr<img_t>(), rdisp.data_ptr<disp_t>(),
            level.data_ptr<uint8_t>(), hl.list.data_ptr<int>(), hl.count.data_ptr<int>(), rows, C, H, W, F);
        C10_CUDA_KERNEL_LAUNCH_CHECK();
        for (int k = 2; k <= F; ++k) {
          fill_list_pass_kernel<img_t, disp_t><<<blocks_for_rows(rows), kThreads, 0, stream>>>(
              out.data_ptr<img_t>(), rdisp.data_ptr<disp_t>(), level.data_ptr<uint8_t>(), hl.list.data_ptr<int>(),
              hl.count.data_ptr<int>(), rows, C, H, W, k);
          C10_CUDA_KERNEL_LAUNCH_CHECK();
        }
        return;
      }
      const bool per_pixel = mode != FillMode::kGroup;  // tile, bits and fused beyond their range: per pixel
      for (int k = 1; k <= F; ++k) {
        if (per_pixel) {
          fill_pixel_pass_kernel<img_t, disp_t><<<blocks_for(N), kThreads, 0, stream>>>(
              image.data_ptr<img_t>(), disparity.data_ptr<disp_t>(), out.data_ptr<img_t>(),
              rdisp.data_ptr<disp_t>(), level.data_ptr<uint8_t>(), N, C, H, W, k, k == F);
        } else {
          fill_pass_kernel<img_t, disp_t><<<blocks_for((N + 15) / 16), kThreads, 0, stream>>>(
              image.data_ptr<img_t>(), disparity.data_ptr<disp_t>(), out.data_ptr<img_t>(),
              rdisp.data_ptr<disp_t>(), level.data_ptr<uint8_t>(), N, C, H, W, k, k == F);
        }
        C10_CUDA_KERNEL_LAUNCH_CHECK();
      }
    });
  });
  return {out, rdisp, hole, valid};
}

}  // namespace

TORCH_LIBRARY_IMPL(pseudostereo, CUDA, m) { m.impl("render", &render_cuda); }

}  // namespace pseudostereo
