"""Occlusion-flank metric: errors on the background beside depth edges, left side versus right side.

In the left view, the background just left of a foreground edge is hidden from the right camera: a method
trained or matching with (I^L, I^R) cannot see it. The background just right of a foreground edge is seen
by both cameras. Both are "background next to a depth edge", so a method that has solved occlusion should
be as accurate on the first as on the second. Definition (on a dense GT map, per row; see docs/metrics.md):

* A *jump* sits between neighbouring valid GT pixels ``x`` and ``x + 1`` with ``|gt[x+1] - gt[x]| > 2`` px.
* A *rise* (``gt[x+1] - gt[x] > 2``: background at ``x``, foreground at ``x + 1``) makes a **left band**: the
  ``w = min(floor(gt[x+1] - gt[x] + 0.5), 64)`` pixels ``x - w + 1 .. x`` (the background side).
* A *fall* (``gt[x] - gt[x+1] > 2``: foreground at ``x``, background at ``x + 1``) makes a **right band**:
  the ``w`` pixels ``x + 1 .. x + w`` with ``w`` from ``gt[x] - gt[x+1]`` the same way.
* A band stops at the image border and at the next jump (it never crosses another edge); it keeps only
  GT-valid pixels. A pixel may lie in a left and a right band at once (a narrow gap between two objects).

``flank_errors`` reports EPE and D1 over the left bands and over the right bands and their ratios
left/right: about 1 for a method without an occlusion problem, well above 1 for a standard one.
"""
from __future__ import annotations

import numpy as np

from .core import _prepare, d1_outliers, to_numpy_map

__all__ = ["flank_bands", "flank_errors", "flank_sums", "flank_summary", "JUMP_THRESH", "MAX_BAND"]

JUMP_THRESH = 2.0  # px, a discontinuity is a jump larger than this between neighbouring GT pixels
MAX_BAND = 64  # px, band width cap


def _bands_2d(g: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bands of one map g [H, W] (float64) with validity v [H, W] (bool)."""
    h, w = g.shape
    left = np.zeros((h, w), bool)
    right = np.zeros((h, w), bool)
    if w < 2:
        return left, right
    both = v[:, :-1] & v[:, 1:]
    jump = np.where(both, g[:, 1:] - g[:, :-1], 0.0)  # [H, W-1], pair (x, x+1) at index x
    rise = jump > JUMP_THRESH
    fall = jump < -JUMP_THRESH
    edge = rise | fall
    width = np.minimum(np.floor(np.abs(jump) + 0.5), MAX_BAND)  # float, valid where edge
    cols = np.arange(w)
    rows = np.arange(h)[:, None]

    # Left bands: for pixel x, the first jump at pair index e >= x (x on its left side, no jump between).
    e_idx = np.where(edge, np.arange(w - 1), w)  # w = none
    e_idx = np.concatenate([e_idx, np.full((h, 1), w)], axis=1)  # pixel W-1 has no pair to its right
    nxt = np.minimum.accumulate(e_idx[:, ::-1], axis=1)[:, ::-1]  # [H, W]
    has = nxt < w
    nc = np.clip(nxt, 0, w - 2)
    left = has & rise[rows, nc] & ((nxt - cols) < width[rows, nc])

    # Right bands: for pixel x, the last jump at pair index e <= x - 1 (x on its right side).
    p_idx = np.where(edge, np.arange(w - 1), -1)
    p_idx = np.concatenate([np.full((h, 1), -1), p_idx], axis=1)  # pixel 0 has no pair to its left
    prv = np.maximum.accumulate(p_idx, axis=1)  # pair index e with e + 1 <= x
    has = prv >= 0
    pc = np.clip(prv, 0, w - 2)
    right = has & fall[rows, pc] & ((cols - (prv + 1)) < width[rows, pc])
    return left & v, right & v


def _valid_of(g: np.ndarray, valid) -> np.ndarray:
    if valid is None:
        return np.isfinite(g)
    v = to_numpy_map(valid, "valid", dtype=bool)
    if v.shape != g.shape:
        raise ValueError(f"valid must have the shape of gt, got {v.shape} and {g.shape} (as [B, H, W])")
    return v & np.isfinite(g)


def flank_bands(gt, valid=None) -> tuple[np.ndarray, np.ndarray]:
    """Left and right occlusion-flank bands of a dense GT disparity map (definition in the module doc).

    Args:
        gt: left-view GT disparity [H, W], [1, H, W] or [B, 1, H, W] (torch or numpy), pixels.
        valid: bool mask of the same shape, True = GT exists; ``None``: every finite GT pixel.
    Returns:
        (left_band, right_band): numpy bool arrays of ``gt``'s input shape, aligned with the left view.
    """
    shape = tuple(np.shape(gt.detach().cpu() if hasattr(gt, "detach") else gt))
    g = to_numpy_map(gt, "gt")
    v = _valid_of(g, valid)
    g = np.where(v, g, 0.0)
    lb = np.zeros(g.shape, bool)
    rb = np.zeros(g.shape, bool)
    for b in range(g.shape[0]):
        lb[b], rb[b] = _bands_2d(g[b], v[b])
    return lb.reshape(shape), rb.reshape(shape)


def flank_sums(pred, gt, valid=None) -> dict:
    """Sums for dataset-level aggregation: ``n_left, n_right`` (pixels), ``abs_left, abs_right`` (sum of
    |e|, px), ``d1_left, d1_right`` (D1 outlier counts). Combine with :func:`flank_summary`."""
    p = to_numpy_map(pred, "pred")
    g = to_numpy_map(gt, "gt")
    if p.shape != g.shape:
        raise ValueError(f"pred and gt must have the same shape, got {p.shape} and {g.shape} (as [B, H, W])")
    v = _valid_of(g, valid)
    lb, rb = flank_bands(g, v)
    out = {}
    for side, band in (("left", lb), ("right", rb)):
        p_, g_, m = _prepare(p, np.where(v, g, 0.0), band)
        e = np.abs(p_[m] - g_[m])
        out[f"n_{side}"] = int(e.size)
        out[f"abs_{side}"] = float(e.sum())
        out[f"d1_{side}"] = int(d1_outliers(e, g_[m]).sum())
    return out


def _ratio(a: float, b: float) -> float:
    if not (np.isfinite(a) and np.isfinite(b)) or b == 0:
        return float("nan")
    return float(a / b)


def flank_summary(sums: dict) -> dict:
    """Turn (summed) :func:`flank_sums` into the metrics of :func:`flank_errors`."""
    nl, nr = sums["n_left"], sums["n_right"]
    epe_l = sums["abs_left"] / nl if nl else float("nan")
    epe_r = sums["abs_right"] / nr if nr else float("nan")
    d1_l = sums["d1_left"] / nl if nl else float("nan")
    d1_r = sums["d1_right"] / nr if nr else float("nan")
    return {
        "epe_left": float(epe_l),
        "epe_right": float(epe_r),
        "d1_left": float(d1_l),
        "d1_right": float(d1_r),
        "ratio_epe": _ratio(epe_l, epe_r),
        "ratio_d1": _ratio(d1_l, d1_r),
        "n_left": int(nl),
        "n_right": int(nr),
    }


def flank_errors(pred, gt, valid=None) -> dict:
    """EPE and D1 over the left and the right occlusion-flank bands of a dense GT map, and their ratios.

    Args:
        pred: left-view predicted disparity, same shape as ``gt`` ([H, W], [1, H, W] or [B, 1, H, W]), px.
        gt: left-view dense GT disparity, px. valid: bool GT mask or ``None`` (finite GT).
    Returns:
        dict with ``epe_left, epe_right`` (px), ``d1_left, d1_right`` (fractions), ``ratio_epe``,
        ``ratio_d1`` (left / right; NaN when undefined, e.g. zero right error), ``n_left, n_right`` (pixels).
        Batches are pooled pixel-wise.
    """
    return flank_summary(flank_sums(pred, gt, valid))
