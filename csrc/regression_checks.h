// Argument checks of soft_argmin_upsample and its backward, shared by the CPU and CUDA entry points.
#pragma once

#include <ATen/ATen.h>

namespace pseudostereo {

inline void check_soft_argmin_upsample_inputs(const at::Tensor& cost, int64_t depth, int64_t height,
                                              int64_t width) {
  TORCH_CHECK(cost.dim() == 4, "cost must have shape [B, d, h, w], got ", cost.sizes());
  TORCH_CHECK(at::isFloatingType(cost.scalar_type()), "cost must be a floating tensor, got ", cost.scalar_type());
  TORCH_CHECK(depth >= 1 && height >= 1 && width >= 1, "depth, height and width must be >= 1, got ", depth, ", ",
              height, ", ", width);
  TORCH_CHECK(cost.size(0) == 0 || (cost.size(1) >= 1 && cost.size(2) >= 1 && cost.size(3) >= 1),
              "cost must have at least one plane, row and column, got ", cost.sizes());
}

inline void check_soft_argmin_upsample_backward_inputs(const at::Tensor& grad, const at::Tensor& cost,
                                                       int64_t depth) {
  check_soft_argmin_upsample_inputs(cost, depth, 1, 1);
  TORCH_CHECK(grad.dim() == 4 && grad.size(0) == cost.size(0) && grad.size(1) == 1 && grad.size(2) >= 1 &&
                  grad.size(3) >= 1,
              "grad must have shape [B, 1, H, W] with B = ", cost.size(0), ", got ", grad.sizes());
  TORCH_CHECK(at::isFloatingType(grad.scalar_type()), "grad must be a floating tensor, got ", grad.scalar_type());
  TORCH_CHECK(grad.device() == cost.device(), "grad and cost must be on the same device, got ", grad.device(),
              " and ", cost.device());
}

// float64 cost gives a float64 result; every other floating dtype float32 (the accumulation type).
inline at::ScalarType soft_argmin_result_dtype(const at::Tensor& cost) {
  return cost.scalar_type() == at::kDouble ? at::kDouble : at::kFloat;
}

}  // namespace pseudostereo
