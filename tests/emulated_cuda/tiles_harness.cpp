// The tile kernels of csrc/cuda/fill_tiles.cuh and fill_bits.cuh, the hole-list kernels of hole_lists.cuh (the
// term mode), the band kernels of fill_band.cuh, the splat of splat.cuh and the fused kernels of fused_forward.cuh
// and fused_backward.cuh, compiled for the host with shim.h and run as one block of kTileThreads (kBitsThreads,
// kThreads, kBandThreads, kFusedThreads) threads (tests/test_cuda_tiles_emulated.py).
#include "shim.h"
#include <torch/extension.h>
#include <memory>
#include <thread>
#include <vector>
#include "cuda/fill_band.cuh"
#include "cuda/fill_bits.cuh"
#include "cuda/fill_tiles.cuh"
#include "cuda/fill_warp.cuh"
#include "cuda/fill_warp_backward.cuh"
#include "cuda/fused_backward.cuh"
#include "cuda/fused_forward.cuh"
#include "cuda/hole_lists.cuh"
#include "cuda/splat.cuh"
#include "render_checks.h"
namespace pseudostereo {
// the block's dynamic shared memory (the kernels declare it extern)
alignas(16) unsigned char tile_smem[64 * 1024];    // fill_tiles.cuh
alignas(16) unsigned char bits_smem[96 * 1024];    // fill_bits.cuh's fill kernels
alignas(16) unsigned char gather_smem[48 * 1024];  // fill_bits.cuh's row gather
alignas(16) unsigned long long smem_keys[4160];    // splat.cuh's row z-buffer and won bits (W <= 4096)
alignas(16) unsigned char band_levels[64 * 1024];  // fill_band.cuh's level map
alignas(16) unsigned char fused_smem[512 * 1024];  // fused_forward.cuh's z-buffers, lists and masks
alignas(16) unsigned char warp_fill_smem[64 * 1024];  // fill_warp.cuh's and fill_warp_backward.cuh's

// Blocks an SM of an H100 or H200 for a fused kernel held to `by_registers` blocks by its registers, with smem bytes
// of dynamic shared memory: 228 KB an SM, 1 KB of it reserved per block, 227 KB the most one block may have.
int h200_blocks_per_sm(int64_t by_registers, size_t smem) {
  constexpr size_t sm_bytes = 228 * 1024, reserved = 1024, optin = 227 * 1024;
  if (smem > optin) return 0;
  return static_cast<int>(std::min<size_t>(by_registers, sm_bytes / (smem + reserved)));
}

// fused_band_rows' blocks an SM in the emulated launches: 3 (on an H200 the fused forward holds 2 since 2026-12-22,
// the fused backward 4); the band height only partitions the work, the results are the same for any.
int emulated_fused_blocks_per_sm(size_t smem) { return h200_blocks_per_sm(3, smem); }

// The own rows fused_launch (backward: fused_backward_launch) chooses for a [B, ., H, W] launch on `sms` SMs that
// hold `by_registers` blocks each, as far as shared memory allows.
int64_t fused_rows(int64_t B, int64_t H, int64_t W, int64_t F, bool backward, int64_t rows, int64_t sms,
                   int64_t by_registers) {
  const auto per_sm = [&](size_t smem) { return h200_blocks_per_sm(by_registers, smem); };
  const int f = static_cast<int>(F);
  if (backward) return fused_backward_launch(B, H, W, f, rows, sms, per_sm).R;
  return fused_launch(B, H, W, f, rows, sms, per_sm).R;
}
// The FusedDivider quotients of n = 0 .. count - 1 and of n from 2^31 - count to 2^31 - 1 by d, as an int64 tensor.
torch::Tensor fused_div(int64_t d, int64_t count) {
  const FusedDivider by(static_cast<uint32_t>(d));
  auto out = torch::empty({2 * count}, torch::kInt64);
  auto* q = out.data_ptr<int64_t>();
  for (int64_t i = 0; i < count; ++i) {
    q[i] = by.div(static_cast<uint32_t>(i));
    q[count + i] = by.div(static_cast<uint32_t>((int64_t{1} << 31) - count + i));
  }
  return out;
}
}  // namespace pseudostereo
using namespace pseudostereo;

// Runs f once on each of `threads` threads, with a barrier for __syncthreads and one per warp for the ballots.
template <typename F>
void run_block(int threads, F f) {
  TORCH_CHECK(threads % 32 == 0 && threads / 32 <= kEmuMaxWarps, "run_block: ", threads, " threads");
  std::barrier<> bar(threads);
  emu_barrier = &bar;
  blockDim.x = static_cast<unsigned>(threads);
  std::vector<std::unique_ptr<std::barrier<>>> warp_bars;
  for (int w = 0; w < threads / 32; ++w) {
    warp_bars.push_back(std::make_unique<std::barrier<>>(32));
    emu_warp_barrier[w] = warp_bars.back().get();
    emu_ballot[w].store(0);
  }
  std::vector<std::thread> ts;
  for (int t = 0; t < threads; ++t) ts.emplace_back([&, t] { threadIdx.x = t; f(); });
  for (auto& t : ts) t.join();
}

// Extra-gradient scratch shaped like `like`, in acc_t, NaN where not written: a read of an unwritten entry shows
// in the result.
template <typename acc_t>
at::Tensor nan_scratch(const at::Tensor& like) {
  return at::full(like.sizes(), NAN, like.options().dtype(c10::CppTypeToScalarType<acc_t>::value));
}

// Forward fill: out and rdisp hold the splat (render with fill_iters=0) and are filled in place, by the tile
// kernel or (bits) the bits kernel.
void fwd(at::Tensor image, at::Tensor disp, at::Tensor out, at::Tensor rdisp, at::Tensor hole, int64_t F, bool bits) {
  const int64_t B = image.size(0), C = image.size(1), H = image.size(2), W = image.size(3);
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, image.scalar_type(), "i", [&] {
    using img_t = scalar_t;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disp.scalar_type(), "d", [&] {
      using disp_t = scalar_t;
      if (bits) {
        const BitsLaunch L = bits_launch<img_t, disp_t>(B, H, W, F, F);
        TORCH_CHECK(L.smem <= sizeof(bits_smem), "bits tile needs ", L.smem, " bytes of shared memory");
        run_block(kBitsThreads, [&] {
          fill_bits_kernel<img_t, disp_t>(image.data_ptr<img_t>(), disp.data_ptr<disp_t>(), out.data_ptr<img_t>(),
                                          rdisp.data_ptr<disp_t>(), hole.data_ptr<bool>(), B, C, H, W, F,
                                          L.values_bytes, L.slot);
        });
        return;
      }
      const TileLaunch L = tile_launch<img_t, disp_t>(B, C, H, W, F, 1);
      TORCH_CHECK(L.smem <= sizeof(tile_smem), "tile needs ", L.smem, " bytes of shared memory");
      run_block(kTileThreads, [&] {
        fill_tiles_kernel<img_t, disp_t>(image.data_ptr<img_t>(), disp.data_ptr<disp_t>(), out.data_ptr<img_t>(),
                                         rdisp.data_ptr<disp_t>(), hole.data_ptr<bool>(), B, C, H, W, F,
                                         L.planes_per_chunk, L.slot);
      });
    });
  });
}

// Backward: the tile (or bits) kernel, then the row gather (bits: the shared-memory one, with room for two
// planes per chunk, so that most cases take several chunks). Returns (grad_image, grad_disparity).
std::vector<at::Tensor> bwd(at::Tensor grad, at::Tensor grad_d, at::Tensor disp, at::Tensor hole, at::Tensor valid,
                            double baseline, int64_t F, bool bits) {
  const int64_t B = grad.size(0), C = grad.size(1), H = grad.size(2), W = grad.size(3);
  at::Tensor gimg = at::empty_like(grad), gdisp = at::empty_like(grad_d);
  at::Tensor flags = at::full({B, 1, H, W}, 77, hole.options().dtype(at::kByte));  // 77: not written
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, grad.scalar_type(), "i", [&] {
    using img_t = scalar_t;
    using ia = at::opmath_type<img_t>;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disp.scalar_type(), "d", [&] {
      using disp_t = scalar_t;
      using da = at::opmath_type<disp_t>;
      at::Tensor e = nan_scratch<ia>(grad), ed = nan_scratch<da>(grad_d);
      uint8_t* fl = F > 0 ? flags.data_ptr<uint8_t>() : nullptr;
      if (F > 0 && bits) {
        const BitsLaunch L = bits_launch<img_t, disp_t>(B, H, W, F, 2 * F + 1);
        TORCH_CHECK(L.smem <= sizeof(bits_smem), "bits tile needs ", L.smem, " bytes of shared memory");
        run_block(kBitsThreads, [&] {
          fill_bits_backward_kernel<img_t, disp_t>(grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(),
                                                   e.data_ptr<ia>(), ed.data_ptr<da>(), hole.data_ptr<bool>(), fl, B,
                                                   C, H, W, F, L.values_bytes, L.slot);
        });
      } else if (F > 0) {
        const TileLaunch L = tile_launch<img_t, disp_t>(B, C, H, W, 2 * F + 1, 2);
        TORCH_CHECK(L.smem <= sizeof(tile_smem), "tile needs ", L.smem, " bytes of shared memory");
        run_block(kTileThreads, [&] {
          fill_backward_tiles_kernel<img_t, disp_t>(grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(),
                                                    e.data_ptr<ia>(), ed.data_ptr<da>(), hole.data_ptr<bool>(), fl,
                                                    B, C, H, W, F, L.planes_per_chunk, L.slot);
        });
      }
      if (F > 0) TORCH_CHECK(!(flags == 77).any().item<bool>(), "flags not all written");
      if (bits) {
        const GatherLaunch G = gather_launch<img_t, disp_t>(C, W, (W * 5 + 15) / 16 * 16 + 2 * W * 8);
        TORCH_CHECK(G.planes_per_chunk > 0 && G.smem <= sizeof(gather_smem), "a row does not fit the gather");
        run_block(kBitsThreads, [&] {
          gather_rows_smem_kernel<img_t, disp_t>(grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(), e.data_ptr<ia>(),
                                                 ed.data_ptr<da>(), disp.data_ptr<disp_t>(), valid.data_ptr<bool>(), fl,
                                                 gimg.data_ptr<img_t>(), gdisp.data_ptr<disp_t>(), B * H, C, H, W,
                                                 static_cast<float>(baseline), G.planes_per_chunk, G.slot);
        });
        return;
      }
      run_block(kTileThreads, [&] {
        gather_rows_kernel<img_t, disp_t>(grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(), e.data_ptr<ia>(),
                                          ed.data_ptr<da>(), disp.data_ptr<disp_t>(), valid.data_ptr<bool>(), fl,
                                          gimg.data_ptr<img_t>(), gdisp.data_ptr<disp_t>(), B * H, C, H, W,
                                          static_cast<float>(baseline));
      });
    });
  });
  return {gimg, gdisp};
}

// Per-row hole lists of a hole mask and the term mode's levels, by hole_lists.cuh's list_row_holes and
// list_hole_levels, each one launch of kThreads threads.
struct Lists {
  at::Tensor level, hole_list, hole_count;
};
Lists list_levels(const at::Tensor& hole, int F) {
  const int64_t B = hole.size(0), H = hole.size(2), W = hole.size(3);
  Lists L;
  L.level = at::full({B, 1, H, W}, 77, hole.options().dtype(at::kByte));  // 77: a level no kernel wrote
  L.hole_list = at::full({B * H * W}, -1, hole.options().dtype(at::kInt));
  L.hole_count = at::full({B * H}, -1, hole.options().dtype(at::kInt));
  at::Tensor hd = at::full({B, 1, H, W}, 77, hole.options().dtype(at::kByte));
  run_block(kThreads, [&] {
    list_row_holes(hole.data_ptr<bool>(), hd.data_ptr<uint8_t>(), L.level.data_ptr<uint8_t>(),
                   L.hole_list.data_ptr<int>(), L.hole_count.data_ptr<int>(), B * H, W, F);
  });
  run_block(kThreads, [&] {
    list_hole_levels(hd.data_ptr<uint8_t>(), L.level.data_ptr<uint8_t>(), L.hole_list.data_ptr<int>(),
                     L.hole_count.data_ptr<int>(), B * H, H, W, F);
  });
  return L;
}

// The fill levels of a hole mask: by fill_level's ring scan, or (separable) by the term kernels' two steps.
at::Tensor levels(at::Tensor hole, int64_t F, bool separable) {
  if (separable) return list_levels(hole, static_cast<int>(F)).level;
  const int64_t B = hole.size(0), H = hole.size(2), W = hole.size(3), HW = H * W;
  at::Tensor level = at::empty({B, 1, H, W}, hole.options().dtype(at::kByte));
  uint8_t* lev = level.data_ptr<uint8_t>();
  const bool* hl = hole.data_ptr<bool>();
  for (int64_t b = 0; b < B; ++b)
    for (int64_t y = 0; y < H; ++y)
      for (int64_t x = 0; x < W; ++x) lev[b * HW + y * W + x] = fill_level(hl + b * HW, H, W, y, x, static_cast<int>(F));
  return level;
}

// The hole lists of a hole mask, as (hole_list, hole_count): each row's hole columns, in increasing order.
std::vector<at::Tensor> hole_lists(at::Tensor hole, int64_t F) {
  const Lists L = list_levels(hole, static_cast<int>(F));
  return {L.hole_list, L.hole_count};
}

// The CUDA term backward: the hole lists and levels, the passes k = F .. 1 (fill_backward_term_list_kernel, one
// launch of kThreads threads each), then the gather's per-pixel steps (render_common.h's
// gather_backward_term_pixel) over every pixel. The terms start as NaN, so a read of one that no pass wrote
// shows in the result.
std::vector<at::Tensor> bwd_term(at::Tensor grad, at::Tensor grad_d, at::Tensor disp, at::Tensor hole,
                                 at::Tensor valid, double baseline, int64_t fill_iters) {
  const int64_t B = grad.size(0), C = grad.size(1), H = grad.size(2), W = grad.size(3), HW = H * W;
  const int F = effective_fill_iters(fill_iters, H, W);
  at::Tensor gimg = at::empty_like(grad), gdisp = at::empty_like(grad_d);
  const Lists L = list_levels(hole, F);
  uint8_t* lev = L.level.data_ptr<uint8_t>();
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, grad.scalar_type(), "i", [&] {
    using img_t = scalar_t;
    using ia = at::opmath_type<img_t>;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disp.scalar_type(), "d", [&] {
      using disp_t = scalar_t;
      using da = at::opmath_type<disp_t>;
      at::Tensor e = nan_scratch<ia>(grad), ed = nan_scratch<da>(grad_d);
      const img_t* g = grad.data_ptr<img_t>();
      const disp_t* gd = grad_d.data_ptr<disp_t>();
      ia* ep = e.data_ptr<ia>();
      da* edp = ed.data_ptr<da>();
      for (int k = F; k >= 1; --k)
        run_block(kThreads, [&] {
          fill_backward_term_list_kernel<img_t, disp_t>(g, gd, ep, edp, lev, L.hole_list.data_ptr<int>(),
                                                        L.hole_count.data_ptr<int>(), B * H, C, H, W, k, F);
        });
      const disp_t* dp = disp.data_ptr<disp_t>();
      const bool* vp = valid.data_ptr<bool>();
      const float bl = static_cast<float>(baseline);
      for (int64_t b = 0; b < B; ++b)
        for (int64_t y = 0; y < H; ++y)
          for (int64_t x = 0; x < W; ++x) {
            const int64_t i = b * HW + y * W + x;
            const int64_t t = vp[i] ? target_column(x, bl, static_cast<float>(dp[i]), W) : -1;
            gather_backward_term_pixel<img_t, ia>(g + b * C * HW, ep + b * C * HW, gimg.data_ptr<img_t>() + b * C * HW,
                                                  C, HW, lev + b * HW, H, W, y, x, t, F);
            gather_backward_term_pixel<disp_t, da>(gd + b * HW, edp + b * HW, gdisp.data_ptr<disp_t>() + b * HW, 1,
                                                   HW, lev + b * HW, H, W, y, x, t, F);
          }
    });
  });
  return {gimg, gdisp};
}

// splat_rows_kernel (splat.cuh) as render_kernel.cu launches it: min(kThreads, W rounded up to 32) threads, the
// row's keys in shared memory or (global_keys, or W too large for smem_keys) in global scratch, with or without
// the term mode's hole lists (which, with fill_iters > 0, come with the row distances and the holes started as
// their source pixels). Returns rendered, rendered_disparity, hole, valid, level, hole_list, hole_count, hd; the
// outputs start as NaN / 77 / true / -1, so an entry the kernel does not write shows.
struct Splat {
  at::Tensor out, rdisp, hole, valid, level, hole_list, hole_count, hd;
  int F;
};
Splat run_splat(const at::Tensor& image, const at::Tensor& disp, double baseline, bool lists, bool global_keys,
                int64_t fill_iters) {
  const int64_t B = image.size(0), C = image.size(1), H = image.size(2), W = image.size(3), rows = B * H;
  const auto flag = image.options().dtype(at::kBool);
  Splat S;
  S.F = effective_fill_iters(fill_iters, H, W);
  const bool hd = lists && S.F > 0;
  S.out = at::full(image.sizes(), NAN, image.options());
  S.rdisp = at::full(disp.sizes(), NAN, disp.options());
  S.hole = at::ones({B, 1, H, W}, flag);
  S.valid = at::ones({B, 1, H, W}, flag);
  S.level = at::full({B, 1, H, W}, 77, image.options().dtype(at::kByte));
  S.hole_list = at::full({lists ? rows * W : 0}, -1, image.options().dtype(at::kInt));
  S.hole_count = at::full({lists ? rows : 0}, -1, image.options().dtype(at::kInt));
  S.hd = at::full({hd ? B : 0, 1, H, W}, 77, image.options().dtype(at::kByte));
  const bool use_smem = !global_keys && splat_smem_bytes(W, true) <= sizeof(smem_keys);
  TORCH_CHECK(splat_smem_bytes(W, use_smem) <= sizeof(smem_keys), "run_splat: W ", W, " is too large for smem_keys");
  at::Tensor scratch = at::full({use_smem ? 0 : rows * W}, -1, image.options().dtype(at::kLong));
  const int threads = static_cast<int>(std::min<int64_t>(kThreads, ((W + 31) / 32) * 32));
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, image.scalar_type(), "i", [&] {
    using img_t = scalar_t;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disp.scalar_type(), "d", [&] {
      using disp_t = scalar_t;
      run_block(threads, [&] {
        splat_rows_kernel_for<img_t, disp_t>(W)(
            image.data_ptr<img_t>(), disp.data_ptr<disp_t>(), S.out.data_ptr<img_t>(), S.rdisp.data_ptr<disp_t>(),
            S.hole.data_ptr<bool>(), S.valid.data_ptr<bool>(), S.level.data_ptr<uint8_t>(),
            use_smem ? nullptr : reinterpret_cast<unsigned long long*>(scratch.data_ptr<int64_t>()),
            lists ? S.hole_list.data_ptr<int>() : nullptr, lists ? S.hole_count.data_ptr<int>() : nullptr,
            hd ? S.hd.data_ptr<uint8_t>() : nullptr, rows, C, H, W, static_cast<float>(baseline), true, S.F, nullptr);
      });
    });
  });
  return S;
}

std::vector<at::Tensor> splat(at::Tensor image, at::Tensor disp, double baseline, bool lists, bool global_keys,
                              int64_t fill_iters) {
  const Splat S = run_splat(image, disp, baseline, lists, global_keys, fill_iters);
  return {S.out, S.rdisp, S.hole, S.valid, S.level, S.hole_list, S.hole_count, S.hd};
}

// The whole term forward as render_kernel.cu runs it: the splat with its hole lists, then
// fill_list_levels_kernel and fill_list_pass_kernel (k = 2..F), one launch of kThreads threads each. Returns
// rendered, rendered_disparity, hole, valid.
std::vector<at::Tensor> fwd_term(at::Tensor image, at::Tensor disp, double baseline, int64_t fill_iters,
                                 bool global_keys) {
  const int64_t B = image.size(0), C = image.size(1), H = image.size(2), W = image.size(3), rows = B * H;
  Splat S = run_splat(image, disp, baseline, true, global_keys, fill_iters);
  const int F = S.F;
  if (F > 0)
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, image.scalar_type(), "i", [&] {
      using img_t = scalar_t;
      AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disp.scalar_type(), "d", [&] {
        using disp_t = scalar_t;
        run_block(kThreads, [&] {
          fill_list_levels_kernel<img_t, disp_t>(S.hole.data_ptr<bool>(), S.hd.data_ptr<uint8_t>(),
                                                 S.out.data_ptr<img_t>(), S.rdisp.data_ptr<disp_t>(),
                                                 S.level.data_ptr<uint8_t>(), S.hole_list.data_ptr<int>(),
                                                 S.hole_count.data_ptr<int>(), rows, C, H, W, F);
        });
        for (int k = 2; k <= F; ++k)
          run_block(kThreads, [&] {
            fill_list_pass_kernel<img_t, disp_t>(S.out.data_ptr<img_t>(), S.rdisp.data_ptr<disp_t>(),
                                                 S.level.data_ptr<uint8_t>(), S.hole_list.data_ptr<int>(),
                                                 S.hole_count.data_ptr<int>(), rows, C, H, W, k);
          });
      });
    });
  return {S.out, S.rdisp, S.hole, S.valid};
}

// The band forward as render_kernel.cu runs it: the term splat, then fill_band_kernel with `rows` own rows per
// band (band_launch's choice for 132 SMs when 0), one launch of kBandThreads threads. The halo scratch starts as
// NaN, so a read of an entry that no pass wrote shows in the result. Returns rendered, rendered_disparity, hole,
// valid.
std::vector<at::Tensor> fwd_band(at::Tensor image, at::Tensor disp, double baseline, int64_t fill_iters,
                                 bool global_keys, int64_t rows) {
  const int64_t B = image.size(0), C = image.size(1), H = image.size(2), W = image.size(3);
  Splat S = run_splat(image, disp, baseline, true, global_keys, fill_iters);
  const int F = S.F;
  TORCH_CHECK(F >= 1 && F <= kBandMaxFill, "fwd_band: fill_iters ", F, " is outside the band fill's range");
  const BandLaunch L = band_launch(B, H, W, F, 132, rows, false);
  TORCH_CHECK(L.smem <= sizeof(band_levels), "the band needs ", L.smem, " bytes of shared memory");
  at::Tensor simg = at::full({L.bands * L.halo_rows * C * W}, NAN, image.options());
  at::Tensor sdisp = at::full({L.bands * L.halo_rows * W}, NAN, disp.options());
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, image.scalar_type(), "i", [&] {
    using img_t = scalar_t;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disp.scalar_type(), "d", [&] {
      using disp_t = scalar_t;
      run_block(kBandThreads, [&] {
        fill_band_kernel<img_t, disp_t>(S.hole.data_ptr<bool>(), S.hd.data_ptr<uint8_t>(), S.out.data_ptr<img_t>(),
                                        S.rdisp.data_ptr<disp_t>(), simg.data_ptr<img_t>(), sdisp.data_ptr<disp_t>(),
                                        S.hole_list.data_ptr<int>(), S.hole_count.data_ptr<int>(), B, C, H, W, F, L.R,
                                        L.bands_per_image);
      });
    });
  });
  return {S.out, S.rdisp, S.hole, S.valid};
}

// The fused forward as render_kernel.cu runs it: one launch of render_fused_kernel with `rows` own rows per band
// (fused_band_rows' choice for 132 SMs when 0). The outputs and the halo scratch start as NaN (the masks as
// true), so an entry that the kernel leaves unwritten, or a read of scratch that no pass wrote, shows in the
// result. Returns rendered, rendered_disparity, hole, valid.
std::vector<at::Tensor> fwd_fused(at::Tensor image, at::Tensor disp, double baseline, int64_t fill_iters,
                                  int64_t rows) {
  check_render_inputs(image, disp, baseline, fill_iters);
  image = image.contiguous();
  disp = disp.contiguous();
  const int64_t B = image.size(0), C = image.size(1), H = image.size(2), W = image.size(3);
  const int F = effective_fill_iters(fill_iters, H, W);
  TORCH_CHECK(F <= kFusedMaxFill && W <= kFusedMaxWidth, "fwd_fused: outside the fused forward's range");
  const FusedLaunch L = fused_launch(B, H, W, F, rows, 132, emulated_fused_blocks_per_sm);
  TORCH_CHECK(L.smem <= sizeof(fused_smem), "the fused forward needs ", L.smem, " bytes of shared memory");
  at::Tensor out = at::full(image.sizes(), NAN, image.options());
  at::Tensor rdisp = at::full(disp.sizes(), NAN, disp.options());
  at::Tensor hole = at::ones(disp.sizes(), disp.options().dtype(at::kBool));
  at::Tensor valid = at::ones(disp.sizes(), disp.options().dtype(at::kBool));
  const int64_t side = F > 0 ? 2 * (F - 1) : 0;
  at::Tensor simg = at::full({side * C * W}, NAN, image.options());
  at::Tensor sdisp = at::full({side * W}, NAN, disp.options());
  if (B * H * W == 0) return {out, rdisp, hole, valid};
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, image.scalar_type(), "i", [&] {
    using img_t = scalar_t;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disp.scalar_type(), "d", [&] {
      using disp_t = scalar_t;
      run_block(kFusedThreads, [&] {
        render_fused_kernel<img_t, disp_t>(image.data_ptr<img_t>(), disp.data_ptr<disp_t>(), out.data_ptr<img_t>(),
                                           rdisp.data_ptr<disp_t>(), hole.data_ptr<bool>(), valid.data_ptr<bool>(),
                                           simg.data_ptr<img_t>(), sdisp.data_ptr<disp_t>(), B, C, H, W,
                                           static_cast<float>(baseline), F, L.R, L.bands_per_image,
                                           L.winners_offset, L.masks_offset, L.counts_offset, nullptr);
      });
    });
  });
  return {out, rdisp, hole, valid};
}

// The split forward's splat as render_split launches it: render_fused_kernel<..., true> (bands of S.R own rows, no
// halo) or, with rows_splat, splat_rows_kernel (a block a row, keys in shared memory where they fit smem_keys, else in
// global scratch), writing the outputs and the landed masks.
template <typename img_t, typename disp_t>
void split_splat_emulated(const at::Tensor& image, const at::Tensor& disp, at::Tensor& out, at::Tensor& rdisp,
                          at::Tensor& hole, at::Tensor& valid, uint32_t* landed_p, double baseline, int F,
                          const FusedLaunch& S, bool rows_splat) {
  const int64_t B = image.size(0), C = image.size(1), H = image.size(2), W = image.size(3);
  if (rows_splat) {  // splat_rows_kernel as render_split launches it at wide rows
    const bool use_smem = splat_smem_bytes(W, true) <= sizeof(smem_keys);
    at::Tensor scratch = at::full({use_smem ? 0 : B * H * W}, -1, image.options().dtype(at::kLong));
    run_block(static_cast<int>(std::min<int64_t>(kThreads, ((W + 31) / 32) * 32)), [&] {
      splat_rows_kernel_for<img_t, disp_t>(W)(
          image.data_ptr<img_t>(), disp.data_ptr<disp_t>(), out.data_ptr<img_t>(), rdisp.data_ptr<disp_t>(),
          hole.data_ptr<bool>(), valid.data_ptr<bool>(), nullptr,
          use_smem ? nullptr : reinterpret_cast<unsigned long long*>(scratch.data_ptr<int64_t>()), nullptr,
          nullptr, nullptr, B * H, C, H, W, static_cast<float>(baseline), true, F, landed_p);
    });
  } else {
    run_block(kFusedThreads, [&] {
      render_fused_kernel<img_t, disp_t, true>(
          image.data_ptr<img_t>(), disp.data_ptr<disp_t>(), out.data_ptr<img_t>(), rdisp.data_ptr<disp_t>(),
          hole.data_ptr<bool>(), valid.data_ptr<bool>(), nullptr, nullptr, B, C, H, W,
          static_cast<float>(baseline), F, S.R, S.bands_per_image, S.winners_offset, S.masks_offset,
          S.counts_offset, landed_p);
    });
  }
}

// The split forward as render_kernel.cu runs it: render_fused_kernel<..., true> (bands of `rows` own rows, no halo)
// writing the outputs and the landed masks, then render_split_fill_kernel with bands of `fill_rows` own rows (each
// fused_launch's or split_fill_launch's choice for 132 SMs when 0). Outputs and scratch start as NaN and the landed
// masks as all ones, so an entry left unwritten shows. fill_iters must be at least 1. fill_threads: the fill's
// block, 256 or 128 (kSplitFillSmallThreads); list_cap > 0: pass lists of at most that many entries instead of the
// launch's (so that levels overflow them and their passes run from the mask words); rows_splat: splat_rows_kernel
// (a block a row, keys in shared memory where they fit smem_keys, else in global scratch) as the splat instead;
// slots: 0 for no value slots in the fill, -1 for the launch's, n > 0 for at most n of them (so that levels
// overflow them).
std::vector<at::Tensor> fwd_split(at::Tensor image, at::Tensor disp, double baseline, int64_t fill_iters,
                                  int64_t rows, int64_t fill_rows, int64_t fill_threads, int64_t list_cap,
                                  bool rows_splat, int64_t slots) {
  check_render_inputs(image, disp, baseline, fill_iters);
  image = image.contiguous();
  disp = disp.contiguous();
  const int64_t B = image.size(0), C = image.size(1), H = image.size(2), W = image.size(3);
  const int F = effective_fill_iters(fill_iters, H, W);
  TORCH_CHECK(F >= 1 && F <= kFusedMaxFill && W <= kFusedMaxWidth, "fwd_split: outside the split forward's range");
  const FusedLaunch S = fused_launch(B, H, W, 0, rows, 132, emulated_fused_blocks_per_sm);
  TORCH_CHECK(fill_threads == kFusedThreads || fill_threads == kSplitFillSmallThreads, "fwd_split: fill_threads");
  const int threads = static_cast<int>(fill_threads);
  size_t img_bytes = 0, disp_bytes = 0;
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, image.scalar_type(), "i", [&] {
    img_bytes = slots != 0 ? C * sizeof(scalar_t) : 0;
  });
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disp.scalar_type(), "d", [&] {
    disp_bytes = slots != 0 ? sizeof(scalar_t) : 0;
  });
  const FusedLaunch L =
      split_fill_launch(B, H, W, F, fill_rows, 132, emulated_fused_blocks_per_sm, threads, img_bytes, disp_bytes);
  const int64_t cap = list_cap > 0 ? std::min(list_cap, L.list_cap) : L.list_cap;  // (within the buffer)
  const int64_t slot_cap = slots > 0 ? std::min(slots, L.slot_cap) : L.slot_cap;    // (within the slots)
  TORCH_CHECK((rows_splat || S.smem <= sizeof(fused_smem)) && L.smem <= sizeof(fused_smem),
              "the split forward needs ", S.smem, " and ", L.smem, " bytes of shared memory");
  at::Tensor out = at::full(image.sizes(), NAN, image.options());
  at::Tensor rdisp = at::full(disp.sizes(), NAN, disp.options());
  at::Tensor hole = at::ones(disp.sizes(), disp.options().dtype(at::kBool));
  at::Tensor valid = at::ones(disp.sizes(), disp.options().dtype(at::kBool));
  at::Tensor landed = at::full({B * H * ((W + 31) / 32)}, -1, image.options().dtype(at::kInt));
  at::Tensor simg = at::full({2 * (F - 1) * C * W}, NAN, image.options());
  at::Tensor sdisp = at::full({2 * (F - 1) * W}, NAN, disp.options());
  if (B * H * W == 0) return {out, rdisp, hole, valid};
  uint32_t* const landed_p = reinterpret_cast<uint32_t*>(landed.data_ptr<int>());
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, image.scalar_type(), "i", [&] {
    using img_t = scalar_t;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disp.scalar_type(), "d", [&] {
      using disp_t = scalar_t;
      split_splat_emulated<img_t, disp_t>(image, disp, out, rdisp, hole, valid, landed_p, baseline, F, S, rows_splat);
      run_block(threads, [&] {
        auto fill = slot_cap > 0 ? render_split_fill_kernel<img_t, disp_t, kFusedThreads, true>
                                 : render_split_fill_kernel<img_t, disp_t, kFusedThreads, false>;
        fill(landed_p, out.data_ptr<img_t>(), rdisp.data_ptr<disp_t>(), simg.data_ptr<img_t>(),
             sdisp.data_ptr<disp_t>(), B, C, H, W, F, L.R, L.bands_per_image, L.masks_offset, L.counts_offset, cap,
             slot_cap, L.map_offset, L.slot_img_offset, L.slot_disp_offset);
      });
    });
  });
  return {out, rdisp, hole, valid};
}

// The split forward with the warp fill (fill_warp.cuh) as render_split runs it under PSEUDOSTEREO_CUDA_SPLIT_FILL=warp:
// the splat as fwd_split's (bands of `rows` own rows, or rows_splat), then render_warp_fill_kernel as one block of
// kWarpFillTileWarps warps (which takes the tiles in turn), with value slots where slots and C is 1 or 3 (as the
// launch: PSEUDOSTEREO_CUDA_FILL_SLOTS). Outputs start as NaN and the landed masks as all ones, as in fwd_split.
std::vector<at::Tensor> fwd_split_warp(at::Tensor image, at::Tensor disp, double baseline, int64_t fill_iters,
                                       int64_t rows, bool rows_splat, bool slots) {
  check_render_inputs(image, disp, baseline, fill_iters);
  image = image.contiguous();
  disp = disp.contiguous();
  const int64_t B = image.size(0), C = image.size(1), H = image.size(2), W = image.size(3);
  const int F = effective_fill_iters(fill_iters, H, W);
  TORCH_CHECK(F >= 1 && F <= kWarpFillMaxFill && W <= kFusedMaxWidth, "fwd_split_warp: outside the warp fill's range");
  const bool warp_slots = slots && (C == 1 || C == 3);
  const FusedLaunch S = fused_launch(B, H, W, 0, rows, 132, emulated_fused_blocks_per_sm);
  TORCH_CHECK(rows_splat || S.smem <= sizeof(fused_smem), "the split splat needs ", S.smem, " bytes");
  at::Tensor out = at::full(image.sizes(), NAN, image.options());
  at::Tensor rdisp = at::full(disp.sizes(), NAN, disp.options());
  at::Tensor hole = at::ones(disp.sizes(), disp.options().dtype(at::kBool));
  at::Tensor valid = at::ones(disp.sizes(), disp.options().dtype(at::kBool));
  at::Tensor landed = at::full({B * H * ((W + 31) / 32)}, -1, image.options().dtype(at::kInt));
  if (B * H * W == 0) return {out, rdisp, hole, valid};
  uint32_t* const landed_p = reinterpret_cast<uint32_t*>(landed.data_ptr<int>());
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, image.scalar_type(), "i", [&] {
    using img_t = scalar_t;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disp.scalar_type(), "d", [&] {
      using disp_t = scalar_t;
      split_splat_emulated<img_t, disp_t>(image, disp, out, rdisp, hole, valid, landed_p, baseline, F, S, rows_splat);
      TORCH_CHECK(warp_fill_smem_layout(C, sizeof(img_t), sizeof(disp_t), warp_slots).bytes <= sizeof(warp_fill_smem),
                  "fwd_split_warp: shared memory");
      run_block(32 * kWarpFillTileWarps, [&] {
        auto kernel = warp_slots ? render_warp_fill_kernel<img_t, disp_t, true>
                                 : render_warp_fill_kernel<img_t, disp_t, false>;
        kernel(landed_p, out.data_ptr<img_t>(), rdisp.data_ptr<disp_t>(), B, C, H, W, F);
      });
    });
  });
  return {out, rdisp, hole, valid};
}

// The band backward as render_backward_kernel.cu runs it: list_row_holes (row_list_kernel, without the level
// map), then fill_band_backward_kernel with `rows` own rows per band (band_launch's choice for 132 SMs when 0).
// The terms and the halo scratch start as NaN, so a read of an entry no pass wrote shows. Returns (grad_image,
// grad_disparity).
std::vector<at::Tensor> bwd_band(at::Tensor grad, at::Tensor grad_d, at::Tensor disp, at::Tensor hole,
                                 at::Tensor valid, double baseline, int64_t fill_iters, int64_t rows) {
  const int64_t B = grad.size(0), C = grad.size(1), H = grad.size(2), W = grad.size(3);
  const int F = effective_fill_iters(fill_iters, H, W);
  TORCH_CHECK(F >= 1 && F <= kBandMaxFill, "bwd_band: fill_iters ", F, " is outside the band fill's range");
  const BandLaunch L = band_launch(B, H, W, F, 132, rows, true);
  TORCH_CHECK(L.smem <= sizeof(band_levels), "the band needs ", L.smem, " bytes of shared memory");
  at::Tensor gimg = at::full(grad.sizes(), NAN, grad.options()), gdisp = at::full(grad_d.sizes(), NAN, grad_d.options());
  at::Tensor hd = at::full({B, 1, H, W}, 77, hole.options().dtype(at::kByte));
  at::Tensor hole_list = at::full({B * H * W}, -1, hole.options().dtype(at::kInt));
  at::Tensor hole_count = at::full({B * H}, -1, hole.options().dtype(at::kInt));
  run_block(kThreads, [&] {
    list_row_holes(hole.data_ptr<bool>(), hd.data_ptr<uint8_t>(), nullptr, hole_list.data_ptr<int>(),
                   hole_count.data_ptr<int>(), B * H, W, F);
  });
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, grad.scalar_type(), "i", [&] {
    using img_t = scalar_t;
    using ia = at::opmath_type<img_t>;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disp.scalar_type(), "d", [&] {
      using disp_t = scalar_t;
      using da = at::opmath_type<disp_t>;
      at::Tensor e = nan_scratch<ia>(grad), ed = nan_scratch<da>(grad_d);
      at::Tensor st = at::full({L.bands * L.halo_rows * C * W}, NAN, e.options());
      at::Tensor st_d = at::full({L.bands * L.halo_rows * W}, NAN, ed.options());
      run_block(kBandThreads, [&] {
        fill_band_backward_kernel<img_t, disp_t>(
            grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(), disp.data_ptr<disp_t>(), valid.data_ptr<bool>(),
            hd.data_ptr<uint8_t>(), hole_list.data_ptr<int>(), hole_count.data_ptr<int>(), e.data_ptr<ia>(),
            ed.data_ptr<da>(), st.data_ptr<ia>(), st_d.data_ptr<da>(), gimg.data_ptr<img_t>(),
            gdisp.data_ptr<disp_t>(), B, C, H, W, F, L.R, L.bands_per_image, static_cast<float>(baseline));
      });
    });
  });
  return {gimg, gdisp};
}

// The fused backward as render_backward_kernel.cu runs it: one launch of render_fused_backward_kernel with `rows`
// own rows per band (fused_band_rows' choice for 132 SMs when 0). The gradients and the term scratch start
// as NaN, so an entry left unwritten, or a term read before a pass wrote it, shows in the result.
std::vector<at::Tensor> bwd_fused(at::Tensor grad, at::Tensor grad_d, at::Tensor disp, at::Tensor hole,
                                  at::Tensor valid, double baseline, int64_t fill_iters, int64_t rows) {
  const int64_t B = grad.size(0), C = grad.size(1), H = grad.size(2), W = grad.size(3);
  const int F = effective_fill_iters(fill_iters, H, W);
  TORCH_CHECK(F <= kFusedMaxFill, "bwd_fused: fill_iters ", F, " is outside the fused backward's range");
  const FusedBackwardLaunch L = fused_backward_launch(B, H, W, F, rows, 132, emulated_fused_blocks_per_sm);
  TORCH_CHECK(L.smem <= sizeof(fused_smem), "the fused backward needs ", L.smem, " bytes of shared memory");
  at::Tensor gimg = at::full(grad.sizes(), NAN, grad.options());
  at::Tensor gdisp = at::full(grad_d.sizes(), NAN, grad_d.options());
  if (B * H * W == 0) return {gimg, gdisp};
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, grad.scalar_type(), "i", [&] {
    using img_t = scalar_t;
    using ia = at::opmath_type<img_t>;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disp.scalar_type(), "d", [&] {
      using disp_t = scalar_t;
      using da = at::opmath_type<disp_t>;
      const auto ia_dtype = c10::CppTypeToScalarType<ia>::value, da_dtype = c10::CppTypeToScalarType<da>::value;
      at::Tensor st = at::full({L.term_rows * C * W}, NAN, grad.options().dtype(ia_dtype));
      at::Tensor st_d = at::full({L.term_rows * W}, NAN, grad_d.options().dtype(da_dtype));
      run_block(kFusedThreads, [&] {
        render_fused_backward_kernel<img_t, disp_t>(
            grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(), disp.data_ptr<disp_t>(), hole.data_ptr<bool>(),
            valid.data_ptr<bool>(), st.data_ptr<ia>(), st_d.data_ptr<da>(), gimg.data_ptr<img_t>(),
            gdisp.data_ptr<disp_t>(), B, C, H, W, static_cast<float>(baseline), F, L.R, L.bands_per_image,
            L.masks_offset, L.counts_offset);
      });
    });
  });
  return {gimg, gdisp};
}

// The warp backward (fill_warp_backward.cuh) as render_backward_warp runs it: render_warp_terms_kernel as one block
// of kWarpFillTileWarps warps (which takes the tiles in turn), with term slots where slots and C is 1 or 3, then
// render_warp_gather_kernel as one block of kWarpGatherThreads. The gradients and terms start as NaN and the edge and
// fallback masks as all ones, so an entry left unwritten shows.
std::vector<at::Tensor> bwd_split_warp(at::Tensor grad, at::Tensor grad_d, at::Tensor disp, at::Tensor hole,
                                       at::Tensor valid, double baseline, int64_t fill_iters, bool slots) {
  const int64_t B = grad.size(0), C = grad.size(1), H = grad.size(2), W = grad.size(3);
  const int F = effective_fill_iters(fill_iters, H, W);
  TORCH_CHECK(F >= 1 && F <= kWarpBackwardMaxFill, "bwd_split_warp: fill_iters ", F, " is outside its range");
  const bool warp_slots = slots && (C == 1 || C == 3);
  at::Tensor gimg = at::full(grad.sizes(), NAN, grad.options());
  at::Tensor gdisp = at::full(grad_d.sizes(), NAN, grad_d.options());
  if (B * H * W == 0) return {gimg, gdisp};
  const int64_t words = (W + 31) / 32;
  at::Tensor masks = at::full({2 * B * H * words}, -1, grad.options().dtype(at::kInt));
  uint32_t* const edge = reinterpret_cast<uint32_t*>(masks.data_ptr<int>());
  uint32_t* const fallback = edge + B * H * words;
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, grad.scalar_type(), "i", [&] {
    using img_t = scalar_t;
    using ia = at::opmath_type<img_t>;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disp.scalar_type(), "d", [&] {
      using disp_t = scalar_t;
      using da = at::opmath_type<disp_t>;
      TORCH_CHECK(warp_backward_smem_layout(C, sizeof(ia), sizeof(da), warp_slots).bytes <= sizeof(warp_fill_smem),
                  "bwd_split_warp: shared memory");
      at::Tensor term = at::full({B, C, H, W}, NAN, grad.options().dtype(c10::CppTypeToScalarType<ia>::value));
      at::Tensor term_d = at::full({B, 1, H, W}, NAN, grad_d.options().dtype(c10::CppTypeToScalarType<da>::value));
      run_block(32 * kWarpFillTileWarps, [&] {
        auto terms = warp_slots ? render_warp_terms_kernel<img_t, disp_t, true>
                                : render_warp_terms_kernel<img_t, disp_t, false>;
        terms(grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(), hole.data_ptr<bool>(), term.data_ptr<ia>(),
              term_d.data_ptr<da>(), edge, fallback, B, C, H, W, F);
      });
      run_block(kWarpGatherThreads, [&] {
        render_warp_gather_kernel<img_t, disp_t>(grad.data_ptr<img_t>(), grad_d.data_ptr<disp_t>(),
                                                 disp.data_ptr<disp_t>(), valid.data_ptr<bool>(), term.data_ptr<ia>(),
                                                 term_d.data_ptr<da>(), edge, fallback, gimg.data_ptr<img_t>(),
                                                 gdisp.data_ptr<disp_t>(), B, C, H, W, static_cast<float>(baseline), F);
      });
    });
  });
  return {gimg, gdisp};
}

// The fill variant launch.cuh's cuda_fill_mode picks for a batch of `rows` rows (B * H) of width W with F fill
// passes, by name: the choice the CUDA kernels make at every call, from PSEUDOSTEREO_CUDA_FILL.
std::string fill_mode(int64_t rows, int64_t W, int F, bool backward) {
  switch (cuda_fill_mode(rows, W, F, backward)) {
    case FillMode::kGroup: return "group";
    case FillMode::kPixel: return "pixel";
    case FillMode::kTile: return "tile";
    case FillMode::kBits: return "bits";
    case FillMode::kTerm: return "term";
    case FillMode::kBand: return "band";
    case FillMode::kFused: return "fused";
    case FillMode::kSplit: return "split";
  }
  return "?";
}

// The split forward's splat launch.cuh's cuda_split_rows_splat picks, by name (from PSEUDOSTEREO_CUDA_SPLIT_SPLAT).
std::string split_splat(int64_t rows, int64_t W) { return cuda_split_rows_splat(rows, W) ? "rows" : "band"; }
// The split forward's fill and the split backward launch.cuh picks for a batch of `pixels` pixels, by name (from
// PSEUDOSTEREO_CUDA_SPLIT_FILL): "warp" or "band", then "warp" or "fused".
std::vector<std::string> split_fill(int64_t pixels) {
  return {cuda_split_warp_fill(pixels) ? "warp" : "band", cuda_split_warp_backward() ? "warp" : "fused"};
}
bool pdl() { return cuda_pdl(); }
bool fill_slots() { return cuda_fill_slots(); }

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("fill_mode", &fill_mode);
  m.def("split_splat", &split_splat);
  m.def("split_fill", &split_fill);
  m.def("pdl", &pdl);
  m.def("fill_slots", &fill_slots);
  m.def("fwd", &fwd);
  m.def("bwd", &bwd);
  m.def("bwd_term", &bwd_term);
  m.def("levels", &levels);
  m.def("hole_lists", &hole_lists);
  m.def("fwd_term", &fwd_term);
  m.def("fwd_band", &fwd_band);
  m.def("fwd_fused", &fwd_fused);
  m.def("fwd_split", &fwd_split);
  m.def("fwd_split_warp", &fwd_split_warp);
  m.def("bwd_split_warp", &bwd_split_warp);
  m.def("fused_rows", &fused_rows);
  m.def("fused_div", &fused_div);
  m.def("bwd_fused", &bwd_fused);
  m.def("bwd_band", &bwd_band);
  m.def("splat", &splat);
}
