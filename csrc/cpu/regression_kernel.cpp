// CPU kernels of pseudostereo::soft_argmin_upsample and its backward (index math: csrc/regression_common.h).
//
// Forward: each output pixel walks its D upsampled planes once (each input plane sampled bilinearly once) with
// an online softmax, so no [D, H, W] volume exists. Backward: per output pixel, the gradient of each of its d
// bilinear samples (a [B, d, H, W] buffer in the accumulation type), then per input cell a gather of those
// with the forward's weights: no atomics, deterministic. Parallel over output rows, then input rows.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/OpMathType.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <vector>

#include "regression_checks.h"
#include "regression_common.h"

namespace pseudostereo {
namespace {

template <typename acc_t>
std::vector<Taps<acc_t>> axis_taps(int64_t in, int64_t out) {
  std::vector<Taps<acc_t>> taps(out);
  for (int64_t o = 0; o < out; ++o) taps[o] = linear_taps<acc_t>(o, in, out);
  return taps;
}

int64_t grain(int64_t work_per_row) { return std::max<int64_t>(1, 32768 / std::max<int64_t>(work_per_row, 1)); }

at::Tensor soft_argmin_upsample_cpu(const at::Tensor& cost_in, int64_t depth, int64_t height, int64_t width) {
  check_soft_argmin_upsample_inputs(cost_in, depth, height, width);
  const at::Tensor cost = cost_in.contiguous();
  const int64_t B = cost.size(0), d = cost.size(1), h = cost.size(2), w = cost.size(3);
  at::Tensor out = at::empty({B, 1, height, width}, cost.options().dtype(soft_argmin_result_dtype(cost)));
  if (out.numel() == 0) return out;
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, cost.scalar_type(), "soft_argmin_upsample_cpu", [&] {
    using acc_t = at::opmath_type<scalar_t>;
    const auto tx = axis_taps<acc_t>(w, width);
    const auto td = axis_taps<acc_t>(d, depth);
    const scalar_t* c = cost.data_ptr<scalar_t>();
    acc_t* o = out.data_ptr<acc_t>();
    at::parallel_for(0, B * height, grain(width * depth), [&](int64_t r0, int64_t r1) {
      for (int64_t r = r0; r < r1; ++r) {
        const int64_t b = r / height, y = r % height;
        const Taps<acc_t> ty = linear_taps<acc_t>(y, h, height);
        const scalar_t* cb = c + b * d * h * w;
        for (int64_t x = 0; x < width; ++x) {
          const auto sa = soft_argmin_pixel<scalar_t, acc_t>(cb, d, depth, h * w, w, ty, tx[x], td.data());
          o[r * width + x] = sa.e / sa.s;
        }
      }
    });
  });
  return out;
}

at::Tensor soft_argmin_upsample_backward_cpu(const at::Tensor& grad_in, const at::Tensor& cost_in, int64_t depth) {
  check_soft_argmin_upsample_backward_inputs(grad_in, cost_in, depth);
  const at::Tensor cost = cost_in.contiguous();
  const int64_t B = cost.size(0), d = cost.size(1), h = cost.size(2), w = cost.size(3);
  const int64_t H = grad_in.size(2), W = grad_in.size(3);
  at::Tensor grad_cost = at::empty_like(cost);
  if (grad_cost.numel() == 0) return grad_cost;
  const auto acc_type = soft_argmin_result_dtype(cost);
  const at::Tensor grad = grad_in.to(acc_type).contiguous();
  at::Tensor gc = at::empty({B, d, H, W}, cost.options().dtype(acc_type));
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, cost.scalar_type(), "soft_argmin_upsample_bwd_cpu", [&] {
    using acc_t = at::opmath_type<scalar_t>;
    const auto tx = axis_taps<acc_t>(w, W);
    const auto td = axis_taps<acc_t>(d, depth);
    const scalar_t* c = cost.data_ptr<scalar_t>();
    const acc_t* g = grad.data_ptr<acc_t>();
    acc_t* gcp = gc.data_ptr<acc_t>();
    at::parallel_for(0, B * H, grain(W * depth * 2), [&](int64_t r0, int64_t r1) {
      for (int64_t r = r0; r < r1; ++r) {
        const int64_t b = r / H, y = r % H;
        const Taps<acc_t> ty = linear_taps<acc_t>(y, h, H);
        const scalar_t* cb = c + b * d * h * w;
        for (int64_t x = 0; x < W; ++x)
          soft_argmin_pixel_backward<scalar_t, acc_t>(cb, d, depth, h * w, w, ty, tx[x], g[r * W + x],
                                                      gcp + b * d * H * W + y * W + x, H * W, td.data());
      }
    });
    const auto ty = axis_taps<acc_t>(h, H);
    scalar_t* out = grad_cost.data_ptr<scalar_t>();
    at::parallel_for(0, B * d * h, grain(w * 64), [&](int64_t r0, int64_t r1) {
      for (int64_t r = r0; r < r1; ++r) {
        const int64_t i = r % h, plane = r / h;  // plane = b * d + k
        for (int64_t j = 0; j < w; ++j)
          out[r * w + j] = static_cast<scalar_t>(gather_cell<acc_t>(gcp + plane * H * W, i, j, h, w, H, W, ty.data(),
                                                                     tx.data()));
      }
    });
  });
  return grad_cost;
}

}  // namespace

TORCH_LIBRARY_IMPL(pseudostereo, CPU, m) {
  m.impl("soft_argmin_upsample", &soft_argmin_upsample_cpu);
  m.impl("soft_argmin_upsample_backward", &soft_argmin_upsample_backward_cpu);
}

}  // namespace pseudostereo
