// CUDA kernels of pseudostereo::soft_argmin_upsample and its backward (index math: csrc/regression_common.h).
//
// Forward: one thread per output pixel walks its D upsampled planes with an online softmax; neighbouring
// threads read the same few input cells, which the L1 cache serves, and the [D, H, W] volume is never stored.
// Backward: one thread per output pixel writes the gradients of its d bilinear samples ([B, d, H, W] in the
// accumulation type), then one thread per input cell gathers them with the forward's weights: no atomics,
// so it is deterministic. All loops are grid-stride with 64-bit indices.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/OpMathType.h>
#include <c10/cuda/CUDAException.h>
#include <c10/cuda/CUDAGuard.h>
#include <c10/cuda/CUDAStream.h>
#include <torch/library.h>

#include "cuda/launch.cuh"
#include "regression_checks.h"
#include "regression_common.h"

namespace pseudostereo {
namespace {

template <typename scalar_t, typename acc_t>
__global__ void soft_argmin_upsample_kernel(const scalar_t* __restrict__ cost, acc_t* __restrict__ out, int64_t B,
                                            int64_t d, int64_t h, int64_t w, int64_t D, int64_t H, int64_t W) {
  const int64_t n = B * H * W;
  for (int64_t p = blockIdx.x * int64_t(blockDim.x) + threadIdx.x; p < n; p += int64_t(gridDim.x) * blockDim.x) {
    const int64_t x = p % W, y = (p / W) % H, b = p / (H * W);
    const auto sa = soft_argmin_pixel<scalar_t, acc_t>(cost + b * d * h * w, d, D, h * w, w,
                                                       linear_taps<acc_t>(y, h, H), linear_taps<acc_t>(x, w, W));
    out[p] = sa.e / sa.s;
  }
}

template <typename scalar_t, typename acc_t>
__global__ void soft_argmin_pixel_backward_kernel(const scalar_t* __restrict__ cost, const acc_t* __restrict__ grad,
                                                  acc_t* __restrict__ gc, int64_t B, int64_t d, int64_t h, int64_t w,
                                                  int64_t D, int64_t H, int64_t W) {
  const int64_t n = B * H * W;
  for (int64_t p = blockIdx.x * int64_t(blockDim.x) + threadIdx.x; p < n; p += int64_t(gridDim.x) * blockDim.x) {
    const int64_t x = p % W, y = (p / W) % H, b = p / (H * W);
    soft_argmin_pixel_backward<scalar_t, acc_t>(cost + b * d * h * w, d, D, h * w, w, linear_taps<acc_t>(y, h, H),
                                                linear_taps<acc_t>(x, w, W), grad[p],
                                                gc + b * d * H * W + y * W + x, H * W);
  }
}

template <typename scalar_t, typename acc_t>
__global__ void soft_argmin_gather_kernel(const acc_t* __restrict__ gc, scalar_t* __restrict__ grad_cost,
                                          int64_t planes, int64_t h, int64_t w, int64_t H, int64_t W) {
  const int64_t n = planes * h * w;
  for (int64_t p = blockIdx.x * int64_t(blockDim.x) + threadIdx.x; p < n; p += int64_t(gridDim.x) * blockDim.x) {
    const int64_t j = p % w, i = (p / w) % h, plane = p / (h * w);
    grad_cost[p] = static_cast<scalar_t>(gather_cell<acc_t>(gc + plane * H * W, i, j, h, w, H, W));
  }
}

at::Tensor soft_argmin_upsample_cuda(const at::Tensor& cost_in, int64_t depth, int64_t height, int64_t width) {
  check_soft_argmin_upsample_inputs(cost_in, depth, height, width);
  const c10::cuda::CUDAGuard guard(cost_in.device());
  const at::Tensor cost = cost_in.contiguous();
  const int64_t B = cost.size(0), d = cost.size(1), h = cost.size(2), w = cost.size(3);
  at::Tensor out = at::empty({B, 1, height, width}, cost.options().dtype(soft_argmin_result_dtype(cost)));
  if (out.numel() == 0) return out;
  const auto stream = c10::cuda::getCurrentCUDAStream();
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, cost.scalar_type(), "soft_argmin_upsample_cuda", [&] {
    using acc_t = at::opmath_type<scalar_t>;
    soft_argmin_upsample_kernel<scalar_t, acc_t><<<blocks_for(out.numel()), kThreads, 0, stream>>>(
        cost.data_ptr<scalar_t>(), out.data_ptr<acc_t>(), B, d, h, w, depth, height, width);
    C10_CUDA_KERNEL_LAUNCH_CHECK();
  });
  return out;
}

at::Tensor soft_argmin_upsample_backward_cuda(const at::Tensor& grad_in, const at::Tensor& cost_in, int64_t depth) {
  check_soft_argmin_upsample_backward_inputs(grad_in, cost_in, depth);
  const c10::cuda::CUDAGuard guard(cost_in.device());
  const at::Tensor cost = cost_in.contiguous();
  const int64_t B = cost.size(0), d = cost.size(1), h = cost.size(2), w = cost.size(3);
  const int64_t H = grad_in.size(2), W = grad_in.size(3);
  at::Tensor grad_cost = at::empty_like(cost);
  if (grad_cost.numel() == 0) return grad_cost;
  const auto acc_type = soft_argmin_result_dtype(cost);
  const at::Tensor grad = grad_in.to(acc_type).contiguous();
  at::Tensor gc = at::empty({B, d, H, W}, cost.options().dtype(acc_type));
  const auto stream = c10::cuda::getCurrentCUDAStream();
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, cost.scalar_type(), "soft_argmin_upsample_bwd_cuda", [&] {
    using acc_t = at::opmath_type<scalar_t>;
    soft_argmin_pixel_backward_kernel<scalar_t, acc_t><<<blocks_for(B * H * W), kThreads, 0, stream>>>(
        cost.data_ptr<scalar_t>(), grad.data_ptr<acc_t>(), gc.data_ptr<acc_t>(), B, d, h, w, depth, H, W);
    C10_CUDA_KERNEL_LAUNCH_CHECK();
    soft_argmin_gather_kernel<scalar_t, acc_t><<<blocks_for(grad_cost.numel()), kThreads, 0, stream>>>(
        gc.data_ptr<acc_t>(), grad_cost.data_ptr<scalar_t>(), B * d, h, w, H, W);
    C10_CUDA_KERNEL_LAUNCH_CHECK();
  });
  return grad_cost;
}

}  // namespace

TORCH_LIBRARY_IMPL(pseudostereo, CUDA, m) {
  m.impl("soft_argmin_upsample", &soft_argmin_upsample_cuda);
  m.impl("soft_argmin_upsample_backward", &soft_argmin_upsample_backward_cuda);
}

}  // namespace pseudostereo
