// Argument checks shared by the CPU and CUDA entry points: every message names the argument.
#pragma once

#include <ATen/ATen.h>

#include <cmath>
#include <tuple>

#include "render_common.h"

namespace pseudostereo {

inline void check_render_inputs(const at::Tensor& image, const at::Tensor& disparity, double baseline,
                                int64_t fill_iters) {
  TORCH_CHECK(image.dim() == 4, "image must have shape [B, C, H, W], got ", image.sizes());
  TORCH_CHECK(disparity.dim() == 4 && disparity.size(1) == 1, "disparity must have shape [B, 1, H, W], got ",
              disparity.sizes());
  TORCH_CHECK(disparity.size(0) == image.size(0) && disparity.size(2) == image.size(2) &&
                  disparity.size(3) == image.size(3),
              "disparity must have the same B, H, W as image ", image.sizes(), ", got ", disparity.sizes());
  TORCH_CHECK(at::isFloatingType(image.scalar_type()), "image must be a floating tensor, got ",
              image.scalar_type());
  TORCH_CHECK(at::isFloatingType(disparity.scalar_type()), "disparity must be a floating tensor, got ",
              disparity.scalar_type());
  TORCH_CHECK(image.device() == disparity.device(), "image and disparity must be on the same device, got ",
              image.device(), " and ", disparity.device());
  TORCH_CHECK(std::isfinite(baseline), "baseline must be finite, got ", baseline);
  TORCH_CHECK(fill_iters >= 0, "fill_iters must be >= 0, got ", fill_iters);
  TORCH_CHECK(image.size(3) <= (int64_t(1) << 24), "image width must be at most 2^24 (columns are exact in "
              "float32), got ", image.size(3));
}

// Passes beyond max(H, W) change nothing (every reachable pixel is filled by then), so they are clamped;
// the uint8 level map then bounds what remains.
inline int effective_fill_iters(int64_t fill_iters, int64_t H, int64_t W) {
  const int64_t f = std::min<int64_t>(fill_iters, std::max<int64_t>(H, W));
  TORCH_CHECK(f <= kMaxFillIters, "fill_iters must be at most ", kMaxFillIters, " for an image of ", H, "x", W,
              ", got ", fill_iters);
  return static_cast<int>(f);
}

inline void check_render_backward_inputs(const at::Tensor& grad_rendered, const at::Tensor& grad_rdisp,
                                         const at::Tensor& disparity, const at::Tensor& hole,
                                         const at::Tensor& valid, int64_t fill_iters) {
  TORCH_CHECK(disparity.dim() == 4 && disparity.size(1) == 1, "disparity must have shape [B, 1, H, W], got ",
              disparity.sizes());
  const auto B = disparity.size(0), H = disparity.size(2), W = disparity.size(3);
  TORCH_CHECK(grad_rendered.dim() == 4 && grad_rendered.size(0) == B && grad_rendered.size(2) == H &&
                  grad_rendered.size(3) == W,
              "grad_rendered must have shape [B, C, H, W] matching disparity ", disparity.sizes(), ", got ",
              grad_rendered.sizes());
  TORCH_CHECK(grad_rdisp.sizes() == disparity.sizes(), "grad_rendered_disparity must have shape ",
              disparity.sizes(), ", got ", grad_rdisp.sizes());
  TORCH_CHECK(hole.sizes() == disparity.sizes() && hole.scalar_type() == at::kBool,
              "hole must be a bool tensor of shape ", disparity.sizes());
  TORCH_CHECK(valid.sizes() == disparity.sizes() && valid.scalar_type() == at::kBool,
              "valid must be a bool tensor of shape ", disparity.sizes());
  TORCH_CHECK(at::isFloatingType(grad_rendered.scalar_type()) && at::isFloatingType(grad_rdisp.scalar_type()),
              "gradients must be floating tensors");
  TORCH_CHECK(fill_iters >= 0, "fill_iters must be >= 0, got ", fill_iters);
  for (const at::Tensor* t : {&grad_rendered, &grad_rdisp, &hole, &valid})
    TORCH_CHECK(t->device() == disparity.device(), "all render_backward inputs must be on ", disparity.device());
}

// The four outputs of render for contiguous inputs: rendered (image dtype), rendered_disparity (disparity
// dtype), hole and valid (bool), all [B, *, H, W] on the inputs' device, uninitialised.
inline std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor> empty_render_outputs(const at::Tensor& image,
                                                                                      const at::Tensor& disparity) {
  const int64_t B = image.size(0), C = image.size(1), H = image.size(2), W = image.size(3);
  return {at::empty({B, C, H, W}, image.options()), at::empty({B, 1, H, W}, disparity.options()),
          at::empty({B, 1, H, W}, image.options().dtype(at::kBool)),
          at::empty({B, 1, H, W}, image.options().dtype(at::kBool))};
}

}  // namespace pseudostereo
