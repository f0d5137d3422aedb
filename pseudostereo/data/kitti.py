"""KITTI Stereo 2012 and Scene Flow 2015 loaders (training with GT, testing without).

Layouts (``root`` holds ``training/`` and/or ``testing/``; frames ``NNNNNN_10.png``):

* KITTI 2015: ``image_2/`` (left), ``image_3/`` (right); training GT ``disp_occ_0/`` (all measurable
  pixels), ``disp_noc_0/`` (pixels whose match is inside the other view), ``obj_map/`` (0 = background).
* KITTI 2012: ``colored_0/``, ``colored_1/`` (or grey ``image_0/``, ``image_1/``); GT ``disp_occ/``,
  ``disp_noc/``.

Disparity PNGs: uint16, ``d = value / 256``, 0 = no GT (:func:`pseudostereo.data.io.read_kitti_disparity`).

``gt`` picks the ground truth: ``"occ"`` (default: ``disp``/``valid`` from the occ map, ``noc`` from the noc
map when present, as KITTI's "all" and "noc" evaluations), ``"noc"`` (``disp``/``valid`` from the noc map,
``noc = valid``), or ``None`` (images only; the default for the testing split). A frame that lacks the
chosen map is skipped (``missing_gt="skip"``, default), loaded without GT keys (``"keep"``) or an error
(``"error"``). With ``gt="occ"`` a missing noc map only drops ``noc``.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from . import io
from .base import StereoDataset, check_policy, check_sizes, map_tensor, mask_tensor

__all__ = ["KITTI2012", "KITTI2015"]


class _KITTI(StereoDataset):
    left_dir = right_dir = occ_dir = noc_dir = ""
    obj_dir: str | None = None
    splits = ("training", "testing")

    def __init__(self, root, split: str = "training", gt: str | None = "auto", missing_gt: str = "skip",
                 frames: str = "_10", transform=None, cache: bool = False):
        super().__init__(root, split, transform, cache)
        if split not in self.splits:
            raise ValueError(f"{self.name}: split must be one of {self.splits}, got {split!r}")
        if gt == "auto":
            gt = "occ" if split == "training" else None
        if gt not in ("occ", "noc", None):
            raise ValueError(f"{self.name}: gt must be 'occ', 'noc' or None, got {gt!r}")
        if split == "testing" and gt is not None:
            raise ValueError(f"{self.name}: the testing split has no ground truth; use gt=None")
        check_policy(missing_gt)
        self.gt, self.missing_gt = gt, missing_gt
        base = self.root / split
        ldir, rdir = base / self.left_dir, base / self.right_dir
        if not ldir.is_dir():
            raise FileNotFoundError(f"{self.name}: {ldir} does not exist (expected layout: {self.layout})")
        for lp in sorted(ldir.glob(f"*{frames}.png")):
            rp = rdir / lp.name
            if not rp.is_file():
                raise FileNotFoundError(f"{self.name}: right image {rp} is missing for {lp}")
            e = {"name": lp.stem, "left": lp, "right": rp}
            occ, noc = base / self.occ_dir / lp.name, base / self.noc_dir / lp.name
            e["occ"] = occ if occ.is_file() else None
            e["noc"] = noc if noc.is_file() else None
            if self.obj_dir:
                obj = base / self.obj_dir / lp.name
                e["obj"] = obj if obj.is_file() else None
            main = {"occ": e["occ"], "noc": e["noc"], None: True}[gt]
            if main is None:
                if missing_gt == "skip":
                    continue
                if missing_gt == "error":
                    want = base / (self.occ_dir if gt == "occ" else self.noc_dir) / lp.name
                    raise FileNotFoundError(f"{self.name}: ground truth {want} is missing (gt={gt!r})")
            self.entries.append(e)
        self._require_entries(base)

    def load(self, e: dict) -> dict:
        left, right = self.read_image(e["left"]), self.read_image(e["right"])
        s = {"left": left, "right": right}
        paths = {"left": e["left"], "right": e["right"]}
        if self.gt == "occ" and e["occ"] is not None:
            d, v = io.read_kitti_disparity(e["occ"])
            s["disp"], s["valid"] = map_tensor(d), mask_tensor(v)
            paths["disp"] = paths["valid"] = e["occ"]
            if e["noc"] is not None:
                _, vn = io.read_kitti_disparity(e["noc"])
                s["noc"] = mask_tensor(vn & v)
                paths["noc"] = e["noc"]
        elif self.gt == "noc" and e["noc"] is not None:
            d, v = io.read_kitti_disparity(e["noc"])
            s["disp"], s["valid"], s["noc"] = map_tensor(d), mask_tensor(v), mask_tensor(v)
            paths["disp"] = paths["valid"] = paths["noc"] = e["noc"]
        if self.gt is not None and e.get("obj") is not None:
            obj = io._imread(e["obj"], cv2.IMREAD_UNCHANGED)
            if obj.ndim == 3:
                obj = obj[:, :, 0]
            s["obj_map"] = torch.from_numpy(obj.astype(np.int64))[None]
            paths["obj_map"] = e["obj"]
        check_sizes(s, paths)
        h, w = left.shape[-2:]
        s["meta"] = {"dataset": self.name, "name": e["name"], "size": (int(h), int(w)), "split": self.split,
                     "gt": str(self.gt)}
        return s


class KITTI2015(_KITTI):
    """KITTI Scene Flow 2015 stereo: 200 training (GT) + 200 testing frames, 1242 x 375 (see module doc)."""

    name = "kitti2015"
    layout = ("ROOT/{training,testing}/image_2/NNNNNN_10.png, image_3/...; "
              "training/disp_occ_0/, disp_noc_0/, obj_map/ (uint16 / uint8 PNG)")
    left_dir, right_dir, occ_dir, noc_dir, obj_dir = "image_2", "image_3", "disp_occ_0", "disp_noc_0", "obj_map"


class KITTI2012(_KITTI):
    """KITTI Stereo 2012: 194 training (GT) + 195 testing frames, ~1241 x 376 (see module doc).

    Args:
        color: ``True`` (default) reads ``colored_0/1``; ``False`` the grey ``image_0/1`` (replicated to RGB).
    """

    name = "kitti2012"
    layout = ("ROOT/{training,testing}/colored_0/NNNNNN_10.png, colored_1/... (or image_0/1); "
              "training/disp_occ/, disp_noc/ (uint16 PNG)")
    occ_dir, noc_dir = "disp_occ", "disp_noc"

    def __init__(self, root, split: str = "training", gt: str | None = "auto", missing_gt: str = "skip",
                 color: bool = True, frames: str = "_10", transform=None, cache: bool = False):
        self.left_dir, self.right_dir = ("colored_0", "colored_1") if color else ("image_0", "image_1")
        super().__init__(root, split, gt=gt, missing_gt=missing_gt, frames=frames, transform=transform, cache=cache)
