"""How the render-based occlusion estimate differs from exact occlusion ground truth.

The framework estimates which left pixels are visible in the right view by rendering the left view with its
disparity (``render(left, disp, +1).valid``: the pixel lands in bounds and wins the max-disparity
z-buffer). Synthetic scenes give the exact answer (``noc``: the surface point is inside the right view and
no surface is in front of it along the right camera's ray). They differ in two known ways:

* missed occlusions: an occluder that the left view does not see (it lies beyond the left image's border)
  cannot win a z-buffer, so the pixels it hides stay "valid";
* false occlusions: on a surface compressed in the target view (disparity growing to the right,
  ``dd/dx > 0``), two neighbouring pixels round to the same target column and one of them loses although
  both are visible ("collisions"); at occlusion boundaries, rounding to whole columns moves the edge.

:func:`occlusion_disagreement` measures these per scene; tests and benchmarks/bench_data.py report them.
"""
from __future__ import annotations

import torch

from ..ops import render

__all__ = ["occlusion_disagreement"]


def _iou(a: torch.Tensor, b: torch.Tensor) -> float:
    union = (a | b).sum().item()
    return 1.0 if union == 0 else (a & b).sum().item() / union


def occlusion_disagreement(sample: dict) -> dict[str, float]:
    """Compare ``render(left, disp, 1.0).valid`` with the exact ``noc`` of a synthetic sample (left view).

    Args:
        sample: a sample dict with ``left`` [3, H, W], ``disp``, ``noc``, ``obj_map`` [1, H, W] and
            ``disp_right``, ``obj_map_right`` [1, H, W] (all synthetic samples have them).

    Returns:
        Fractions of the image's pixels (``occ_exact``, ``occ_render``, ``missed_outside``, ``missed_other``,
        ``false_collision``, ``false_boundary``) and IoUs (``iou_occluded``: of the two occluded sets;
        ``iou_visible``: of ``noc`` and ``valid``).

        * ``missed_outside``: exact-occluded, render-valid, and the occluder (the right view's surface at
          the nearest column to ``x - d``) lies outside the left image (its left column ``< -0.5`` or
          ``>= W - 0.5``).
        * ``missed_other``: the other misses (edge rounding, or an occluder hidden in the left view).
        * ``false_collision``: render-occluded, exact-visible, and the pixel lost its target column to a
          pixel of its own surface (a collision on a compressed surface).
        * ``false_boundary``: the other false occlusions (lost to another surface at a rounded edge).
    """
    for key in ("left", "disp", "noc", "obj_map", "disp_right", "obj_map_right"):
        if key not in sample:
            raise KeyError(f"sample lacks {key!r}: occlusion_disagreement needs a synthetic sample")
    disp = sample["disp"].to(torch.float32)
    _, h, w = disp.shape
    noc = sample["noc"][0].bool()
    obj = sample["obj_map"].to(torch.float32)
    out = render(obj[None], disp[None], 1.0, fill_iters=0)
    valid = out.valid[0, 0]
    winner_obj = out.image[0, 0]  # target-aligned: object id of the z-buffer winner of each column

    x = torch.arange(w, dtype=torch.float32).expand(h, w)
    xr = x - disp[0]
    t = torch.floor(xr + 0.5).clamp(0, w - 1).to(torch.int64)
    occ_exact, occ_render = ~noc, ~valid
    n = float(h * w)

    missed = occ_exact & valid
    occluder_left_col = t.to(torch.float32) + torch.gather(sample["disp_right"][0].to(torch.float32), 1, t)
    outside = (occluder_left_col < -0.5) | (occluder_left_col >= w - 0.5)
    false_occ = occ_render & noc
    same_surface = torch.gather(winner_obj, 1, t) == obj[0]
    return {
        "occ_exact": occ_exact.sum().item() / n,
        "occ_render": occ_render.sum().item() / n,
        "iou_occluded": _iou(occ_exact, occ_render),
        "iou_visible": _iou(noc, valid),
        "missed_outside": (missed & outside).sum().item() / n,
        "missed_other": (missed & ~outside).sum().item() / n,
        "false_collision": (false_occ & same_surface).sum().item() / n,
        "false_boundary": (false_occ & ~same_surface).sum().item() / n,
    }
