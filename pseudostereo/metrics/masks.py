"""Evaluation masks of a sample (docs/conventions.md): all GT, noc, occluded-only, background, foreground.

All masks are numpy bool arrays aligned with the left view, of the input's shape; True = evaluate.
"""
from __future__ import annotations

import numpy as np

from .core import to_numpy_map

__all__ = ["occluded_mask", "background_mask", "foreground_mask", "region_mask", "REGIONS"]

REGIONS = ("all", "noc", "occ", "bg", "fg")


def _bool(x, name):
    shape = tuple(np.shape(x.detach().cpu() if hasattr(x, "detach") else x))
    return to_numpy_map(x, name, dtype=bool), shape


def occluded_mask(valid, noc) -> np.ndarray:
    """GT pixels that are not non-occluded: ``valid & ~noc`` (KITTI: disp_occ minus disp_noc)."""
    v, shape = _bool(valid, "valid")
    n, _ = _bool(noc, "noc")
    if v.shape != n.shape:
        raise ValueError(f"valid and noc must have the same shape, got {v.shape} and {n.shape}")
    return (v & ~n).reshape(shape)


def _obj(valid, obj_map, fg: bool):
    v, shape = _bool(valid, "valid")
    o = to_numpy_map(obj_map, "obj_map", dtype=np.int64)
    if o.shape != v.shape:
        raise ValueError(f"obj_map must have the shape of valid, got {o.shape} and {v.shape}")
    return (v & ((o > 0) if fg else (o == 0))).reshape(shape)


def background_mask(valid, obj_map) -> np.ndarray:
    """GT pixels on the background: ``valid & (obj_map == 0)`` (KITTI 2015 "bg")."""
    return _obj(valid, obj_map, fg=False)


def foreground_mask(valid, obj_map) -> np.ndarray:
    """GT pixels on objects: ``valid & (obj_map > 0)`` (KITTI 2015 "fg")."""
    return _obj(valid, obj_map, fg=True)


def region_mask(sample: dict, region: str) -> np.ndarray:
    """The mask of ``region`` in a sample dict: ``all`` (valid), ``noc``, ``occ`` (valid minus noc), ``bg``,
    ``fg`` (need ``obj_map``). Raises ``ValueError`` naming the missing key."""
    if region not in REGIONS:
        raise ValueError(f"region must be one of {REGIONS}, got {region!r}")
    need = {"all": ("valid",), "noc": ("noc",), "occ": ("valid", "noc"), "bg": ("valid", "obj_map"),
            "fg": ("valid", "obj_map")}[region]
    for k in need:
        if k not in sample:
            raise ValueError(f"region {region!r} needs sample key {k!r}, which this sample does not have")
    if region == "all":
        return _bool(sample["valid"], "valid")[0].reshape(_bool(sample["valid"], "valid")[1])
    if region == "noc":
        return _bool(sample["noc"], "noc")[0].reshape(_bool(sample["noc"], "noc")[1])
    if region == "occ":
        return occluded_mask(sample["valid"], sample["noc"])
    if region == "bg":
        return background_mask(sample["valid"], sample["obj_map"])
    return foreground_mask(sample["valid"], sample["obj_map"])
