// CPU kernels of pseudostereo::render and pseudostereo::render_backward.
//
// Rows are independent in the splat (a pixel only moves along its own row), so each thread takes a block of
// rows and keeps that row's z-buffer (W uint64 keys) in a private buffer: no atomics, no locks. The splat
// also lists each row's holes; the hole-filling passes then visit only those pixels, updating the level map
// in place (see LevelLoad in render_common.h for why that is race-free in effect). The backward recomputes
// the levels the same way and runs the transposed passes as gathers over the pixels next to filled holes,
// so it is deterministic.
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

// Splat, z-test and resolve of every row; writes the initial level map (0 landed, kUnfilled hole) and lists
// each row's holes.
template <typename img_t, typename disp_t>
void splat_rows(const img_t* image, const disp_t* disp, img_t* out, disp_t* rdisp, bool* hole, bool* valid,
                uint8_t* level, RowLists& holes, int64_t B, int64_t C, int64_t H, int64_t W, float baseline) {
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
      std::vector<int32_t>& row_holes = holes[r];
      row_holes.clear();
      for (int64_t t = 0; t < W; ++t) {
        const bool empty = keys[t] == 0;
        hrow[t] = empty;
        lrow[t] = empty ? kUnfilled : 0;
        if (empty) {
          row_holes.push_back(static_cast<int32_t>(t));
          rdrow[t] = disp_t(0);
        } else {
          rdrow[t] = drow[key_source(keys[t])];
        }
      }
      const img_t* irow = image + b * C * HW + y * W;
      img_t* orow = out + b * C * HW + y * W;
      for (int64_t c = 0; c < C; ++c) {
        const img_t* ic = irow + c * HW;
        img_t* oc = orow + c * HW;
        for (int64_t t = 0; t < W; ++t) oc[t] = keys[t] == 0 ? img_t(0) : ic[key_source(keys[t])];
      }
      bool* vrow = valid + r * W;
      for (int64_t x = 0; x < W; ++x) vrow[x] = tgt[x] >= 0 && keys[tgt[x]] == mine[x];
    }
  });
}

// Pass k of the level computation over the listed still-unfilled pixels of every row: a pixel with a
// neighbour filled before pass k becomes level k; `on_fill(row, x)` runs for it. The lists keep what stays
// unfilled.
template <typename Fn>
void level_pass(uint8_t* level, RowLists& unfilled, int64_t H, int64_t W, int k, const Fn& on_fill) {
  const int64_t HW = H * W;
  for_rows(static_cast<int64_t>(unfilled.size()), W, [&](int64_t r) {
    std::vector<int32_t>& list = unfilled[r];
    if (list.empty()) return;
    const int64_t b = r / H, y = r % H;
    uint8_t* lev = level + b * HW;
    size_t keep = 0;
    for (const int32_t x : list) {
      const uint32_t m = neighbours_below(lev, H, W, y, x, k);
      if (m != 0) {
        on_fill(r, b, y, static_cast<int64_t>(x), m);
        level_store(lev + y * W + x, static_cast<uint8_t>(k));
      } else {
        list[keep++] = x;
      }
    }
    list.resize(keep);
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
  at::Tensor out = at::empty({B, C, H, W}, image.options());
  at::Tensor rdisp = at::empty({B, 1, H, W}, disparity.options());
  at::Tensor hole = at::empty({B, 1, H, W}, image.options().dtype(at::kBool));
  at::Tensor valid = at::empty({B, 1, H, W}, image.options().dtype(at::kBool));
  if (B * H * W == 0) return {out, rdisp, hole, valid};
  const int F = effective_fill_iters(fill_iters, H, W);
  const int64_t HW = H * W;
  at::Tensor level = at::empty({B, 1, H, W}, image.options().dtype(at::kByte));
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
                                lev_p, holes, B, C, H, W, static_cast<float>(baseline));
      if (F == 0) return;
      // Pass k: a still-unfilled pixel with a neighbour filled before pass k takes the mean of those
      // neighbours (whose values were final before the pass began) and becomes level k.
      for (int k = 1; k <= F; ++k) {
        level_pass(lev_p, holes, H, W, k, [&](int64_t, int64_t b, int64_t y, int64_t x, uint32_t m) {
          const int64_t p = y * W + x;
          fill_mean<img_t, at::opmath_type<img_t>>(out_p + b * C * HW, C, HW, W, p, m);
          fill_mean<disp_t, at::opmath_type<disp_t>>(rdisp_p + b * HW, 1, HW, W, p, m);
        });
      }
      // Still unfilled after the passes: the source pixel at the same location.
      for_rows(B * H, W, [&](int64_t r) {
        const int64_t b = r / H, y = r % H;
        for (const int32_t x : holes[r]) {
          copy_pixel(out_p + b * C * HW, img_p + b * C * HW, C, HW, y * W + x);
          copy_pixel(rdisp_p + b * HW, disp_p + b * HW, 1, HW, y * W + x);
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

  // Levels, exactly as the forward computed them, remembering which pixels each pass filled.
  at::Tensor level = at::empty({B, 1, H, W}, hole.options().dtype(at::kByte));
  at::Tensor eflag = at::zeros({B, 1, H, W}, hole.options().dtype(at::kByte));
  uint8_t* lev_p = level.data_ptr<uint8_t>();
  uint8_t* ef_p = eflag.data_ptr<uint8_t>();
  const bool* hole_p = hole.data_ptr<bool>();
  RowLists unfilled(static_cast<size_t>(rows));
  std::vector<RowLists> filled_at(static_cast<size_t>(F) + 1);  // filled_at[k][row]: columns filled in pass k
  for_rows(rows, W, [&](int64_t r) {
    for (int64_t x = 0; x < W; ++x) {
      lev_p[r * W + x] = hole_p[r * W + x] ? kUnfilled : 0;
      if (hole_p[r * W + x]) unfilled[r].push_back(static_cast<int32_t>(x));
    }
  });
  for (int k = 1; k <= F; ++k) {
    filled_at[k].resize(static_cast<size_t>(rows));
    level_pass(lev_p, unfilled, H, W, k, [&](int64_t r, int64_t, int64_t, int64_t x, uint32_t) {
      filled_at[k][r].push_back(static_cast<int32_t>(x));
    });
  }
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
          // Pass k in reverse: the pixels next to a level-k pixel gather its gradient.
          for (int k = F; k >= 1; --k) {
            at::parallel_for(0, rows, row_grain(W), [&](int64_t r0, int64_t r1) {
              std::vector<int32_t> stamp(W, -1), cand;
              for (int64_t r = r0; r < r1; ++r) {
                const int64_t b = r / H, y = r % H;
                cand.clear();
                for (int64_t dy = -1; dy <= 1; ++dy) {
                  if (y + dy < 0 || y + dy >= H) continue;
                  for (const int32_t x : filled_at[k][r + dy])
                    for (int32_t xx = std::max<int32_t>(0, x - 1); xx <= std::min<int64_t>(W - 1, x + 1); ++xx)
                      if (stamp[xx] != r) {
                        stamp[xx] = static_cast<int32_t>(r);
                        cand.push_back(xx);
                      }
                }
                const uint8_t* lev = lev_p + b * HW;
                for (const int32_t x : cand) {
                  fill_backward_pixel<img_t, img_acc>(g_p + b * C * HW, e_p + b * C * HW, C, HW, lev, ef_p + b * HW,
                                                      H, W, y, x, k);
                  fill_backward_pixel<disp_t, disp_acc>(gd_p + b * HW, ed_p + b * HW, 1, HW, lev, ef_p + b * HW, H,
                                                        W, y, x, k);
                }
              }
            });
          }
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
