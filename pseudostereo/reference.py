"""Pure-PyTorch references of the render op and of the fused soft-argmin upsampling.

This is the specification in code: the test oracle for the C++/CUDA kernels and the fallback where the
extension is not built. It runs on any device and is differentiable through ordinary autograd (gather and
convolution are linear in the image and in the disparity once the z-buffer winners are fixed).

Semantics (docs/render.md says the same):

* A source pixel ``(b, y, x)`` with finite disparity ``d`` moves to column
  ``t = floor(x - baseline * d + 0.5)``, evaluated in float32 as ``((x - (baseline * d)) + 0.5)``.
  Targets outside ``[0, W)`` and non-finite disparities are dropped.
* Z-buffer: the source with the largest disparity (compared as float32, -0 == +0) wins; on equal disparity
  the smaller ``x`` wins.
* ``hole`` is target-aligned (no source landed), ``valid`` source-aligned (landed in bounds and won).
* Hole filling: ``fill_iters`` passes; a still-unfilled pixel with at least one filled 8-neighbour takes the
  mean of those neighbours' values from the previous pass. Pixels still unfilled take the source pixel at
  the same location. With ``fill_iters == 0`` holes are 0.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = [
    "render",
    "target_columns",
    "fill_levels",
    "check_render_args",
    "soft_argmin_upsample",
    "check_soft_argmin_upsample_args",
]

_LOW32 = (1 << 32) - 1


def check_render_args(image, disparity, baseline, fill_iters) -> None:
    """Raise a clear ``ValueError``/``TypeError`` naming the argument for bad input."""
    if not isinstance(image, torch.Tensor):
        raise TypeError(f"image must be a torch.Tensor, got {type(image).__name__}")
    if not isinstance(disparity, torch.Tensor):
        raise TypeError(f"disparity must be a torch.Tensor, got {type(disparity).__name__}")
    if image.dim() != 4:
        raise ValueError(f"image must have shape [B, C, H, W], got {tuple(image.shape)}")
    if disparity.dim() != 4 or disparity.shape[1] != 1:
        raise ValueError(f"disparity must have shape [B, 1, H, W], got {tuple(disparity.shape)}")
    b, _, h, w = image.shape
    if (disparity.shape[0], disparity.shape[2], disparity.shape[3]) != (b, h, w):
        raise ValueError(
            f"disparity must have the same B, H, W as image {tuple(image.shape)}, got {tuple(disparity.shape)}"
        )
    if not image.is_floating_point():
        raise TypeError(f"image must be a floating tensor, got {image.dtype}")
    if not disparity.is_floating_point():
        raise TypeError(f"disparity must be a floating tensor, got {disparity.dtype}")
    if image.device != disparity.device:
        raise ValueError(f"image and disparity must be on the same device, got {image.device} and {disparity.device}")
    if isinstance(baseline, torch.Tensor) or not isinstance(baseline, (int, float)):
        raise TypeError(f"baseline must be a Python float, got {type(baseline).__name__}")
    if baseline != baseline or baseline in (float("inf"), float("-inf")):
        raise ValueError(f"baseline must be finite, got {baseline}")
    if isinstance(fill_iters, bool) or not isinstance(fill_iters, int):
        raise TypeError(f"fill_iters must be an int, got {type(fill_iters).__name__}")
    if fill_iters < 0:
        raise ValueError(f"fill_iters must be >= 0, got {fill_iters}")


def _orderable_float32(d32: torch.Tensor) -> torch.Tensor:
    """Map float32 values to int64 keys whose order is the float order (-0 mapped to +0)."""
    d32 = d32 + 0.0  # -0 -> +0
    i = d32.view(torch.int32).to(torch.int64)
    # negative floats: flip the magnitude bits so that larger magnitude sorts lower
    return torch.where(i < 0, i ^ 0x7FFFFFFF, i)


def target_columns(disparity: torch.Tensor, baseline: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Target column of every source pixel and whether it lands in bounds.

    Args:
        disparity: [B, 1, H, W] floating, source-aligned.
        baseline: signed baseline in units of the disparity's baseline.

    Returns:
        ``(t, inside)``: int64 [B, 1, H, W] target columns (clamped to [0, W) where ``inside`` is False) and
        bool [B, 1, H, W].
    """
    w = disparity.shape[-1]
    d32 = disparity.to(torch.float32)
    x = torch.arange(w, device=disparity.device, dtype=torch.float32)
    b32 = torch.tensor(baseline, dtype=torch.float32, device=disparity.device)
    v = (x - b32 * d32) + 0.5  # rounding of every step as in float32 C code, no fused multiply-add
    v = torch.floor(v)
    inside = torch.isfinite(d32) & (v >= 0) & (v < w)
    t = torch.where(inside, v, torch.zeros_like(v)).to(torch.int64)
    return t, inside


def fill_levels(hole: torch.Tensor, fill_iters: int) -> torch.Tensor:
    """Pass at which each target pixel gets filled.

    0 for pixels a source landed on, k in [1, fill_iters] for pixels filled in pass k, and
    ``fill_iters + 1`` for pixels still unfilled after the passes. Equal to the chessboard (L-infinity)
    distance to the nearest landed pixel, capped at ``fill_iters + 1``.

    Args:
        hole: bool [B, 1, H, W].
    """
    level = torch.where(hole, fill_iters + 1, 0).to(torch.int32)
    filled = ~hole
    for k in range(1, fill_iters + 1):
        grown = F.max_pool2d(filled.to(torch.float32), 3, stride=1, padding=1) > 0
        new = grown & ~filled
        level = torch.where(new, torch.full_like(level, k), level)
        filled = grown
    return level


def _neighbour_sum(v: torch.Tensor) -> torch.Tensor:
    """Sum over the 8 neighbours (inside the image) of every pixel, per channel. v: [B, C, H, W]."""
    c = v.shape[1]
    k = torch.ones(c, 1, 3, 3, dtype=v.dtype, device=v.device)
    k[:, :, 1, 1] = 0
    return F.conv2d(v, k, padding=1, groups=c)


def _fill(values: torch.Tensor, hole: torch.Tensor, source: torch.Tensor, fill_iters: int) -> torch.Tensor:
    """Hole filling of one tensor [B, C, H, W]; mean in float32 (float64 for float64), stored per pass."""
    if fill_iters == 0:
        return values
    acc = torch.float64 if values.dtype == torch.float64 else torch.float32
    filled = ~hole
    out = values
    for _ in range(fill_iters):
        f = filled.to(acc)
        count = _neighbour_sum(f)
        new = (count > 0) & ~filled
        s = _neighbour_sum(out.to(acc) * f)
        mean = (s / count.clamp_min(1)).to(values.dtype)
        out = torch.where(new, mean, out)
        filled = filled | new
    return torch.where(filled, out, source)


def render(image: torch.Tensor, disparity: torch.Tensor, baseline: float = 1.0, fill_iters: int = 4):
    """Forward-splat ``image`` by ``baseline * disparity`` with a max-disparity z-buffer and hole filling.

    Args:
        image: [B, C, H, W] floating, source view.
        disparity: [B, 1, H, W] floating, source-aligned disparity in pixels.
        baseline: +1.0 renders the view of a camera one baseline to the right, -1.0 one to the left.
        fill_iters: number of hole-filling passes (>= 0).

    Returns:
        ``(rendered [B, C, H, W] image dtype, rendered_disparity [B, 1, H, W] disparity dtype,
        hole [B, 1, H, W] bool target-aligned, valid [B, 1, H, W] bool source-aligned)``.
    """
    check_render_args(image, disparity, baseline, fill_iters)
    b, c, h, w = image.shape
    dev = image.device
    if disparity.numel() == 0:
        return (
            torch.zeros_like(image, memory_format=torch.contiguous_format),
            torch.zeros_like(disparity, memory_format=torch.contiguous_format),
            torch.zeros((b, 1, h, w), dtype=torch.bool, device=dev),
            torch.zeros((b, 1, h, w), dtype=torch.bool, device=dev),
        )
    t, inside = target_columns(disparity, baseline)
    x = torch.arange(w, device=dev, dtype=torch.int64).view(1, 1, 1, w).expand(b, 1, h, w)
    key = (_orderable_float32(disparity.to(torch.float32)) << 32) | (_LOW32 - x)
    empty = torch.iinfo(torch.int64).min
    key = torch.where(inside, key, torch.full_like(key, empty))
    zbuf = torch.full((b, 1, h, w), empty, dtype=torch.int64, device=dev)
    zbuf = zbuf.scatter_reduce(3, t, key, reduce="amax", include_self=True)
    hole = zbuf == empty
    winner = torch.where(hole, torch.zeros_like(zbuf), _LOW32 - (zbuf & _LOW32))
    valid = inside & (torch.gather(zbuf, 3, t) == key)

    rendered = torch.gather(image, 3, winner.expand(b, c, h, w))
    rendered = torch.where(hole, torch.zeros((), dtype=image.dtype, device=dev), rendered)
    rdisp = torch.gather(disparity, 3, winner)
    rdisp = torch.where(hole, torch.zeros((), dtype=disparity.dtype, device=dev), rdisp)

    if c > 0:
        rendered = _fill(rendered, hole, image, fill_iters)
    rdisp = _fill(rdisp, hole, disparity, fill_iters)
    return rendered.contiguous(), rdisp.contiguous(), hole, valid


def check_soft_argmin_upsample_args(cost, depth, height, width) -> None:
    """The argument checks of :func:`soft_argmin_upsample` (the compiled op makes the same)."""
    if not isinstance(cost, torch.Tensor):
        raise TypeError(f"cost must be a torch.Tensor, got {type(cost).__name__}")
    if cost.dim() != 4:
        raise ValueError(f"cost must have shape [B, d, h, w], got {tuple(cost.shape)}")
    if not cost.is_floating_point():
        raise TypeError(f"cost must be a floating tensor, got {cost.dtype}")
    for name, v in (("depth", depth), ("height", height), ("width", width)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} must be an int >= 1, got {v!r}")
    if cost.shape[0] and min(cost.shape[1:]) < 1:
        raise ValueError(f"cost must have at least one plane, row and column, got {tuple(cost.shape)}")


def soft_argmin_upsample(cost: torch.Tensor, depth: int, height: int, width: int) -> torch.Tensor:
    """Soft-argmin of a cost volume upsampled trilinearly: the reference of ``pseudostereo.soft_argmin_upsample``.

    ``cost`` [B, d, h, w] (logits over d disparity planes at low resolution) is upsampled to
    [B, depth, height, width] with ``F.interpolate(mode="trilinear", align_corners=False)`` in float32 (float64
    for float64 cost); the result is ``sum_i i * softmax_i`` over the ``depth`` planes, [B, 1, height, width],
    float32 (float64 for float64 cost). This stores the full-resolution volume; the compiled op does not.
    """
    check_soft_argmin_upsample_args(cost, depth, height, width)
    acc = torch.float64 if cost.dtype == torch.float64 else torch.float32
    b = cost.shape[0]
    if b == 0:
        return cost.new_empty((0, 1, height, width), dtype=acc)
    up = F.interpolate(cost.to(acc)[:, None], size=(depth, height, width), mode="trilinear", align_corners=False)
    prob = torch.softmax(up[:, 0], dim=1)
    idx = torch.arange(depth, device=cost.device, dtype=acc).view(1, depth, 1, 1)
    return (prob * idx).sum(dim=1, keepdim=True)
