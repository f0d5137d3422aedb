// CPU kernels of pseudostereo::soft_argmin_upsample and its backward (index math: csrc/regression_common.h).
//
// Forward: each output pixel walks its D upsampled planes once (each input plane sampled bilinearly once) with
// an online softmax, so no [D, H, W] volume exists. Backward: per output pixel, the gradient of each of its d
// bilinear samples (a [B, d, H, W] buffer in the accumulation type), then a gather of those into the input cells
// with the forward's weights, separably per plane: no atomics, deterministic. Parallel over output rows, then
// planes. The backward's pixels keep their D upsampled values, then their softmax weights, in a buffer of D
// values (pixel_backward below), where the shared soft_argmin_pixel_backward (the CUDA kernel's) walks the planes
// twice and takes every exponential twice.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/OpMathType.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <algorithm>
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

// soft_argmin_pixel_backward's result (the gradients of the pixel's d bilinear samples, at gc[k * plane_stride])
// from one walk over the D planes: their values go to buf (D entries), then the softmax weights exp(v - max)
// replace them (one exponential a plane), and the gradient loop reads those. The weights and the soft-argmin are
// those of a two-pass softmax, so the result may differ from the walk-twice form in the last bits. Where a value is
// NaN or the largest is infinite, the online softmax (SoftArgmin) gives the state and weights, as in that form.
template <typename scalar_t, typename acc_t>
void pixel_backward(const scalar_t* cost, int64_t d, int64_t D, int64_t hw, int64_t w, const Taps<acc_t>& ty,
                    const Taps<acc_t>& tx, acc_t g, acc_t* gc, int64_t plane_stride, const Taps<acc_t>* td,
                    acc_t* buf) {
  DepthWalk<scalar_t, acc_t> walk{cost, hw, w, ty, tx};
  acc_t m = -INFINITY;
  bool nan = false;
  for (int64_t o = 0; o < D; ++o) {
    const acc_t v = walk.value(td[o]);
    buf[o] = v;
    nan |= v != v;
    m = v > m ? v : m;
  }
  acc_t s = 0, e = 0;
  if (nan || m == -INFINITY || m == INFINITY) {
    // (rare) the online softmax's rules: -inf weighs 0, NaN and inf - inf go through
    SoftArgmin<acc_t> sa;
    for (int64_t o = 0; o < D; ++o) sa.add(buf[o], o);
    for (int64_t o = 0; o < D; ++o) buf[o] = sa.weight(buf[o]);
    s = sa.s;
    e = sa.e;
  } else {
    for (int64_t o = 0; o < D; ++o) {
      const acc_t p = std::exp(buf[o] - m);
      buf[o] = p;
      s += p;
      e += static_cast<acc_t>(o) * p;
    }
  }
  depth_gradients<acc_t>(
      d, D, g / s, e / s, [&](int64_t o, const Taps<acc_t>&) { return buf[o]; }, gc, plane_stride, td);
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
      std::vector<acc_t> buf(depth);
      for (int64_t r = r0; r < r1; ++r) {
        const int64_t b = r / H, y = r % H;
        const Taps<acc_t> ty = linear_taps<acc_t>(y, h, H);
        const scalar_t* cb = c + b * d * h * w;
        for (int64_t x = 0; x < W; ++x)
          pixel_backward<scalar_t, acc_t>(cb, d, depth, h * w, w, ty, tx[x], g[r * W + x],
                                          gcp + b * d * H * W + y * W + x, H * W, td.data(), buf.data());
      }
    });
    const auto ty = axis_taps<acc_t>(h, H);
    scalar_t* out = grad_cost.data_ptr<scalar_t>();
    // the gather, separably: per plane, each row's gradients to its input columns (rows[y, j]), then those rows
    // to the input rows. Every sum takes its terms in gather_cell's order (x, then y, ascending, a tap's weight
    // l0 + l1 where both taps are one index), so the result is gather_cell's bit for bit, at 2 (H W + H w)
    // multiply-adds a plane where gather_cell tests every output pixel in reach of each cell.
    at::parallel_for(0, B * d, grain(H * W * 4), [&](int64_t p0, int64_t p1) {
      std::vector<acc_t> rows(H * w), cells(h * w);
      for (int64_t plane = p0; plane < p1; ++plane) {  // plane = b * d + k
        const acc_t* gp = gcp + plane * H * W;
        std::fill(rows.begin(), rows.end(), acc_t(0));
        for (int64_t y = 0; y < H; ++y) {
          acc_t* row = rows.data() + y * w;
          for (int64_t x = 0; x < W; ++x) {
            const Taps<acc_t>& t = tx[x];
            const acc_t v = gp[y * W + x];
            if (t.i0 == t.i1) {
              row[t.i0] += (t.l0 + t.l1) * v;
            } else {
              row[t.i0] += t.l0 * v;
              row[t.i1] += t.l1 * v;
            }
          }
        }
        std::fill(cells.begin(), cells.end(), acc_t(0));
        for (int64_t y = 0; y < H; ++y) {
          const Taps<acc_t>& t = ty[y];
          const acc_t* row = rows.data() + y * w;
          acc_t* c0 = cells.data() + t.i0 * w;
          acc_t* c1 = cells.data() + t.i1 * w;
          if (t.i0 == t.i1) {
            const acc_t l = t.l0 + t.l1;
            for (int64_t j = 0; j < w; ++j) c0[j] += l * row[j];
          } else {
            for (int64_t j = 0; j < w; ++j) c0[j] += t.l0 * row[j];
            for (int64_t j = 0; j < w; ++j) c1[j] += t.l1 * row[j];
          }
        }
        scalar_t* o = out + plane * h * w;
        for (int64_t i = 0; i < h * w; ++i) o[i] = static_cast<scalar_t>(cells[i]);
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
