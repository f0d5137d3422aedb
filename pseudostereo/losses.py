"""Self-supervised stereo losses: bilinear warp, SSIM + L1 photometric error, edge-aware smoothness.

Everything here is a pure function of tensors (no state, no config objects). Conventions
(docs/conventions.md): images [B, C, H, W] float in [0, 1]; disparities [B, 1, H, W] in pixels, positive;
masks bool [B, 1, H, W] with True = keep.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = [
    "warp",
    "ssim",
    "photometric_error",
    "masked_mean",
    "smoothness_loss",
    "smoothness_weight",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "imagenet_normalize",
]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def _check_image_disp(image: torch.Tensor, disparity: torch.Tensor, name: str = "image") -> None:
    if image.dim() != 4:
        raise ValueError(f"{name} must have shape [B, C, H, W], got {tuple(image.shape)}")
    if disparity.dim() != 4 or disparity.shape[1] != 1:
        raise ValueError(f"disparity must have shape [B, 1, H, W], got {tuple(disparity.shape)}")
    if (image.shape[0], image.shape[2], image.shape[3]) != (
        disparity.shape[0],
        disparity.shape[2],
        disparity.shape[3],
    ):
        raise ValueError(
            f"disparity {tuple(disparity.shape)} must have the same B, H, W as {name} {tuple(image.shape)}"
        )


def warp(image: torch.Tensor, disparity: torch.Tensor, sign: float | torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Backward-warp ``image`` horizontally: ``out[b, :, y, x] = image[b, :, y, x + sign * disparity[b, 0, y, x]]``.

    Linear interpolation between the two neighbouring columns (bilinear sampling on a horizontal line; rows are
    never mixed). To reconstruct the left view from the right image with ``D^L``: ``sign = -1`` (sample at
    ``x - D^L``). To reconstruct the right view from the left image with ``D^R``: ``sign = +1``.

    Out-of-image samples: a sample coordinate outside ``[0, W - 1]`` takes the border column's value (so the
    output stays finite and bounded) and is reported as ``False`` in ``inside``; callers decide whether such
    pixels count (the framework excludes them from the loss by default: they have no feedback at all).

    Args:
        image: [B, C, H, W] floating, the view to sample from (the "other" view).
        disparity: [B, 1, H, W] floating, pixels, aligned with the output (reference) view.
        sign: +1 or -1 (Python number, or a [B] tensor of per-sample signs).

    Returns:
        ``(warped, inside)``: warped [B, C, H, W] (image dtype promoted with disparity dtype), aligned with the
        reference view; inside bool [B, 1, H, W], True where the sample coordinate lay in ``[0, W - 1]``.
        Differentiable with respect to ``disparity`` (and ``image``).
    """
    _check_image_disp(image, disparity)
    b, c, h, w = image.shape
    if isinstance(sign, torch.Tensor):
        if sign.shape != (b,):
            raise ValueError(f"sign must be a number or a [B] tensor with B={b}, got shape {tuple(sign.shape)}")
        s = sign.to(device=disparity.device, dtype=disparity.dtype).view(b, 1, 1, 1)
    else:
        s = float(sign)
    dtype = torch.promote_types(image.dtype, disparity.dtype)
    x = torch.arange(w, device=image.device, dtype=dtype).view(1, 1, 1, w)
    xs = x + s * disparity.to(dtype)  # sample coordinate, [B, 1, H, W]
    inside = (xs >= 0) & (xs <= w - 1) & torch.isfinite(xs)
    xs = torch.nan_to_num(xs, nan=0.0).clamp(0, max(w - 1, 0))
    x0 = torch.floor(xs).clamp(max=max(w - 2, 0))
    frac = xs - x0  # in [0, 1]; equals 1 exactly at the right border
    i0 = x0.to(torch.int64)
    i1 = (i0 + 1).clamp(max=w - 1)
    img = image.to(dtype)
    v0 = torch.gather(img, 3, i0.expand(b, c, h, w))
    v1 = torch.gather(img, 3, i1.expand(b, c, h, w))
    return v0 + frac * (v1 - v0), inside


def ssim(a: torch.Tensor, b: torch.Tensor, c1: float = 0.01**2, c2: float = 0.03**2) -> torch.Tensor:
    """Structural similarity over 3x3 windows (reflection padded), per pixel and channel.

    Means, variances and covariance are plain 3x3 averages (as in monodepth2); constants ``c1 = 0.01^2`` and
    ``c2 = 0.03^2`` assume images in [0, 1].

    Args:
        a, b: [B, C, H, W] floating, same shape (H, W >= 2 for the reflection pad).

    Returns:
        SSIM [B, C, H, W] in about [-1, 1], 1 for identical windows.
    """
    if a.shape != b.shape or a.dim() != 4:
        raise ValueError(f"ssim needs two [B, C, H, W] tensors of the same shape, got {tuple(a.shape)}, {tuple(b.shape)}")
    pa = F.pad(a, (1, 1, 1, 1), mode="reflect")
    pb = F.pad(b, (1, 1, 1, 1), mode="reflect")
    mu_a = F.avg_pool2d(pa, 3, 1)
    mu_b = F.avg_pool2d(pb, 3, 1)
    var_a = F.avg_pool2d(pa * pa, 3, 1) - mu_a * mu_a
    var_b = F.avg_pool2d(pb * pb, 3, 1) - mu_b * mu_b
    cov = F.avg_pool2d(pa * pb, 3, 1) - mu_a * mu_b
    num = (2 * mu_a * mu_b + c1) * (2 * cov + c2)
    den = (mu_a * mu_a + mu_b * mu_b + c1) * (var_a + var_b + c2)
    return num / den


def photometric_error(a: torch.Tensor, b: torch.Tensor, alpha: float = 0.85) -> torch.Tensor:
    """Per-pixel photometric error ``pe = alpha/2 * (1 - SSIM) + (1 - alpha) * |a - b|``, averaged over channels.

    ``(1 - SSIM) / 2`` is clamped to [0, 1] (as in monodepth2), so ``pe`` lies in [0, 1] for images in [0, 1].

    Args:
        a, b: [B, C, H, W] floating, both aligned with the same (reference) view.
        alpha: SSIM weight in [0, 1] (paper: 0.85).

    Returns:
        [B, 1, H, W], same dtype as the inputs.
    """
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must be in [0, 1], got {alpha}")
    dssim = ((1 - ssim(a, b)) / 2).clamp(0, 1)
    l1 = (a - b).abs()
    return (alpha * dssim + (1 - alpha) * l1).mean(1, keepdim=True)


def masked_mean(error: torch.Tensor, keep: torch.Tensor | None = None, denominator: str = "kept") -> torch.Tensor:
    """Mean of ``error`` over the pixels where ``keep`` is True, pooled over the batch (pixel-weighted).

    Args:
        error: [B, 1, H, W] floating.
        keep: bool [B, 1, H, W] or None (all pixels).
        denominator: ``"kept"`` divides by the number of kept pixels (a true mean; at least 1), ``"all"``
            divides by all pixels (masked pixels count as zeros, the authors' code).

    Returns:
        scalar tensor.
    """
    if keep is None:
        return error.mean()
    if keep.shape != error.shape:
        raise ValueError(f"keep {tuple(keep.shape)} must have the shape of error {tuple(error.shape)}")
    total = (error * keep.to(error.dtype)).sum()
    if denominator == "kept":
        return total / keep.sum().clamp_min(1).to(error.dtype)
    if denominator == "all":
        return total / error.numel()
    raise ValueError(f"denominator must be 'kept' or 'all', got {denominator!r}")


def smoothness_loss(disparity: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Edge-aware first-order smoothness of the mean-normalised disparity (monodepth2's form).

    ``D* = D / (mean_{H,W}(D) + 1e-7)`` per sample; ``L_s = mean|d_x D*| e^{-mean_c |d_x I|} +
    mean|d_y D*| e^{-mean_c |d_y I|}``.

    Args:
        disparity: [B, 1, H, W] floating, pixels, aligned with ``image``.
        image: [B, C, H, W] floating in [0, 1], the view ``disparity`` is aligned with (edge weights).

    Returns:
        scalar tensor.
    """
    _check_image_disp(image, disparity)
    d = disparity / (disparity.mean((2, 3), keepdim=True) + 1e-7)
    dx = (d[..., :, 1:] - d[..., :, :-1]).abs()
    dy = (d[..., 1:, :] - d[..., :-1, :]).abs()
    ix = (image[..., :, 1:] - image[..., :, :-1]).abs().mean(1, keepdim=True)
    iy = (image[..., 1:, :] - image[..., :-1, :]).abs().mean(1, keepdim=True)
    terms = []
    if dx.numel():
        terms.append((dx * torch.exp(-ix)).mean())
    if dy.numel():
        terms.append((dy * torch.exp(-iy)).mean())
    return sum(terms) if terms else disparity.sum() * 0


def smoothness_weight(step: int, start: float = 0.001, end: float = 0.5, ramp_steps: int = 10_000, shape: str = "quadratic") -> float:
    """Smoothness coefficient lambda at training ``step`` (0-based).

    * ``quadratic`` (the authors' code): ``clip(end * (step / ramp_steps)^2, start, end)``.
    * ``linear``: ``start + (end - start) * min(step / ramp_steps, 1)``.
    * ``constant``: ``end``.
    """
    if ramp_steps <= 0 or shape == "constant":
        return float(end)
    r = min(max(step, 0) / ramp_steps, 1.0)
    if shape == "quadratic":
        return float(min(max(end * r * r, start), end))
    if shape == "linear":
        return float(start + (end - start) * r)
    raise ValueError(f"smoothness ramp shape must be 'quadratic', 'linear' or 'constant', got {shape!r}")


def imagenet_normalize(image: torch.Tensor) -> torch.Tensor:
    """(image - ImageNet mean) / ImageNet std per channel; image [B, 3, H, W] in [0, 1]."""
    mean = image.new_tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = image.new_tensor(IMAGENET_STD).view(1, 3, 1, 1)
    return (image - mean) / std
