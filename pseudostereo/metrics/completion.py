"""The KITTI devkit's completion of missing estimates ("interpolateBackground" in the devkits' io_disp.h).

Both KITTI devkits (stereo 2012, scene flow 2015) fill every invalid estimate before scoring, so a sparse
submission is scored on all GT pixels (and its density is reported beside). The rule, per image:

1. Rows. In each row, a run of invalid estimates with a valid neighbour on both sides takes the smaller of
   the two neighbouring values (the background is the farther surface, so the smaller disparity). A leading
   run takes the first valid value of the row, a trailing run the last valid value.
2. Columns. Rows that were entirely invalid are then filled per column from above and below: the rows above
   the first non-empty row take that row's values, the rows below the last non-empty row take that row's
   values. An empty row *between* non-empty rows is not filled by the devkit: it keeps the devkit's invalid
   marker ``-1`` and is scored with that value (so every GT pixel there has |e| = d_gt + 1). We do the same,
   so that our numbers are the devkit's.
3. An image with no valid estimate stays all ``-1``.
"""
from __future__ import annotations

import numpy as np

__all__ = ["kitti_complete", "INVALID"]

INVALID = -1.0  # the devkit's marker for "no estimate" (DisparityImage::setInvalid)


def kitti_complete(disp, valid=None) -> np.ndarray:
    """Complete a disparity estimate by the KITTI devkit rule (module doc).

    Args:
        disp: estimate [H, W] (numpy or torch; left view, pixels).
        valid: bool [H, W], True where ``disp`` holds an estimate. ``None``: finite and ``>= 0`` (the devkit's
            own test is ``d >= 0``; a KITTI PNG value 0 decodes to the devkit's -1).
    Returns:
        float64 [H, W]: the completed map; ``-1`` (``INVALID``) where the devkit leaves a pixel unfilled.
    """
    from .core import to_numpy_map

    d = to_numpy_map(disp, "disp")
    if d.shape[0] != 1:
        raise ValueError(f"disp must be one map [H, W] or [1, H, W], got {d.shape[0]} maps")
    d = d[0]
    if valid is None:
        v = np.isfinite(d) & (d >= 0)
    else:
        v = to_numpy_map(valid, "valid", dtype=bool)[0]
        if v.shape != d.shape:
            raise ValueError(f"valid must have the shape of disp, got {v.shape} and {d.shape}")
        if not np.isfinite(d[v]).all():
            raise ValueError("disp is not finite where valid is True")
    h, w = d.shape
    out = np.where(v, d, INVALID).astype(np.float64)
    if h == 0 or w == 0:
        return out

    # 1. rows: index of the previous and the next valid pixel of every pixel in its row.
    idx = np.broadcast_to(np.arange(w), (h, w))
    prev = np.maximum.accumulate(np.where(v, idx, -1), axis=1)
    nxt = np.minimum.accumulate(np.where(v, idx, w)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(h)[:, None]
    has_prev = prev >= 0
    has_next = nxt < w
    d_prev = out[rows, np.clip(prev, 0, w - 1)]
    d_next = out[rows, np.clip(nxt, 0, w - 1)]
    fill = np.where(has_prev & has_next, np.minimum(d_prev, d_next), np.where(has_prev, d_prev, d_next))
    row_done = v | has_prev | has_next  # every pixel of a row with at least one estimate
    out = np.where(v, out, np.where(row_done, fill, INVALID))

    # 2. columns: only entirely empty rows remain; extrapolate above the first and below the last full row.
    full = row_done[:, 0] if w else np.zeros(h, bool)
    if full.any() and not full.all():
        first = int(np.argmax(full))
        last = h - 1 - int(np.argmax(full[::-1]))
        out[:first] = out[first]
        out[last + 1 :] = out[last]
    return out
