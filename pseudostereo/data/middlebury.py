"""Middlebury loaders: the v2 evaluation set (2001/2003) and the 2014 / MiddEval3 format.

v2 layout (``ROOT/<scene>/``, e.g. tsukuba, venus, teddy, cones)::

    imL.png, imR.png            left / right views
    groundtruth.png             8-bit, d = value / scale, 0 = unknown (palette PNGs read as grey levels)
    info.txt                    line 1: scale, line 2: number of disparity levels
    nonocc.png, all.png         official masks, 255 = non-occluded / has GT
    disc.png                    255 = near a discontinuity, 128 = other non-occluded, 0 = occluded/border

Samples: ``disp``, ``valid`` (GT > 0 and ``all.png`` == 255 when present), ``noc`` (``nonocc.png`` == 255 and
valid) and the loader-specific ``disc`` (bool [1, H, W], ``disc.png`` == 255); ``meta`` has ``scale``,
``ndisp``.

2014 / MiddEval3 layout (``ROOT/<scene>/`` or ``ROOT/<split>/<scene>/``, e.g. ``trainingQ/Adirondack``)::

    im0.png, im1.png            left / right views
    disp0GT.pfm (or disp0.pfm)  left-view GT, inf = unknown;  disp1GT.pfm / disp1.pfm right view (optional)
    mask0nocc.png               255 = non-occluded, 128 = occluded, 0 = no GT (optional)
    calib.txt                   ndisp=..., ... (optional)

``format="auto"`` picks v2 for scene folders with ``imL.png`` and 2014 for ``im0.png``. Test scenes (no GT
file) are kept without GT keys when ``missing_gt="keep"``, skipped with ``"skip"`` (default).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import io
from .base import StereoDataset, check_policy, check_sizes, map_tensor, mask_tensor

__all__ = ["Middlebury", "read_calib"]


def read_calib(path) -> dict[str, str]:
    """``key=value`` lines of a Middlebury ``calib.txt`` (values as strings)."""
    out = {}
    for line in Path(path).read_text().splitlines():
        if "=" in line:
            k, v = line.split("=", 1)
            out[k.strip()] = v.strip()
    return out


def _read_info(path: Path) -> tuple[float, int | None]:
    lines = [ln.strip() for ln in path.read_text().split("\n") if ln.strip()]
    try:
        scale = float(lines[0])
        ndisp = int(float(lines[1])) if len(lines) > 1 else None
    except (IndexError, ValueError):
        raise ValueError(f"{path}: expected the GT scale on line 1 and the disparity levels on line 2") from None
    if scale <= 0:
        raise ValueError(f"{path}: GT scale must be > 0, got {scale}")
    return scale, ndisp


class Middlebury(StereoDataset):
    """Middlebury v2 or 2014 / MiddEval3 (see module doc).

    Args:
        root: folder of scene folders, or of split folders (``trainingQ``...) holding scene folders.
        split: a subfolder of ``root`` to use when it exists (e.g. ``"trainingQ"``); ``"training"`` (default)
            uses ``root`` itself unless ``root/training`` exists.
        format: ``"auto"``, ``"v2"`` or ``"2014"``.
        scenes: optional list of scene names to keep.
        missing_gt: ``"skip"``, ``"keep"`` or ``"error"`` for scenes without a GT file.
    """

    name = "middlebury"
    layout = ("v2: ROOT/<scene>/imL.png, imR.png, groundtruth.png, info.txt, nonocc.png, all.png, disc.png; "
              "2014: ROOT[/<split>]/<scene>/im0.png, im1.png, disp0GT.pfm, mask0nocc.png, calib.txt")

    def __init__(self, root, split: str = "training", format: str = "auto", scenes=None,
                 missing_gt: str = "skip", transform=None, cache: bool = False):
        super().__init__(root, split, transform, cache)
        if format not in ("auto", "v2", "2014"):
            raise ValueError(f"middlebury: format must be 'auto', 'v2' or '2014', got {format!r}")
        check_policy(missing_gt)
        base = self.root / split if (self.root / split).is_dir() else self.root
        wanted = None if scenes is None else set(scenes)
        for d in sorted(p for p in base.iterdir() if p.is_dir()):
            if wanted is not None and d.name not in wanted:
                continue
            fmt = format
            if fmt == "auto":
                fmt = "v2" if (d / "imL.png").is_file() else "2014" if (d / "im0.png").is_file() else None
            if fmt is None:
                continue
            e = self._entry_v2(d) if fmt == "v2" else self._entry_2014(d)
            if e is None:
                continue
            if e["gt"] is None:
                if missing_gt == "skip":
                    continue
                if missing_gt == "error":
                    raise FileNotFoundError(f"middlebury: no ground truth in {d} ({'groundtruth.png' if fmt == 'v2' else 'disp0GT.pfm'})")
            self.entries.append(e)
        if wanted is not None:
            missing = wanted - {e["name"] for e in self.entries}
            if missing:
                raise FileNotFoundError(f"middlebury: scene(s) {sorted(missing)} not found under {base}")
        self._require_entries(base)

    @staticmethod
    def _opt(p: Path) -> Path | None:
        return p if p.is_file() else None

    def _entry_v2(self, d: Path) -> dict | None:
        l, r = d / "imL.png", d / "imR.png"
        if not r.is_file():
            raise FileNotFoundError(f"middlebury: right image {r} is missing for {l}")
        gt = self._opt(d / "groundtruth.png")
        if gt is not None and not (d / "info.txt").is_file():
            raise FileNotFoundError(f"middlebury: {d / 'info.txt'} (GT scale) is missing for {gt}")
        return {"format": "v2", "name": d.name, "left": l, "right": r, "gt": gt, "info": d / "info.txt",
                "all": self._opt(d / "all.png"), "nonocc": self._opt(d / "nonocc.png"),
                "disc": self._opt(d / "disc.png")}

    def _entry_2014(self, d: Path) -> dict | None:
        l, r = d / "im0.png", d / "im1.png"
        if not r.is_file():
            raise FileNotFoundError(f"middlebury: right image {r} is missing for {l}")
        gt = self._opt(d / "disp0GT.pfm") or self._opt(d / "disp0.pfm")
        gt_r = self._opt(d / "disp1GT.pfm") or self._opt(d / "disp1.pfm")
        return {"format": "2014", "name": d.name, "left": l, "right": r, "gt": gt, "gt_right": gt_r,
                "mask": self._opt(d / "mask0nocc.png"), "calib": self._opt(d / "calib.txt")}

    def load(self, e: dict) -> dict:
        s = {"left": self.read_image(e["left"]), "right": self.read_image(e["right"])}
        paths = {"left": e["left"], "right": e["right"]}
        meta = {"dataset": self.name, "name": e["name"], "format": e["format"]}
        if e["format"] == "v2":
            if e["gt"] is not None:
                scale, ndisp = _read_info(e["info"])
                raw = io.read_grey(e["gt"])
                valid = raw > 0
                if e["all"] is not None:
                    valid &= io.read_grey(e["all"]) == 255
                s["disp"] = map_tensor(np.where(valid, raw.astype(np.float32) / np.float32(scale), 0))
                s["valid"] = mask_tensor(valid)
                paths["disp"] = paths["valid"] = e["gt"]
                if e["nonocc"] is not None:
                    s["noc"] = mask_tensor((io.read_grey(e["nonocc"]) == 255) & valid)
                    paths["noc"] = e["nonocc"]
                if e["disc"] is not None:
                    s["disc"] = mask_tensor(io.read_grey(e["disc"]) == 255)
                    paths["disc"] = e["disc"]
                meta["scale"] = float(scale)
                meta["ndisp"] = int(ndisp) if ndisp is not None else -1
        else:
            if e["gt"] is not None:
                d = io.read_pfm(e["gt"])
                d = d[:, :, 0] if d.ndim == 3 else d
                valid = np.isfinite(d)
                s["disp"], s["valid"] = map_tensor(d), mask_tensor(valid)
                paths["disp"] = paths["valid"] = e["gt"]
                if e["mask"] is not None:
                    s["noc"] = mask_tensor((io.read_grey(e["mask"]) == 255) & valid)
                    paths["noc"] = e["mask"]
            if e["gt_right"] is not None:
                d = io.read_pfm(e["gt_right"])
                d = d[:, :, 0] if d.ndim == 3 else d
                s["disp_right"], s["valid_right"] = map_tensor(d), mask_tensor(np.isfinite(d))
                paths["disp_right"] = paths["valid_right"] = e["gt_right"]
            if e["calib"] is not None:
                cal = read_calib(e["calib"])
                if "ndisp" in cal:
                    meta["ndisp"] = int(float(cal["ndisp"]))
        check_sizes(s, paths)
        h, w = s["left"].shape[-2:]
        meta["size"] = (int(h), int(w))
        s["meta"] = meta
        return s
