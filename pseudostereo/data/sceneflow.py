"""SceneFlow loader: FlyingThings3D (TRAIN / TEST), Monkaa, Driving; cleanpass or finalpass; 960 x 540.

Layout (``root`` holds one folder per subset, names matched case-insensitively: ``FlyingThings3D``,
``Monkaa``, ``Driving``)::

    <subset>/frames_cleanpass/<...>/left/NNNN.png      (or frames_finalpass/)
    <subset>/frames_cleanpass/<...>/right/NNNN.png
    <subset>/disparity/<...>/left/NNNN.pfm              (left-view disparity, px, positive)
    <subset>/disparity/<...>/right/NNNN.pfm             (right-view disparity, optional)

where ``<...>`` is ``{TRAIN,TEST}/{A,B,C}/NNNN`` for FlyingThings3D, ``<scene>`` for Monkaa and
``<focal>/<direction>/<speed>`` for Driving. PFM rasters are stored bottom-up
(:func:`pseudostereo.data.io.read_pfm` flips them). SceneFlow has no occlusion maps: samples have ``disp``,
``valid`` (finite GT; every pixel in practice) and, where the right map exists, ``disp_right``,
``valid_right``; no ``noc``.

Splits: ``"training"`` = FlyingThings3D TRAIN (+ all of Monkaa and Driving when listed in ``subsets``);
``"testing"`` = FlyingThings3D TEST (Monkaa and Driving have no test split). Frames without a left
disparity file are an error (SceneFlow ships GT for every frame).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import io
from .base import StereoDataset, check_sizes, map_tensor, mask_tensor

__all__ = ["SceneFlow", "SUBSETS"]

SUBSETS = {"flyingthings3d": "FlyingThings3D", "monkaa": "Monkaa", "driving": "Driving"}


def _find_subset(root: Path, key: str) -> Path | None:
    for p in sorted(root.iterdir()):
        if p.is_dir() and p.name.lower() == key:
            return p
    return None


class SceneFlow(StereoDataset):
    """SceneFlow (see module doc).

    Args:
        root: folder holding the subset folders.
        split: ``"training"`` (FlyingThings3D TRAIN, Monkaa, Driving) or ``"testing"`` (FlyingThings3D TEST).
        subsets: which subsets to use (default: FlyingThings3D only, the usual benchmark).
        pass_: ``"cleanpass"`` (default) or ``"finalpass"``.
        right_gt: also load ``disparity/.../right/*.pfm`` where present.
    """

    name = "sceneflow"
    layout = ("ROOT/FlyingThings3D/frames_cleanpass/{TRAIN,TEST}/{A,B,C}/NNNN/{left,right}/NNNN.png and "
              "ROOT/FlyingThings3D/disparity/.../{left,right}/NNNN.pfm (Monkaa, Driving likewise)")

    def __init__(self, root, split: str = "training", subsets=("flyingthings3d",), pass_: str = "cleanpass",
                 right_gt: bool = True, transform=None, cache: bool = False):
        super().__init__(root, split, transform, cache)
        if split not in ("training", "testing"):
            raise ValueError(f"sceneflow: split must be 'training' or 'testing', got {split!r}")
        if pass_ not in ("cleanpass", "finalpass"):
            raise ValueError(f"sceneflow: pass_ must be 'cleanpass' or 'finalpass', got {pass_!r}")
        if isinstance(subsets, str):
            subsets = (subsets,)
        subsets = tuple(s.lower() for s in subsets)
        for s in subsets:
            if s not in SUBSETS:
                raise ValueError(f"sceneflow: unknown subset {s!r}; known: {', '.join(SUBSETS)}")
        if split == "testing" and any(s != "flyingthings3d" for s in subsets):
            raise ValueError("sceneflow: only FlyingThings3D has a test split (subsets=('flyingthings3d',))")
        self.pass_, self.right_gt = pass_, right_gt
        for key in subsets:
            sub = _find_subset(self.root, key)
            if sub is None:
                raise FileNotFoundError(f"sceneflow: subset folder {SUBSETS[key]} not found in {self.root} "
                                        f"(expected layout: {self.layout})")
            frames = sub / f"frames_{pass_}"
            if not frames.is_dir():
                raise FileNotFoundError(f"sceneflow: {frames} does not exist (expected layout: {self.layout})")
            if key == "flyingthings3d":
                frames = frames / ("TRAIN" if split == "training" else "TEST")
                if not frames.is_dir():
                    raise FileNotFoundError(f"sceneflow: {frames} does not exist (expected layout: {self.layout})")
            for lp in sorted(frames.rglob("left/*.png")):
                rel = lp.relative_to(sub / f"frames_{pass_}")
                rp = lp.parent.parent / "right" / lp.name
                if not rp.is_file():
                    raise FileNotFoundError(f"sceneflow: right image {rp} is missing for {lp}")
                dl = sub / "disparity" / rel.with_suffix(".pfm")
                if not dl.is_file():
                    raise FileNotFoundError(f"sceneflow: disparity {dl} is missing for {lp}")
                dr = dl.parent.parent / "right" / dl.name
                name = "_".join((SUBSETS[key],) + rel.parts[:-2] + (rel.stem,))
                self.entries.append({"name": name, "left": lp, "right": rp, "disp": dl,
                                     "disp_right": dr if (right_gt and dr.is_file()) else None,
                                     "subset": SUBSETS[key]})
        self._require_entries(self.root)

    def load(self, e: dict) -> dict:
        s = {"left": self.read_image(e["left"]), "right": self.read_image(e["right"])}
        paths = {"left": e["left"], "right": e["right"], "disp": e["disp"], "valid": e["disp"]}
        d = io.read_pfm(e["disp"])
        if d.ndim == 3:
            d = d[:, :, 0]
        v = np.isfinite(d)
        s["disp"], s["valid"] = map_tensor(d), mask_tensor(v)
        if e["disp_right"] is not None:
            dr = io.read_pfm(e["disp_right"])
            if dr.ndim == 3:
                dr = dr[:, :, 0]
            s["disp_right"], s["valid_right"] = map_tensor(dr), mask_tensor(np.isfinite(dr))
            paths["disp_right"] = paths["valid_right"] = e["disp_right"]
        check_sizes(s, paths)
        h, w = s["left"].shape[-2:]
        s["meta"] = {"dataset": self.name, "name": e["name"], "size": (int(h), int(w)), "split": self.split,
                     "subset": e["subset"], "pass": self.pass_}
        return s
