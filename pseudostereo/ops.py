"""Python face of the render op: loads ``pseudostereo._C``, registers the fake kernel and autograd.

``torch.ops.pseudostereo.render`` is defined in C++ (``csrc/render.cpp``) with CPU and CUDA kernels in
``csrc/cpu`` and ``csrc/cuda``. Here we register, in Python as the PyTorch custom-op guide recommends:

* a fake (meta) kernel, so ``torch.compile`` can trace the op without running it;
* autograd: the backward is itself a registered op, ``torch.ops.pseudostereo.render_backward``.

The same holds for ``torch.ops.pseudostereo.soft_argmin_upsample`` (PSMNet's trilinear upsampling and
soft-argmin in one op, ``csrc/{cpu,cuda}/regression_kernel*``), whose wrapper is :func:`soft_argmin_upsample`.

``render`` below is the user-facing wrapper returning a ``RenderOutput`` named tuple. When the compiled
extension is missing (a source checkout that was not built), it falls back to ``pseudostereo.reference``
with a warning that says why.
"""
from __future__ import annotations

import warnings
from typing import NamedTuple

import torch

from . import reference

__all__ = [
    "render",
    "RenderOutput",
    "soft_argmin_upsample",
    "HAS_EXTENSION",
    "EXTENSION_ERROR",
    "extension_has_cuda",
]

try:
    from . import _C  # noqa: F401  (importing registers the ops with the dispatcher)

    HAS_EXTENSION = True
    EXTENSION_ERROR: str | None = None
except ImportError as exc:  # the fallback is announced, never silent (see render())
    HAS_EXTENSION = False
    EXTENSION_ERROR = f"{type(exc).__name__}: {exc}"


class RenderOutput(NamedTuple):
    """Result of :func:`render`.

    Attributes:
        image: [B, C, H, W], the image's dtype, target-aligned rendered view (holes filled).
        disparity: [B, 1, H, W], the disparity's dtype, target-aligned disparity of the winners (filled).
        hole: [B, 1, H, W] bool, target-aligned: no source landed here (before filling).
        valid: [B, 1, H, W] bool, source-aligned: the source landed in bounds and won the z-buffer.
    """

    image: torch.Tensor
    disparity: torch.Tensor
    hole: torch.Tensor
    valid: torch.Tensor


# Read once at import: the kernels are registered when _C loads and never change, and a module constant keeps
# the wrapper traceable by torch.compile (dynamo breaks the graph on the dispatcher query itself).
_HAS_CUDA_KERNEL = HAS_EXTENSION and torch._C._dispatch_has_kernel_for_dispatch_key("pseudostereo::render", "CUDA")


def extension_has_cuda() -> bool:
    """True when the compiled extension carries the CUDA kernel."""
    return _HAS_CUDA_KERNEL


if HAS_EXTENSION:

    @torch.library.register_fake("pseudostereo::render")
    def _render_fake(image, disparity, baseline=1.0, fill_iters=4):
        b, c, h, w = image.shape
        return (
            image.new_empty((b, c, h, w)),
            disparity.new_empty((b, 1, h, w)),
            image.new_empty((b, 1, h, w), dtype=torch.bool),
            image.new_empty((b, 1, h, w), dtype=torch.bool),
        )

    @torch.library.register_fake("pseudostereo::render_backward")
    def _render_backward_fake(grad_image, grad_disparity, disparity, hole, valid, baseline, fill_iters):
        return grad_image.new_empty(grad_image.shape), grad_disparity.new_empty(grad_disparity.shape)

    def _setup_context(ctx, inputs, output):
        _image, disparity, baseline, fill_iters = inputs
        _rendered, _rdisp, hole, valid = output
        ctx.save_for_backward(disparity, hole, valid)
        ctx.baseline = baseline
        ctx.fill_iters = fill_iters

    def _backward(ctx, grad_rendered, grad_rdisp, _grad_hole, _grad_valid):
        disparity, hole, valid = ctx.saved_tensors
        b, _, h, w = hole.shape
        if grad_rendered is None:  # only rendered_disparity was used downstream
            grad_rendered = disparity.new_zeros((b, 0, h, w))
        if grad_rdisp is None:
            grad_rdisp = torch.zeros_like(disparity)
        grad_image, grad_disparity = torch.ops.pseudostereo.render_backward(
            grad_rendered, grad_rdisp, disparity, hole, valid, ctx.baseline, ctx.fill_iters
        )
        if grad_image.shape[1] == 0 and ctx.needs_input_grad[0]:
            grad_image = None  # autograd treats None as zeros of the image's shape
        return grad_image, grad_disparity, None, None

    torch.library.register_autograd("pseudostereo::render", _backward, setup_context=_setup_context)

    @torch.library.register_fake("pseudostereo::soft_argmin_upsample")
    def _soft_argmin_upsample_fake(cost, depth, height, width):
        dtype = torch.float64 if cost.dtype == torch.float64 else torch.float32
        return cost.new_empty((cost.shape[0], 1, height, width), dtype=dtype)

    @torch.library.register_fake("pseudostereo::soft_argmin_upsample_backward")
    def _soft_argmin_upsample_backward_fake(grad, cost, depth):
        return cost.new_empty(cost.shape)

    def _sau_setup_context(ctx, inputs, output):
        cost, depth, _height, _width = inputs
        ctx.save_for_backward(cost)
        ctx.depth = depth

    def _sau_backward(ctx, grad):
        (cost,) = ctx.saved_tensors
        return torch.ops.pseudostereo.soft_argmin_upsample_backward(grad, cost, ctx.depth), None, None, None

    torch.library.register_autograd(
        "pseudostereo::soft_argmin_upsample", _sau_backward, setup_context=_sau_setup_context
    )


_warned = False


def render(
    image: torch.Tensor, disparity: torch.Tensor, baseline: float = 1.0, fill_iters: int = 4
) -> RenderOutput:
    """Forward-splat ``image`` with its own ``disparity`` into the view ``baseline`` baselines to the right.

    Args:
        image: [B, C, H, W] floating (float16/bfloat16/float32/float64), source view.
        disparity: [B, 1, H, W] floating, source-aligned disparity in pixels (positive for the left view).
        baseline: +1.0 synthesises the view one baseline to the right (the right view from the left
            image), -1.0 one baseline to the left; fractional values scale the shift.
        fill_iters: hole-filling passes (0 leaves holes at 0).

    Returns:
        :class:`RenderOutput` ``(image, disparity, hole, valid)``; see docs/render.md for the exact rules.
    """
    reference.check_render_args(image, disparity, baseline, fill_iters)
    if HAS_EXTENSION:
        if image.device.type not in ("cpu", "cuda"):
            raise ValueError(f"image is on {image.device}; the render op supports cpu and cuda tensors")
        if image.device.type == "cuda" and not _HAS_CUDA_KERNEL:
            raise RuntimeError(
                "image is a CUDA tensor but pseudostereo._C was built without its CUDA kernel; rebuild where "
                "nvcc is found (see README), or use pseudostereo.reference.render"
            )
        return RenderOutput(*torch.ops.pseudostereo.render(image, disparity, float(baseline), int(fill_iters)))
    global _warned
    if not _warned:
        warnings.warn(
            "pseudostereo._C is not built; using the pure-PyTorch reference render "
            f"({EXTENSION_ERROR}). Build with `pip install --no-build-isolation .`.",
            RuntimeWarning,
            stacklevel=2,
        )
        _warned = True
    return RenderOutput(*reference.render(image, disparity, float(baseline), int(fill_iters)))


def soft_argmin_upsample(cost: torch.Tensor, depth: int, height: int, width: int) -> torch.Tensor:
    """Soft-argmin disparity of a low-resolution cost volume upsampled trilinearly, without storing the volume.

    Args:
        cost: [B, d, h, w] floating logits over d disparity planes (e.g. PSMNet's 1/4-resolution cost).
        depth, height, width: the upsampled size [depth, height, width] (``align_corners=False``, as
            ``F.interpolate(mode="trilinear")``); plane i is disparity i.

    Returns:
        [B, 1, height, width], ``sum_i i * softmax_i`` over the depth planes; float32 (float64 for float64
        cost), computed in that precision whatever the cost's dtype. Differentiable with respect to ``cost``
        (a deterministic backward). Where the extension is missing, or the tensor is on a device it has no
        kernel for, this is :func:`pseudostereo.reference.soft_argmin_upsample` (same values and gradients,
        with the full-resolution volume in memory).
    """
    reference.check_soft_argmin_upsample_args(cost, depth, height, width)
    if soft_argmin_upsample_compiled(cost.device):
        return torch.ops.pseudostereo.soft_argmin_upsample(cost, depth, height, width)
    return reference.soft_argmin_upsample(cost, depth, height, width)


def soft_argmin_upsample_compiled(device: torch.device) -> bool:
    """True when :func:`soft_argmin_upsample` runs the compiled kernel for tensors on ``device``."""
    return HAS_EXTENSION and (device.type == "cpu" or (device.type == "cuda" and _HAS_CUDA_KERNEL))
