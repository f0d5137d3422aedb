"""Spring loader: ``train`` (GT) and ``test`` (images only) splits, ``.dsp5`` ground truth, 1920 x 1080.

Layout::

    ROOT/train/<scene>/frame_left/frame_left_NNNN.png     ROOT/train/<scene>/frame_right/frame_right_NNNN.png
    ROOT/train/<scene>/disp1_left/disp1_left_NNNN.dsp5    ROOT/train/<scene>/disp1_right/disp1_right_NNNN.dsp5
    ROOT/test/<scene>/frame_left/..., frame_right/...

``.dsp5`` = HDF5 with dataset ``disparity`` (NaN = no GT), read with h5py (optional dependency; a clear
ImportError says ``pip install h5py``). The GT is stored at twice the image resolution per axis; the
loader takes ``[::2, ::2]`` to get image resolution. ``disp1_right`` is the right-view disparity (positive,
``x_L = x_R + d``). Spring has no occlusion maps (no ``noc``).

``half=True`` is the paper's half-resolution setting (960 x 540): images are downsampled by 2 with area
averaging, and the GT is ``dsp5[::4, ::4] / 2`` (nearest sampling of the stored GT, disparities halved).
Official Spring scoring rules were not available to us: metrics on these samples are at the resolution used.
"""
from __future__ import annotations

import cv2
import numpy as np
import torch

from . import io
from .base import StereoDataset, check_policy, check_sizes, map_tensor, mask_tensor

__all__ = ["Spring"]

_SPLITS = {"training": "train", "train": "train", "testing": "test", "test": "test"}


class Spring(StereoDataset):
    """Spring (see module doc).

    Args:
        root: folder holding ``train/`` and/or ``test/``.
        split: ``"training"``/``"train"`` or ``"testing"``/``"test"``.
        half: the half-resolution setting (960 x 540).
        right_gt: also load ``disp1_right`` where present (training).
        missing_gt: a training frame without ``disp1_left``: ``"skip"``, ``"keep"`` (no GT keys) or ``"error"``.
    """

    name = "spring"
    layout = ("ROOT/{train,test}/<scene>/frame_left/frame_left_NNNN.png, frame_right/frame_right_NNNN.png; "
              "train/<scene>/disp1_left/disp1_left_NNNN.dsp5, disp1_right/... (HDF5, 2x resolution)")

    def __init__(self, root, split: str = "training", half: bool = False, right_gt: bool = True,
                 missing_gt: str = "skip", transform=None, cache: bool = False):
        super().__init__(root, split, transform, cache)
        if split not in _SPLITS:
            raise ValueError(f"spring: split must be one of {sorted(_SPLITS)}, got {split!r}")
        check_policy(missing_gt)
        self.half, self.has_gt = bool(half), _SPLITS[split] == "train"
        base = self.root / _SPLITS[split]
        if not base.is_dir():
            raise FileNotFoundError(f"spring: {base} does not exist (expected layout: {self.layout})")
        for scene in sorted(p for p in base.iterdir() if p.is_dir()):
            for lp in sorted((scene / "frame_left").glob("frame_left_*.png")):
                num = lp.stem[len("frame_left_"):]
                rp = scene / "frame_right" / f"frame_right_{num}.png"
                if not rp.is_file():
                    raise FileNotFoundError(f"spring: right image {rp} is missing for {lp}")
                e = {"name": f"{scene.name}_{num}", "left": lp, "right": rp, "disp": None, "disp_right": None}
                if self.has_gt:
                    dl = scene / "disp1_left" / f"disp1_left_{num}.dsp5"
                    dr = scene / "disp1_right" / f"disp1_right_{num}.dsp5"
                    e["disp"] = dl if dl.is_file() else None
                    e["disp_right"] = dr if (right_gt and dr.is_file()) else None
                    if e["disp"] is None:
                        if missing_gt == "skip":
                            continue
                        if missing_gt == "error":
                            raise FileNotFoundError(f"spring: ground truth {dl} is missing for {lp}")
                self.entries.append(e)
        self._require_entries(base)

    def _image(self, path) -> torch.Tensor:
        img = self.read_image(path).numpy()
        if self.half:
            hwc = cv2.resize(img.transpose(1, 2, 0), (img.shape[2] // 2, img.shape[1] // 2),
                             interpolation=cv2.INTER_AREA)
            img = np.ascontiguousarray(hwc.transpose(2, 0, 1))
        return torch.from_numpy(img)

    def _gt(self, path) -> np.ndarray:
        d = io.read_dsp5(path)
        return d[::4, ::4] * np.float32(0.5) if self.half else d[::2, ::2]

    def load(self, e: dict) -> dict:
        s = {"left": self._image(e["left"]), "right": self._image(e["right"])}
        paths = {"left": e["left"], "right": e["right"]}
        for key, vkey in (("disp", "valid"), ("disp_right", "valid_right")):
            if e[key] is not None:
                d = self._gt(e[key])
                s[key], s[vkey] = map_tensor(d), mask_tensor(np.isfinite(d))
                paths[key] = paths[vkey] = e[key]
        check_sizes(s, paths)
        h, w = s["left"].shape[-2:]
        s["meta"] = {"dataset": self.name, "name": e["name"], "size": (int(h), int(w)), "split": self.split,
                     "half": self.half}
        return s
