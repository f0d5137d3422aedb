"""Occlusion estimates from forward rendering (the paper's Sec. 3.3), and their measurement against exact GT.

A reference pixel is *kept* (not occluded) when rendering the reference view with its own disparity toward
the feedback view lands it inside the image and it survives the z-buffer there. Two survival tests:

* ``strict`` (the paper and the authors' code): kept only if the pixel *wins* its target column
  (``render(...).valid``). On a slanted surface that the other view sees compressed (disparity rising to the
  right by more than 0 px per px), two neighbours of almost the same disparity round to the same column and
  the loser is marked occluded although it is visible.
* ``tolerant``: kept unless the winner at its target column is nearer by more than ``tau`` px
  (``rendered_disparity[t] - d > tau``). A true occluder of a visible background is nearer by at least the
  size of the occlusion it causes (>= 1 px for it to hide a whole pixel), so tau = 1 keeps almost all true
  occlusions and drops the collision artefacts. docs/method.md gives the measurement.

Directions (docs/conventions.md): the L branch renders the left view toward the right view (``+1``), the R
branch renders the right view toward the left view (``-1``). Masks are bool [B, 1, H, W], True = keep,
aligned with the reference (source) view.
"""
from __future__ import annotations

import argparse
import json
import sys

import torch
import torch.nn.functional as F

from .ops import render
from .reference import target_columns

__all__ = ["occlusion_mask", "erode_keep", "occlusion_scores", "slanted_region", "measure_synthetic", "TESTS"]

TESTS = ("strict", "tolerant")


def erode_keep(keep: torch.Tensor, size: int = 3) -> torch.Tensor:
    """Erode a keep mask with a ``size`` x ``size`` window (occluded regions grow by size // 2 pixels).

    Pixels outside the image count as kept (the border does not erode).

    Args:
        keep: bool [B, 1, H, W].
    Returns:
        bool [B, 1, H, W].
    """
    if size <= 1:
        return keep
    occluded = (~keep).to(torch.float32)
    return ~(F.max_pool2d(occluded, size, stride=1, padding=size // 2) > 0)


@torch.no_grad()
def occlusion_mask(
    disparity: torch.Tensor,
    direction: float,
    test: str = "tolerant",
    tau: float = 1.0,
    erode: bool = True,
) -> torch.Tensor:
    """Keep mask of the reference view: False where the pixel is occluded in (or outside) the feedback view.

    Args:
        disparity: [B, 1, H, W] floating, pixels, aligned with the reference view (detached here).
        direction: render baseline toward the feedback view: +1.0 for the left reference (feedback from the
            right view), -1.0 for the right reference (feedback from the left view).
        test: ``"strict"`` (loses the z-test at all) or ``"tolerant"`` (the winner is nearer by > ``tau``).
        tau: tolerance in pixels for the tolerant test (>= 0).
        erode: erode the keep mask with a 3x3 window (the authors' code does).

    Returns:
        bool [B, 1, H, W], True = keep, aligned with the reference view. No gradient.
    """
    if disparity.dim() != 4 or disparity.shape[1] != 1:
        raise ValueError(f"disparity must have shape [B, 1, H, W], got {tuple(disparity.shape)}")
    if test not in TESTS:
        raise ValueError(f"occlusion test must be one of {TESTS}, got {test!r}")
    if tau < 0:
        raise ValueError(f"tau must be >= 0, got {tau}")
    d = disparity.detach().float()
    out = render(d, d, float(direction), 0)  # the disparity is its own (1-channel) image: cheapest render
    if test == "strict":
        keep = out.valid
    else:
        t, inside = target_columns(d, float(direction))
        winner = torch.gather(out.disparity, 3, t)
        keep = inside & ((winner - d) <= tau)
    return erode_keep(keep) if erode else keep


# ----------------------------------------------------------------------------------------------------------
# Measurement against exact ground truth (synthetic scenes)


def slanted_region(disp: torch.Tensor, valid: torch.Tensor, obj_map: torch.Tensor | None = None, min_slope: float = 0.02) -> torch.Tensor:
    """Pixels on horizontally slanted surfaces: |d(x+1) - d(x)| in (min_slope, 1) px/px within one surface.

    The upper bound (and the object test, when ``obj_map`` is given) excludes depth discontinuities.

    Args:
        disp: [B, 1, H, W] GT disparity; valid: bool [B, 1, H, W]; obj_map: int [B, 1, H, W] or None.
    Returns:
        bool [B, 1, H, W].
    """
    g = disp[..., 1:] - disp[..., :-1]
    same = valid[..., 1:] & valid[..., :-1] & (g.abs() > min_slope) & (g.abs() < 1.0)
    if obj_map is not None:
        same = same & (obj_map[..., 1:] == obj_map[..., :-1])
    out = torch.zeros_like(valid)
    out[..., :-1] |= same
    out[..., 1:] |= same
    return out & valid


def occlusion_scores(keep: torch.Tensor, gt_keep: torch.Tensor, valid: torch.Tensor, slanted: torch.Tensor | None = None) -> dict:
    """Counts comparing an estimated keep mask with the exact one over ``valid`` pixels (sums, not ratios).

    Returns a dict of integer counts: ``tp`` (occluded in both), ``fp`` (estimated occluded, visible in GT),
    ``fn`` (missed occlusion), ``valid``, and with ``slanted``: ``slanted`` (visible slanted pixels) and
    ``slanted_fp`` (of those, estimated occluded).
    """
    occ, gt_occ = ~keep & valid, ~gt_keep & valid
    r = {
        "tp": int((occ & gt_occ).sum()),
        "fp": int((occ & ~gt_occ).sum()),
        "fn": int((~occ & gt_occ & valid).sum()),
        "valid": int(valid.sum()),
    }
    if slanted is not None:
        vis_sl = slanted & gt_keep & valid
        r["slanted"] = int(vis_sl.sum())
        r["slanted_fp"] = int((vis_sl & occ).sum())
    return r


def _summary(c: dict) -> dict:
    iou = c["tp"] / max(c["tp"] + c["fp"] + c["fn"], 1)
    return {
        "iou": iou,
        "precision": c["tp"] / max(c["tp"] + c["fp"], 1),
        "recall": c["tp"] / max(c["tp"] + c["fn"], 1),
        "fp_rate_visible": c["fp"] / max(c["valid"] - c["tp"] - c["fn"], 1),
        "fp_rate_slanted": c.get("slanted_fp", 0) / max(c.get("slanted", 0), 1),
        **c,
    }


def measure_synthetic(n: int = 50, seed: int = 12345, size=(256, 512), taus=(0.5, 1.0, 2.0), erode: bool = False) -> dict:
    """Strict and tolerant tests from GT disparity against the exact GT occlusion of synthetic scenes.

    For each branch (L: left view, direction +1, GT ``noc``; R: right view, direction -1, GT ``noc_right``)
    the estimate is computed from the GT disparity itself, so every difference is the test's own error.
    Counts are summed over the ``n`` scenes (pixel-weighted).

    Returns:
        ``{"strict": {...}, "tolerant_tau=1.0": {...}, ...}`` with IoU of the occluded sets, precision,
        recall, false-positive rates on all visible and on visible slanted pixels.
    """
    from .data.synthetic import SyntheticStereo  # needed only for this measurement

    ds = SyntheticStereo(n=n, seed=seed, size=tuple(size))
    variants = [("strict", 0.0)] + [("tolerant", float(t)) for t in taus]
    totals: dict[str, dict] = {}
    for i in range(len(ds)):
        s = ds[i]
        for view, direction, dk, vk, nk in (
            ("L", 1.0, "disp", "valid", "noc"),
            ("R", -1.0, "disp_right", "valid_right", "noc_right"),
        ):
            if dk not in s or nk not in s:
                continue
            d = s[dk][None].float()
            valid = s[vk][None]
            gt_keep = s[nk][None]
            obj = s["obj_map"][None] if (view == "L" and "obj_map" in s) else None
            sl = slanted_region(d, valid, obj)
            for test, tau in variants:
                keep = occlusion_mask(d, direction, test=test, tau=tau, erode=erode)
                name = test if test == "strict" else f"tolerant_tau={tau:g}"
                c = occlusion_scores(keep, gt_keep, valid, sl)
                acc = totals.setdefault(name, {k: 0 for k in c})
                for k, v in c.items():
                    acc[k] += v
    return {name: _summary(c) for name, c in totals.items()}


def main(argv: list[str] | None = None) -> int:
    """``python -m pseudostereo.occlusion [--n N]``: print the strict-vs-tolerant measurement as a table."""
    p = argparse.ArgumentParser(description=main.__doc__)
    p.add_argument("--n", type=int, default=50)
    p.add_argument("--seed", type=int, default=12345)
    p.add_argument("--size", type=int, nargs=2, default=(256, 512))
    p.add_argument("--erode", action="store_true")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    res = measure_synthetic(a.n, a.seed, a.size, erode=a.erode)
    print(f"{'test':<20}{'IoU':>7}{'prec':>7}{'recall':>8}{'FP vis %':>10}{'FP slanted %':>14}")
    for name, r in res.items():
        print(
            f"{name:<20}{r['iou']:7.3f}{r['precision']:7.3f}{r['recall']:8.3f}"
            f"{100 * r['fp_rate_visible']:10.3f}{100 * r['fp_rate_slanted']:14.3f}"
        )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
