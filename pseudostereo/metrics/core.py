"""Per-pixel disparity error metrics: EPE, n-px error, KITTI D1, over a mask.

Every function here takes a prediction, a ground truth and a mask of the same view (the left view for the
usual ``disp``), as torch tensors or numpy arrays of shape ``[H, W]``, ``[1, H, W]`` or ``[B, 1, H, W]``
(disparities in pixels at the resolution of the arrays). Batches are pooled pixel-wise: a ``[B, 1, H, W]``
input gives the value over all ``B * H * W`` masked pixels, not a mean of per-image values. Protocols that
aggregate differently (KITTI 2012 per image) live in :mod:`pseudostereo.metrics.protocols`.

Rates are returned as fractions in ``[0, 1]`` (the protocols report percentages). An empty mask gives NaN:
there is no error to report, and 0 would claim a perfect score.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

__all__ = [
    "ErrorCounts",
    "to_numpy_map",
    "abs_error",
    "error_counts",
    "epe",
    "bad_pixel_rate",
    "d1",
    "d1_outliers",
    "D1_ABS_THRESH",
    "D1_REL_THRESH",
]

# KITTI 2015 devkit (evaluate_scene_flow.cpp): an outlier has |e| > 3 px AND |e| / |d_gt| > 5 %.
D1_ABS_THRESH = 3.0
D1_REL_THRESH = 0.05


def to_numpy_map(x, name: str, dtype=np.float64) -> np.ndarray:
    """Convert a torch tensor / numpy array / nested list of shape [H, W], [1, H, W] or [B, 1, H, W] to a
    numpy array of shape [B, H, W] (``dtype``). Raises ``ValueError`` naming ``name`` for other shapes."""
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu()
        x = x.numpy() if x.dtype != torch.bfloat16 else x.float().numpy()
    a = np.asarray(x)
    if a.ndim == 2:
        a = a[None]
    elif a.ndim == 3:
        if a.shape[0] != 1:
            raise ValueError(f"{name} must have shape [H, W], [1, H, W] or [B, 1, H, W], got {tuple(a.shape)}")
    elif a.ndim == 4:
        if a.shape[1] != 1:
            raise ValueError(f"{name} must have shape [H, W], [1, H, W] or [B, 1, H, W], got {tuple(a.shape)}")
        a = a[:, 0]
    else:
        raise ValueError(f"{name} must have shape [H, W], [1, H, W] or [B, 1, H, W], got {tuple(a.shape)}")
    if dtype is bool:
        if a.dtype != np.bool_:
            raise ValueError(f"{name} must be a bool mask, got dtype {a.dtype}")
        return a
    return a.astype(dtype, copy=False)


def _prepare(pred, gt, mask):
    p = to_numpy_map(pred, "pred")
    g = to_numpy_map(gt, "gt")
    if p.shape != g.shape:
        raise ValueError(f"pred and gt must have the same shape, got {p.shape} and {g.shape} (as [B, H, W])")
    if mask is None:
        m = np.isfinite(g)
    else:
        m = to_numpy_map(mask, "mask", dtype=bool)
        if m.shape != g.shape:
            raise ValueError(f"mask must have the shape of gt, got {m.shape} and {g.shape} (as [B, H, W])")
        if not np.isfinite(g[m]).all():
            raise ValueError("gt is not finite at some pixels of mask (NaN/inf GT must be masked out)")
    if not np.isfinite(p[m]).all():
        raise ValueError("pred is not finite at some masked pixels")
    return p, g, m


def abs_error(pred, gt) -> np.ndarray:
    """|pred - gt| in pixels as float64 [B, H, W] (no masking)."""
    p = to_numpy_map(pred, "pred")
    g = to_numpy_map(gt, "gt")
    if p.shape != g.shape:
        raise ValueError(f"pred and gt must have the same shape, got {p.shape} and {g.shape} (as [B, H, W])")
    return np.abs(p - g)


def d1_outliers(err: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """KITTI 2015 D1 outliers: ``err > 3 px and err / |gt| > 5 %`` (elementwise, bool). ``err = |pred - gt|``.

    Evaluated in float32 with the division, as the devkit (``fabs(d_gt - d_est) / fabs(d_gt) > 0.05f`` on
    floats), so that a pixel exactly on the 5 % boundary is decided as the benchmark decides it.
    """
    e = np.asarray(err, dtype=np.float32)
    g = np.abs(np.asarray(gt, dtype=np.float32))
    with np.errstate(divide="ignore", invalid="ignore"):
        return (e > np.float32(D1_ABS_THRESH)) & (e / g > np.float32(D1_REL_THRESH))


class ErrorCounts(NamedTuple):
    """Sums over the masked pixels, for aggregation over a dataset (add them, divide once)."""

    n: int  # masked pixels
    abs_err_sum: float  # sum of |e| in pixels
    d1: int  # KITTI D1 outliers
    bad: dict  # threshold (float, px) -> number of pixels with |e| > threshold


def error_counts(pred, gt, mask, thresholds=(1.0, 2.0, 3.0)) -> ErrorCounts:
    """Pixel count, sum of |e|, D1 outlier count and ``|e| > t`` counts over ``mask`` (see module doc)."""
    p, g, m = _prepare(pred, gt, mask)
    e = np.abs(p[m] - g[m])
    gm = g[m]
    return ErrorCounts(
        n=int(e.size),
        abs_err_sum=float(e.sum()),
        d1=int(d1_outliers(e, gm).sum()),
        bad={float(t): int((e > float(t)).sum()) for t in thresholds},
    )


def epe(pred, gt, mask) -> float:
    """End-point error: mean |pred - gt| in pixels over the pixels of ``mask`` (pooled over a batch).

    Args:
        pred, gt: disparity maps [H, W], [1, H, W] or [B, 1, H, W] (torch or numpy), same view, pixels.
        mask: bool map of the same shape, True = evaluate; ``None`` = every pixel where ``gt`` is finite.
    Returns:
        float; NaN when the mask is empty.
    """
    p, g, m = _prepare(pred, gt, mask)
    if not m.any():
        return float("nan")
    return float(np.abs(p[m] - g[m]).mean())


def bad_pixel_rate(pred, gt, mask, threshold: float) -> float:
    """Fraction of masked pixels with |pred - gt| > ``threshold`` px (absolute only; the "n-px error",
    KITTI 2012 "Out", Middlebury "bad-n"). Shapes and mask as :func:`epe`; NaN for an empty mask."""
    if not (isinstance(threshold, (int, float)) and threshold >= 0):
        raise ValueError(f"threshold must be a non-negative number of pixels, got {threshold!r}")
    p, g, m = _prepare(pred, gt, mask)
    if not m.any():
        return float("nan")
    return float((np.abs(p[m] - g[m]) > threshold).mean())


def d1(pred, gt, mask) -> float:
    """KITTI 2015 D1: fraction of masked pixels with |e| > 3 px AND |e| > 5 % of |gt|.

    Not the 3-px error: at d_gt = 80 px an error of 3.5 px is a 3-px outlier but not a D1 outlier (the
    relative bound is 4 px there). Shapes and mask as :func:`epe`; NaN for an empty mask. The devkit also
    completes missing estimates before scoring; that belongs to :mod:`pseudostereo.metrics.protocols`.
    """
    p, g, m = _prepare(pred, gt, mask)
    if not m.any():
        return float("nan")
    e = np.abs(p[m] - g[m])
    return float(d1_outliers(e, g[m]).mean())
