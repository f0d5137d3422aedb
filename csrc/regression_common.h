// Index math of pseudostereo::soft_argmin_upsample, shared by the CPU and CUDA kernels.
//
// The op upsamples a [B, d, h, w] cost volume trilinearly to [B, D, H, W] (align_corners=False, the
// arithmetic of torch.nn.functional.interpolate) and returns the soft-argmin over the D planes,
// sum_i i * softmax_i, without ever storing the [D, H, W] volume. Along each axis an output index o reads
// the input indices i0 <= i1 with weights l0 + l1 = 1, computed in the accumulation type as ATen does.
#pragma once

#include <cmath>

#include "render_common.h"  // PS_HD

namespace pseudostereo {

// One output index's two input taps along an axis of `in` input and `out` output samples.
template <typename acc_t>
struct Taps {
  int64_t i0, i1;
  acc_t l0, l1;
};

template <typename acc_t>
PS_HD Taps<acc_t> linear_taps(int64_t o, int64_t in, int64_t out) {
  const acc_t scale = static_cast<acc_t>(in) / static_cast<acc_t>(out);
  acc_t src = scale * (static_cast<acc_t>(o) + static_cast<acc_t>(0.5)) - static_cast<acc_t>(0.5);
  if (src < static_cast<acc_t>(0)) src = static_cast<acc_t>(0);
  Taps<acc_t> t;
  t.i0 = static_cast<int64_t>(src);
  if (t.i0 > in - 1) t.i0 = in - 1;  // guards rounding at the last sample; ATen cannot exceed it either
  t.i1 = t.i0 < in - 1 ? t.i0 + 1 : t.i0;
  t.l1 = src - static_cast<acc_t>(t.i0);
  t.l0 = static_cast<acc_t>(1) - t.l1;
  return t;
}

// The output indices [lo, hi] whose taps may include input index i (a superset: callers test the taps).
PS_HD void output_range(int64_t i, int64_t in, int64_t out, int64_t* lo, int64_t* hi) {
  const double scale = static_cast<double>(in) / static_cast<double>(out);
  const double a = (static_cast<double>(i) - 0.5) / scale - 0.5;  // src = i - 1
  const double b = (static_cast<double>(i) + 1.5) / scale - 0.5;  // src = i + 1
  int64_t l = static_cast<int64_t>(a) - 2, h = static_cast<int64_t>(b) + 2;
  if (l < 0) l = 0;
  if (h > out - 1) h = out - 1;
  *lo = l;
  *hi = h;
}

// The weight with which output index o reads input index i along an axis (0 when it does not).
template <typename acc_t>
PS_HD acc_t tap_weight(const Taps<acc_t>& t, int64_t i) {
  acc_t w = static_cast<acc_t>(0);
  if (t.i0 == i) w += t.l0;
  if (t.i1 == i) w += t.l1;
  return w;
}

PS_HD float ps_exp(float v) {
#if defined(__CUDA_ARCH__)
  return expf(v);
#else
  return std::exp(v);
#endif
}
PS_HD double ps_exp(double v) {
#if defined(__CUDA_ARCH__)
  return ::exp(v);
#else
  return std::exp(v);
#endif
}

// Plane k of one sample's cost, read bilinearly at output pixel (y, x): the taps ty, tx; ATen's nesting.
template <typename scalar_t, typename acc_t>
PS_HD acc_t plane_sample(const scalar_t* plane, int64_t w, const Taps<acc_t>& ty, const Taps<acc_t>& tx) {
  const scalar_t* r0 = plane + ty.i0 * w;
  const scalar_t* r1 = plane + ty.i1 * w;
  return ty.l0 * (tx.l0 * static_cast<acc_t>(r0[tx.i0]) + tx.l1 * static_cast<acc_t>(r0[tx.i1])) +
         ty.l1 * (tx.l0 * static_cast<acc_t>(r1[tx.i0]) + tx.l1 * static_cast<acc_t>(r1[tx.i1]));
}

// The upsampled values of one output pixel along D, plane by plane: each of the d input planes is sampled
// once (a window of the two planes that the current output plane reads).
template <typename scalar_t, typename acc_t>
struct DepthWalk {
  const scalar_t* cost;  // this sample's [d, h, w]
  int64_t hw, w;
  Taps<acc_t> ty, tx;
  int64_t kc = -1;       // the window holds planes kc (c0) and its upper tap (c1)
  acc_t c0 = 0, c1 = 0;

  PS_HD acc_t value(const Taps<acc_t>& td) {
    if (td.i0 != kc) {
      c0 = (kc >= 0 && td.i0 == kc + 1) ? c1 : plane_sample<scalar_t, acc_t>(cost + td.i0 * hw, w, ty, tx);
      c1 = td.i1 != td.i0 ? plane_sample<scalar_t, acc_t>(cost + td.i1 * hw, w, ty, tx) : c0;
      kc = td.i0;
    }
    return td.l0 * c0 + td.l1 * c1;
  }
};

// Online softmax over the D planes of one output pixel: running max m, sum s of exp(v - m) and sum e of
// o * exp(v - m) (o = the plane's index, its disparity); the soft-argmin is e / s. -inf logits weigh 0.
template <typename acc_t>
struct SoftArgmin {
  acc_t m = -INFINITY, s = 0, e = 0;

  PS_HD void add(acc_t v, int64_t o) {
    if (v > m) {
      const acc_t r = ps_exp(m - v);
      s = s * r + static_cast<acc_t>(1);
      e = e * r + static_cast<acc_t>(o);
      m = v;
    } else if (v != -INFINITY) {
      const acc_t p = ps_exp(v - m);
      s += p;
      e += static_cast<acc_t>(o) * p;
    }
  }
  PS_HD acc_t weight(acc_t v) const { return v == -INFINITY ? static_cast<acc_t>(0) : ps_exp(v - m); }
};

// The taps of output index o along an axis (the depth axis, or y / x in the gather): from `table` where the
// caller precomputed them (the CPU kernels), else computed here (the CUDA kernels).
template <typename acc_t>
PS_HD Taps<acc_t> axis_tap(const Taps<acc_t>* table, int64_t o, int64_t d, int64_t D) {
  return table != nullptr ? table[o] : linear_taps<acc_t>(o, d, D);
}

// Forward of one output pixel (taps ty, tx): its soft-argmin state over the D upsampled planes.
template <typename scalar_t, typename acc_t>
PS_HD SoftArgmin<acc_t> soft_argmin_pixel(const scalar_t* cost, int64_t d, int64_t D, int64_t hw, int64_t w,
                                          const Taps<acc_t>& ty, const Taps<acc_t>& tx,
                                          const Taps<acc_t>* table = nullptr) {
  DepthWalk<scalar_t, acc_t> walk{cost, hw, w, ty, tx};
  SoftArgmin<acc_t> sa;
  for (int64_t o = 0; o < D; ++o) sa.add(walk.value(axis_tap<acc_t>(table, o, d, D)), o);
  return sa;
}

// The gradients of one output pixel's d bilinearly sampled planes c_k, to gc[k * plane_stride] (every k, zeros
// included), from its softmax: weight(o, td) the unnormalised weight exp(v_o - m) of upsampled plane o (td its
// depth taps; called for o = 0 .. D - 1 in turn), gs the soft-argmin's gradient over the weights' sum, disp the
// soft-argmin. Each plane's gradient gs * weight * (o - disp) goes to its two depth taps.
template <typename acc_t, typename Weight>
PS_HD void depth_gradients(int64_t d, int64_t D, acc_t gs, acc_t disp, const Weight& weight, acc_t* gc,
                           int64_t plane_stride, const Taps<acc_t>* table) {
  acc_t a0 = 0, a1 = 0;  // gradients of planes kc and kc + 1
  int64_t kc = -1, next = 0;  // planes below `next` are written
  auto flush = [&](int64_t upto) {  // writes planes next .. upto - 1
    for (int64_t k = next; k < upto; ++k)
      gc[k * plane_stride] = k == kc ? a0 : (k == kc + 1 ? a1 : static_cast<acc_t>(0));
    next = upto;
  };
  for (int64_t o = 0; o < D; ++o) {
    const Taps<acc_t> td = axis_tap<acc_t>(table, o, d, D);
    if (td.i0 != kc) {
      flush(td.i0);
      a0 = (kc >= 0 && td.i0 == kc + 1) ? a1 : static_cast<acc_t>(0);
      a1 = 0;
      kc = td.i0;
    }
    const acc_t gv = gs * weight(o, td) * (static_cast<acc_t>(o) - disp);
    a0 += td.l0 * gv;
    if (td.i1 != td.i0)
      a1 += td.l1 * gv;
    else
      a0 += td.l1 * gv;
  }
  flush(d);
}

// Backward, first half, of one output pixel: with g the gradient of its soft-argmin, writes the gradient of
// each of the d bilinearly sampled planes c_k to gc[k * plane_stride] (every k, zeros included). Walks the planes
// twice: once for the softmax's state, once for the weights.
template <typename scalar_t, typename acc_t>
PS_HD void soft_argmin_pixel_backward(const scalar_t* cost, int64_t d, int64_t D, int64_t hw, int64_t w,
                                      const Taps<acc_t>& ty, const Taps<acc_t>& tx, acc_t g, acc_t* gc,
                                      int64_t plane_stride, const Taps<acc_t>* table = nullptr) {
  const SoftArgmin<acc_t> sa = soft_argmin_pixel<scalar_t, acc_t>(cost, d, D, hw, w, ty, tx, table);
  DepthWalk<scalar_t, acc_t> walk{cost, hw, w, ty, tx};
  depth_gradients<acc_t>(
      d, D, g / sa.s, sa.e / sa.s, [&](int64_t, const Taps<acc_t>& td) { return sa.weight(walk.value(td)); }, gc,
      plane_stride, table);
}

// Backward, second half: the gradient of input cell (i, j) of one plane, gathered from the plane's
// per-output-pixel gradients gc ([H, W], row stride W) with the forward's bilinear weights. Deterministic.
template <typename acc_t>
PS_HD acc_t gather_cell(const acc_t* gc, int64_t i, int64_t j, int64_t h, int64_t w, int64_t H, int64_t W,
                        const Taps<acc_t>* ytable = nullptr, const Taps<acc_t>* xtable = nullptr) {
  int64_t ylo, yhi, xlo, xhi;
  output_range(i, h, H, &ylo, &yhi);
  output_range(j, w, W, &xlo, &xhi);
  acc_t sum = 0;
  for (int64_t y = ylo; y <= yhi; ++y) {
    const Taps<acc_t> ty = axis_tap<acc_t>(ytable, y, h, H);
    if (ty.i0 != i && ty.i1 != i) continue;
    acc_t row = 0;
    for (int64_t x = xlo; x <= xhi; ++x) {
      const Taps<acc_t> tx = axis_tap<acc_t>(xtable, x, w, W);
      if (tx.i0 != j && tx.i1 != j) continue;
      row += tap_weight(tx, j) * gc[y * W + x];
    }
    sum += tap_weight(ty, i) * row;
  }
  return sum;
}

}  // namespace pseudostereo
