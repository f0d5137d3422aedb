// CPU kernels of pseudostereo::render and pseudostereo::render_backward.
//
// Rows are independent in the splat (a pixel only moves along its own row), so each thread takes a block of
// rows and keeps that row's z-buffer (W uint64 keys) in a private buffer: no atomics, no locks. The hole
// filling and its transpose run pass by pass over rows; within a pass, writes (level-k pixels) and reads
// (level-(k-1) pixels) never overlap, so rows can be processed in any order.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/OpMathType.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <algorithm>
#include <tuple>
#include <vector>

#include "render_checks.h"
#include "render_common.h"

namespace pseudostereo {
namespace {

int64_t row_grain(int64_t W) { return std::max<int64_t>(1, 65536 / std::max<int64_t>(W, 1)); }

// Runs `fn(b, y)` for every row, in parallel over rows.
template <typename Fn>
void for_rows(int64_t B, int64_t H, int64_t W, const Fn& fn) {
  at::parallel_for(0, B * H, row_grain(W), [&](int64_t r0, int64_t r1) {
    for (int64_t r = r0; r < r1; ++r) fn(r / H, r % H);
  });
}

// Splat, z-test and resolve of every row; also writes the initial level map (0 landed, kUnfilled hole).
template <typename img_t, typename disp_t>
void splat_rows(const img_t* image, const disp_t* disp, img_t* out, disp_t* rdisp, bool* hole, bool* valid,
                uint8_t* level, int64_t B, int64_t C, int64_t H, int64_t W, float baseline) {
  const int64_t HW = H * W;
  at::parallel_for(0, B * H, row_grain(W), [&](int64_t r0, int64_t r1) {
    std::vector<uint64_t> keys(W), mine(W);
    std::vector<int64_t> tgt(W);
    for (int64_t r = r0; r < r1; ++r) {
      const int64_t b = r / H, y = r % H;
      const disp_t* drow = disp + r * W;
      std::fill(keys.begin(), keys.end(), uint64_t(0));
      for (int64_t x = 0; x < W; ++x) {
        const float d = static_cast<float>(drow[x]);
        const int64_t t = target_column(x, baseline, d, W);
        tgt[x] = t;
        if (t < 0) continue;
        const uint64_t k = zkey(d, x);
        mine[x] = k;
        if (k > keys[t]) keys[t] = k;
      }
      bool* hrow = hole + r * W;
      uint8_t* lrow = level + r * W;
      disp_t* rdrow = rdisp + r * W;
      const img_t* irow = image + b * C * HW + y * W;
      img_t* orow = out + b * C * HW + y * W;
      for (int64_t t = 0; t < W; ++t) {
        if (keys[t] == 0) {
          hrow[t] = true;
          lrow[t] = kUnfilled;
          rdrow[t] = disp_t(0);
          for (int64_t c = 0; c < C; ++c) orow[c * HW + t] = img_t(0);
        } else {
          const int64_t xs = key_source(keys[t]);
          hrow[t] = false;
          lrow[t] = 0;
          rdrow[t] = drow[xs];
          for (int64_t c = 0; c < C; ++c) orow[c * HW + t] = irow[c * HW + xs];
        }
      }
      bool* vrow = valid + r * W;
      for (int64_t x = 0; x < W; ++x) vrow[x] = tgt[x] >= 0 && keys[tgt[x]] == mine[x];
    }
  });
}

// Fill levels from the hole mask by F dilation passes (the forward's passes without the values).
void compute_levels(const bool* hole, uint8_t* level, int64_t B, int64_t H, int64_t W, int F) {
  const int64_t HW = H * W, N = B * HW;
  for (int64_t i = 0; i < N; ++i) level[i] = hole[i] ? kUnfilled : 0;
  std::vector<uint8_t> next(static_cast<size_t>(N));
  for (int k = 1; k <= F; ++k) {
    for_rows(B, H, W, [&](int64_t b, int64_t y) {
      const uint8_t* la = level + b * HW;
      uint8_t* lb = next.data() + b * HW;
      for (int64_t x = 0; x < W; ++x) {
        const int64_t p = y * W + x;
        lb[p] = (la[p] == kUnfilled && neighbours_below(la, H, W, y, x, k) != 0) ? static_cast<uint8_t>(k) : la[p];
      }
    });
    std::copy(next.begin(), next.end(), level);
  }
}

std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor> render_cpu(const at::Tensor& image_in,
                                                                      const at::Tensor& disparity_in,
                                                                      double baseline, int64_t fill_iters) {
  check_render_inputs(image_in, disparity_in, baseline, fill_iters);
  TORCH_CHECK(image_in.device().is_cpu(), "image must be a CPU tensor for the CPU kernel");
  const at::Tensor image = image_in.contiguous();
  const at::Tensor disparity = disparity_in.contiguous();
  const int64_t B = image.size(0), C = image.size(1), H = image.size(2), W = image.size(3);
  at::Tensor out = at::empty({B, C, H, W}, image.options());
  at::Tensor rdisp = at::empty({B, 1, H, W}, disparity.options());
  at::Tensor hole = at::empty({B, 1, H, W}, image.options().dtype(at::kBool));
  at::Tensor valid = at::empty({B, 1, H, W}, image.options().dtype(at::kBool));
  if (B * H * W == 0) return {out, rdisp, hole, valid};
  const int F = effective_fill_iters(fill_iters, H, W);
  const int64_t HW = H * W;
  at::Tensor level = at::empty({B, 1, H, W}, image.options().dtype(at::kByte));
  at::Tensor level_b = F > 0 ? at::empty_like(level) : level;
  uint8_t* lev_p = level.data_ptr<uint8_t>();

  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, image.scalar_type(), "render_cpu_image", [&] {
    using img_t = scalar_t;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disparity.scalar_type(), "render_cpu_disp", [&] {
      using disp_t = scalar_t;
      const img_t* img_p = image.data_ptr<img_t>();
      const disp_t* disp_p = disparity.data_ptr<disp_t>();
      img_t* out_p = out.data_ptr<img_t>();
      disp_t* rdisp_p = rdisp.data_ptr<disp_t>();
      splat_rows<img_t, disp_t>(img_p, disp_p, out_p, rdisp_p, hole.data_ptr<bool>(), valid.data_ptr<bool>(),
                                lev_p, B, C, H, W, static_cast<float>(baseline));
      if (F == 0) return;
      // Pass k reads the levels of the previous pass (lev_a) and writes the next (lev_b): a still-unfilled
      // pixel with a neighbour filled before pass k becomes level k and takes the mean of those neighbours.
      uint8_t* lev_a = lev_p;
      uint8_t* lev_b = level_b.data_ptr<uint8_t>();
      for (int k = 1; k <= F; ++k) {
        const bool last = k == F;
        for_rows(B, H, W, [&](int64_t b, int64_t y) {
          const uint8_t* la = lev_a + b * HW;
          uint8_t* lb = lev_b + b * HW;
          for (int64_t x = 0; x < W; ++x) {
            const int64_t p = y * W + x;
            if (la[p] != kUnfilled) {
              lb[p] = la[p];
              continue;
            }
            const uint32_t m = neighbours_below(la, H, W, y, x, k);
            if (m != 0) {
              fill_mean<img_t, at::opmath_type<img_t>>(out_p + b * C * HW, C, HW, W, p, m);
              fill_mean<disp_t, at::opmath_type<disp_t>>(rdisp_p + b * HW, 1, HW, W, p, m);
              lb[p] = static_cast<uint8_t>(k);
            } else {
              lb[p] = kUnfilled;
              if (last) {
                copy_pixel(out_p + b * C * HW, img_p + b * C * HW, C, HW, p);
                copy_pixel(rdisp_p + b * HW, disp_p + b * HW, 1, HW, p);
              }
            }
          }
        });
        std::swap(lev_a, lev_b);
      }
    });
  });
  return {out, rdisp, hole, valid};
}

std::tuple<at::Tensor, at::Tensor> render_backward_cpu(const at::Tensor& grad_rendered_in,
                                                       const at::Tensor& grad_rdisp_in,
                                                       const at::Tensor& disparity_in, const at::Tensor& hole_in,
                                                       const at::Tensor& valid_in, double baseline,
                                                       int64_t fill_iters) {
  check_render_backward_inputs(grad_rendered_in, grad_rdisp_in, disparity_in, hole_in, valid_in, fill_iters);
  const at::Tensor grad = grad_rendered_in.contiguous();
  const at::Tensor grad_d = grad_rdisp_in.contiguous();
  const at::Tensor disparity = disparity_in.contiguous();
  const at::Tensor hole = hole_in.contiguous();
  const at::Tensor valid = valid_in.contiguous();
  const int64_t B = grad.size(0), C = grad.size(1), H = grad.size(2), W = grad.size(3);
  at::Tensor gimg = at::empty({B, C, H, W}, grad.options());
  at::Tensor gdisp = at::empty({B, 1, H, W}, grad_d.options());
  if (B * H * W == 0) return {gimg, gdisp};
  const int F = effective_fill_iters(fill_iters, H, W);
  const int64_t HW = H * W;
  at::Tensor level = at::empty({B, 1, H, W}, hole.options().dtype(at::kByte));
  uint8_t* lev_p = level.data_ptr<uint8_t>();
  compute_levels(hole.data_ptr<bool>(), lev_p, B, H, W, F);
  const bool* valid_p = valid.data_ptr<bool>();
  const float bl = static_cast<float>(baseline);

  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, grad.scalar_type(), "render_backward_cpu_image", [&] {
    using img_t = scalar_t;
    using img_acc = at::opmath_type<img_t>;
    AT_DISPATCH_FLOATING_TYPES_AND2(
        at::kHalf, at::kBFloat16, disparity.scalar_type(), "render_backward_cpu_disp", [&] {
          using disp_t = scalar_t;
          using disp_acc = at::opmath_type<disp_t>;
          TORCH_CHECK(grad_d.scalar_type() == disparity.scalar_type(),
                      "grad_rendered_disparity must have the disparity's dtype ", disparity.scalar_type());
          // Extra gradient of filled-from pixels; only entries the passes write are ever read.
          at::Tensor e_img = at::empty({B, C, H, W}, grad.options().dtype(c10::CppTypeToScalarType<img_acc>::value));
          at::Tensor e_disp =
              at::empty({B, 1, H, W}, grad.options().dtype(c10::CppTypeToScalarType<disp_acc>::value));
          const img_t* g_p = grad.data_ptr<img_t>();
          const disp_t* gd_p = grad_d.data_ptr<disp_t>();
          img_acc* e_p = e_img.data_ptr<img_acc>();
          disp_acc* ed_p = e_disp.data_ptr<disp_acc>();
          for (int k = F; k >= 1; --k) {
            for_rows(B, H, W, [&](int64_t b, int64_t y) {
              const uint8_t* lev = lev_p + b * HW;
              for (int64_t x = 0; x < W; ++x) {
                fill_backward_pixel<img_t, img_acc>(g_p + b * C * HW, e_p + b * C * HW, C, HW, lev, H, W, y, x, k,
                                                    F);
                fill_backward_pixel<disp_t, disp_acc>(gd_p + b * HW, ed_p + b * HW, 1, HW, lev, H, W, y, x, k, F);
              }
            });
          }
          const disp_t* disp_p = disparity.data_ptr<disp_t>();
          img_t* gi_p = gimg.data_ptr<img_t>();
          disp_t* gdo_p = gdisp.data_ptr<disp_t>();
          for_rows(B, H, W, [&](int64_t b, int64_t y) {
            const uint8_t* lev = lev_p + b * HW;
            for (int64_t x = 0; x < W; ++x) {
              const int64_t p = b * HW + y * W + x;
              const int64_t t = valid_p[p] ? target_column(x, bl, static_cast<float>(disp_p[p]), W) : -1;
              gather_backward_pixel<img_t, img_acc>(g_p + b * C * HW, e_p + b * C * HW, gi_p + b * C * HW, C, HW,
                                                    lev, H, W, y, x, t, F);
              gather_backward_pixel<disp_t, disp_acc>(gd_p + b * HW, ed_p + b * HW, gdo_p + b * HW, 1, HW, lev, H,
                                                      W, y, x, t, F);
            }
          });
        });
  });
  return {gimg, gdisp};
}

}  // namespace

TORCH_LIBRARY_IMPL(pseudostereo, CPU, m) {
  m.impl("render", &render_cpu);
  m.impl("render_backward", &render_backward_cpu);
}

}  // namespace pseudostereo
