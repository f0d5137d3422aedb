// CPU kernels of pseudostereo::render and pseudostereo::render_backward.
//
// Rows are independent in the splat (a pixel only moves along its own row), so each thread takes a block of
// rows and keeps that row's z-buffer (W uint64 keys) in a private buffer: no atomics, no locks. The splat
// also lists each row's holes and their distances to the row's landed pixels; the fill level of every hole (its
// chessboard distance to a landed pixel) then follows from the neighbouring rows' distances, each row's holes
// are sorted by level, and pass k visits exactly the level-k pixels, one image per task. When filling, the splat
// starts every hole as the source pixel at its own location (the value of a pixel no pass reaches; a pass reads
// only lower levels, so nothing reads it before its own pass overwrites it). The backward
// recomputes the levels the same way and runs the transposed passes as gathers over the pixels next to
// filled holes, so it is deterministic.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/OpMathType.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <algorithm>
#include <tuple>
#include <utility>
#include <vector>

#include "render_checks.h"
#include "render_common.h"

namespace pseudostereo {
namespace {

// Per image row (b * H + y): column indices, e.g. the row's holes.
using RowLists = std::vector<std::vector<int32_t>>;

int64_t row_grain(int64_t W) { return std::max<int64_t>(1, 65536 / std::max<int64_t>(W, 1)); }

// Runs `fn(row)` for every row, in parallel over rows.
template <typename Fn>
void for_rows(int64_t rows, int64_t W, const Fn& fn) {
  at::parallel_for(0, rows, row_grain(W), [&](int64_t r0, int64_t r1) {
    for (int64_t r = r0; r < r1; ++r) fn(r);
  });
}

// Horizontal distance from every pixel of a row to the nearest landed pixel of that row (0 when landed),
// kUnfilled beyond F. `holes` lists the row's hole columns in increasing order.
void horizontal_distance(const std::vector<int32_t>& holes, uint8_t* hd, int64_t W, int F) {
  for (int64_t x = 0; x < W; ++x) hd[x] = 0;
  size_t i = 0;
  while (i < holes.size()) {
    size_t j = i;
    while (j + 1 < holes.size() && holes[j + 1] == holes[j] + 1) ++j;  // run holes[i] .. holes[j]
    const int64_t a = holes[i], b = holes[j];
    for (int64_t x = a; x <= b; ++x) {
      int64_t dist = int64_t(1) << 40;
      if (a > 0) dist = x - (a - 1);
      if (b < W - 1) dist = std::min<int64_t>(dist, (b + 1) - x);
      hd[x] = dist <= F ? static_cast<uint8_t>(dist) : kUnfilled;
    }
    i = j + 1;
  }
}

// Fill levels of every pixel (0 landed, k filled in pass k, kUnfilled after F passes): the chessboard distance to
// the nearest landed pixel, min over rows y' of max(|y - y'|, horizontal distance in row y'). Each row's hole
// list is then sorted by level, so pass k visits exactly its pixels.
// Runs over the rows [r0, r1) (the caller parallelises over images).
void compute_levels(const uint8_t* hd, uint8_t* level, RowLists& holes, int64_t H, int64_t W, int F, int64_t r0,
                    int64_t r1) {
  const int64_t HW = H * W;
  std::vector<int32_t> count(F + 3), sorted;  // counting sort by level: 1..F, then kUnfilled (bucket F+1)
  for (int64_t r = r0; r < r1; ++r) {
    const int64_t b = r / H, y = r % H;
    const uint8_t* hplane = hd + b * HW;
    uint8_t* lrow = level + r * W;
    const uint8_t* hrow = hplane + y * W;
    std::vector<int32_t>& list = holes[r];
    // min over |dy| <= F of max(|dy|, hd[y + dy]): whole rows of bytes, which the compiler vectorises. The
    // distances are 0..F or kUnfilled, so the result is too.
    std::copy(hrow, hrow + W, lrow);
    if (!list.empty()) {
      for (int dy = 1; dy <= F; ++dy) {
        const uint8_t d = static_cast<uint8_t>(dy);
        for (const int64_t yy : {y - dy, y + dy}) {
          if (yy < 0 || yy >= H) continue;
          const uint8_t* other = hplane + yy * W;
          for (int64_t x = 0; x < W; ++x) lrow[x] = std::min(lrow[x], std::max(d, other[x]));
        }
      }
    }
    // stable counting sort of the row's holes by level (x order kept within a level)
    const auto bucket = [&](int32_t x) { return lrow[x] == kUnfilled ? F + 1 : static_cast<int>(lrow[x]); };
    std::fill(count.begin(), count.end(), 0);
    for (const int32_t x : list) ++count[bucket(x) + 1];
    for (size_t i = 1; i < count.size(); ++i) count[i] += count[i - 1];
    sorted.resize(list.size());
    for (const int32_t x : list) sorted[count[bucket(x)]++] = x;
    list.swap(sorted);
  }
}

// The pixels of row r filled in pass k: a sub-range of the row's hole list sorted by level.
std::pair<size_t, size_t> level_range(const std::vector<int32_t>& list, const uint8_t* lrow, int k) {
  const auto lo = std::lower_bound(list.begin(), list.end(), k, [&](int32_t x, int v) { return lrow[x] < v; });
  const auto hi = std::upper_bound(lo, list.end(), k, [&](int v, int32_t x) { return v < lrow[x]; });
  return {static_cast<size_t>(lo - list.begin()), static_cast<size_t>(hi - list.begin())};
}

// Splat, z-test and resolve of every row; lists each row's holes and writes their horizontal distances.
template <typename img_t, typename disp_t>
void splat_rows(const img_t* image, const disp_t* disp, img_t* out, disp_t* rdisp, bool* hole, bool* valid,
                uint8_t* hd, RowLists& holes, int64_t B, int64_t C, int64_t H, int64_t W, float baseline, int F) {
  const int64_t HW = H * W;
  at::parallel_for(0, B * H, row_grain(W), [&](int64_t r0, int64_t r1) {
    std::vector<uint64_t> keys(W);
    std::vector<int32_t> tgt(W), src(W);
    for (int64_t r = r0; r < r1; ++r) {
      const int64_t b = r / H, y = r % H;
      const disp_t* drow = disp + r * W;
      std::fill(keys.begin(), keys.end(), uint64_t(0));
      for (int64_t x = 0; x < W; ++x) {
        const float d = static_cast<float>(drow[x]);
        const int64_t t = target_column(x, baseline, d, W);
        tgt[x] = static_cast<int32_t>(t);
        if (t < 0) continue;
        const uint64_t k = zkey(d, x);
        if (k > keys[t]) keys[t] = k;
      }
      bool* hrow = hole + r * W;
      disp_t* rdrow = rdisp + r * W;
      std::vector<int32_t>& row_holes = holes[r];
      row_holes.clear();
      for (int64_t t = 0; t < W; ++t) {
        const bool empty = keys[t] == 0;
        // With filling, a hole starts as the source pixel at its own location: what it keeps if no pass reaches
        // it, and never read before its own pass overwrites it (a pass reads only lower levels).
        src[t] = empty ? (F > 0 ? static_cast<int32_t>(t) : -1) : static_cast<int32_t>(key_source(keys[t]));
        hrow[t] = empty;
        if (empty) row_holes.push_back(static_cast<int32_t>(t));
        rdrow[t] = src[t] < 0 ? disp_t(0) : drow[src[t]];
      }
      const img_t* irow = image + b * C * HW + y * W;
      img_t* orow = out + b * C * HW + y * W;
      for (int64_t c = 0; c < C; ++c) {
        const img_t* ic = irow + c * HW;
        img_t* oc = orow + c * HW;
        if (F > 0) {
          for (int64_t t = 0; t < W; ++t) oc[t] = ic[src[t]];
        } else {
          for (int64_t t = 0; t < W; ++t) oc[t] = src[t] < 0 ? img_t(0) : ic[src[t]];
        }
      }
      bool* vrow = valid + r * W;
      for (int64_t x = 0; x < W; ++x) vrow[x] = tgt[x] >= 0 && src[tgt[x]] == x;  // the winner is unique
      if (F > 0) horizontal_distance(row_holes, hd + r * W, W, F);
    }
  });
}

std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor> render_cpu(const at::Tensor& image_in,
                                                                      const at::Tensor& disparity_in,
                                                                      double baseline, int64_t fill_iters) {
  check_render_inputs(image_in, disparity_in, baseline, fill_iters);
  TORCH_CHECK(image_in.device().is_cpu(), "image must be a CPU tensor for the CPU kernel");
  const at::Tensor image = image_in.contiguous();
  const at::Tensor disparity = disparity_in.contiguous();
  const int64_t B = image.size(0), C = image.size(1), H = image.size(2), W = image.size(3);
  at::Tensor out, rdisp, hole, valid;
  std::tie(out, rdisp, hole, valid) = empty_render_outputs(image, disparity);
  if (B * H * W == 0) return {out, rdisp, hole, valid};
  const int F = effective_fill_iters(fill_iters, H, W);
  const int64_t HW = H * W;
  // horizontal distances and levels (one byte per pixel each); only needed when filling
  at::Tensor hdist = at::empty({F > 0 ? B : 0, 1, H, W}, image.options().dtype(at::kByte));
  at::Tensor level = at::empty_like(hdist);
  uint8_t* hd_p = hdist.data_ptr<uint8_t>();
  uint8_t* lev_p = level.data_ptr<uint8_t>();
  RowLists holes(static_cast<size_t>(B * H));

  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, image.scalar_type(), "render_cpu_image", [&] {
    using img_t = scalar_t;
    AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, disparity.scalar_type(), "render_cpu_disp", [&] {
      using disp_t = scalar_t;
      const img_t* img_p = image.data_ptr<img_t>();
      const disp_t* disp_p = disparity.data_ptr<disp_t>();
      img_t* out_p = out.data_ptr<img_t>();
      disp_t* rdisp_p = rdisp.data_ptr<disp_t>();
      splat_rows<img_t, disp_t>(img_p, disp_p, out_p, rdisp_p, hole.data_ptr<bool>(), valid.data_ptr<bool>(),
                                hd_p, holes, B, C, H, W, static_cast<float>(baseline), F);
      if (F == 0) return;
      // Hole filling, one image per task: the passes need the previous pass of the neighbouring rows, and
      // images are independent, so this needs no barrier between passes.
      at::parallel_for(0, B, 1, [&](int64_t b0, int64_t b1) {
        for (int64_t b = b0; b < b1; ++b) {
          compute_levels(hd_p, lev_p, holes, H, W, F, b * H, (b + 1) * H);
          // Pass k: every level-k pixel takes the mean of its level-(k-1) neighbours, final since pass k-1.
          for (int k = 1; k <= F; ++k) {
            for (int64_t y = 0; y < H; ++y) {
              const int64_t r = b * H + y;
              const std::vector<int32_t>& list = holes[r];
              const auto range = level_range(list, lev_p + r * W, k);
              for (size_t i = range.first; i < range.second; ++i) {
                const int64_t x = list[i], p = y * W + x;
                const uint32_t m = neighbours_below(lev_p + b * HW, H, W, y, x, k);
                fill_mean<img_t, at::opmath_type<img_t>>(out_p + b * C * HW, C, HW, W, p, m);
                fill_mean<disp_t, at::opmath_type<disp_t>>(rdisp_p + b * HW, 1, HW, W, p, m);
              }
            }
          }
        }
      });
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
  TORCH_CHECK(disparity_in.device().is_cpu(), "disparity must be a CPU tensor for the CPU kernel");
  const at::Tensor grad = grad_rendered_in.contiguous();
  const at::Tensor grad_d = grad_rdisp_in.contiguous();
  const at::Tensor disparity = disparity_in.contiguous();
  const at::Tensor hole = hole_in.contiguous();
  const at::Tensor valid = valid_in.contiguous();
  TORCH_CHECK(grad_d.scalar_type() == disparity.scalar_type(),
              "grad_rendered_disparity must have the disparity's dtype ", disparity.scalar_type(), ", got ",
              grad_d.scalar_type());
  const int64_t B = grad.size(0), C = grad.size(1), H = grad.size(2), W = grad.size(3);
  at::Tensor gimg = at::empty({B, C, H, W}, grad.options());
  at::Tensor gdisp = at::empty({B, 1, H, W}, grad_d.options());
  if (B * H * W == 0) return {gimg, gdisp};
  const int F = effective_fill_iters(fill_iters, H, W);
  const int64_t HW = H * W, rows = B * H;

  // Levels, exactly as the forward computed them.
  at::Tensor hdist = at::empty({B, 1, H, W}, hole.options().dtype(at::kByte));
  at::Tensor level = at::empty({B, 1, H, W}, hole.options().dtype(at::kByte));
  at::Tensor eflag = at::zeros({B, 1, H, W}, hole.options().dtype(at::kByte));
  uint8_t* hd_p = hdist.data_ptr<uint8_t>();
  uint8_t* lev_p = level.data_ptr<uint8_t>();
  uint8_t* ef_p = eflag.data_ptr<uint8_t>();
  const bool* hole_p = hole.data_ptr<bool>();
  RowLists holes(static_cast<size_t>(rows));
  at::parallel_for(0, B, 1, [&](int64_t b0, int64_t b1) {
    for (int64_t r = b0 * H; r < b1 * H; ++r) {
      for (int64_t x = 0; x < W; ++x)
        if (hole_p[r * W + x]) holes[r].push_back(static_cast<int32_t>(x));
      horizontal_distance(holes[r], hd_p + r * W, W, F);
    }
    for (int64_t b = b0; b < b1; ++b) compute_levels(hd_p, lev_p, holes, H, W, F, b * H, (b + 1) * H);
  });
  const bool* valid_p = valid.data_ptr<bool>();
  const float bl = static_cast<float>(baseline);

  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, grad.scalar_type(), "render_backward_cpu_image", [&] {
    using img_t = scalar_t;
    using img_acc = at::opmath_type<img_t>;
    AT_DISPATCH_FLOATING_TYPES_AND2(
        at::kHalf, at::kBFloat16, disparity.scalar_type(), "render_backward_cpu_disp", [&] {
          using disp_t = scalar_t;
          using disp_acc = at::opmath_type<disp_t>;
          // Extra gradient of filled-from pixels; only entries marked in eflag are ever read.
          at::Tensor e_img = at::empty({B, C, H, W}, grad.options().dtype(c10::CppTypeToScalarType<img_acc>::value));
          at::Tensor e_disp =
              at::empty({B, 1, H, W}, grad.options().dtype(c10::CppTypeToScalarType<disp_acc>::value));
          const img_t* g_p = grad.data_ptr<img_t>();
          const disp_t* gd_p = grad_d.data_ptr<disp_t>();
          img_acc* e_p = e_img.data_ptr<img_acc>();
          disp_acc* ed_p = e_disp.data_ptr<disp_acc>();
          // Pass k in reverse: the pixels next to a level-k pixel gather its gradient. One image per task, as
          // in the forward.
          at::parallel_for(0, B, 1, [&](int64_t b0, int64_t b1) {
            std::vector<int64_t> stamp(W, -1);
            std::vector<int32_t> cand;
            for (int64_t b = b0; b < b1; ++b) {
              const uint8_t* lev = lev_p + b * HW;
              for (int k = F; k >= 1; --k) {
                for (int64_t y = 0; y < H; ++y) {
                  const int64_t r = b * H + y;
                  const int64_t token = r * (F + 1) + k;  // unique per (row, pass)
                  cand.clear();
                  for (int64_t dy = -1; dy <= 1; ++dy) {
                    if (y + dy < 0 || y + dy >= H) continue;
                    const std::vector<int32_t>& list = holes[r + dy];
                    const auto range = level_range(list, lev_p + (r + dy) * W, k);
                    for (size_t i = range.first; i < range.second; ++i) {
                      const int32_t x = list[i];
                      for (int32_t xx = std::max<int32_t>(0, x - 1); xx <= std::min<int64_t>(W - 1, x + 1); ++xx)
                        if (stamp[xx] != token) {
                          stamp[xx] = token;
                          cand.push_back(xx);
                        }
                    }
                  }
                  for (const int32_t x : cand) {
                    fill_backward_pixel<img_t, img_acc>(g_p + b * C * HW, e_p + b * C * HW, C, HW, lev,
                                                        ef_p + b * HW, H, W, y, x, k);
                    fill_backward_pixel<disp_t, disp_acc>(gd_p + b * HW, ed_p + b * HW, 1, HW, lev, ef_p + b * HW,
                                                          H, W, y, x, k);
                  }
                }
              }
            }
          });
          const disp_t* disp_p = disparity.data_ptr<disp_t>();
          img_t* gi_p = gimg.data_ptr<img_t>();
          disp_t* gdo_p = gdisp.data_ptr<disp_t>();
          for_rows(rows, W, [&](int64_t r) {
            const int64_t b = r / H, y = r % H;
            const uint8_t* lev = lev_p + b * HW;
            const uint8_t* ef = ef_p + b * HW;
            for (int64_t x = 0; x < W; ++x) {
              const int64_t p = r * W + x;
              const int64_t t = valid_p[p] ? target_column(x, bl, static_cast<float>(disp_p[p]), W) : -1;
              gather_backward_pixel<img_t, img_acc>(g_p + b * C * HW, e_p + b * C * HW, gi_p + b * C * HW, C, HW,
                                                    lev, ef, W, y, x, t, F);
              gather_backward_pixel<disp_t, disp_acc>(gd_p + b * HW, ed_p + b * HW, gdo_p + b * HW, 1, HW, lev, ef,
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
