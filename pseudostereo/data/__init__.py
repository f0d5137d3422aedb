"""Stereo data: file readers/writers, synthetic scenes with exact ground truth, dataset loaders, and the
training-time pipeline. See docs/data.md and docs/conventions.md ("Samples", "Training batches").

``build_dataset(name, root=None, split="training", **kwargs)`` builds any dataset by name; ``DATASETS``
lists the names. A loader's ``root`` defaults to the environment variable ``PSEUDOSTEREO_<NAME>_ROOT``
(e.g. ``PSEUDOSTEREO_KITTI2015_ROOT``), else ``$PSEUDOSTEREO_DATA/<name>``.
"""
from __future__ import annotations

import importlib
import os
from pathlib import Path

from . import io
from .synthetic import SyntheticConfig, SyntheticStereo

__all__ = ["io", "build_dataset", "resolve_root", "DATASETS", "SyntheticStereo", "SyntheticConfig"]

# name -> (module, class); modules are imported on first use
DATASETS: dict[str, tuple[str, str]] = {
    "synthetic": ("synthetic", "SyntheticStereo"),
    "kitti2012": ("kitti", "KITTI2012"),
    "kitti2015": ("kitti", "KITTI2015"),
    "sceneflow": ("sceneflow", "SceneFlow"),
    "spring": ("spring", "Spring"),
    "middlebury": ("middlebury", "Middlebury"),
    "folder": ("folder", "FolderPairs"),
}


def resolve_root(name: str, root=None) -> Path:
    """The dataset root: ``root`` if given, else ``$PSEUDOSTEREO_<NAME>_ROOT``, else ``$PSEUDOSTEREO_DATA/<name>``.

    Raises:
        ValueError: none of these is set (the message names the variables).
        FileNotFoundError: the resolved root does not exist (the message names it).
    """
    if root is None:
        env = f"PSEUDOSTEREO_{name.upper()}_ROOT"
        if os.environ.get(env):
            root = os.environ[env]
        elif os.environ.get("PSEUDOSTEREO_DATA"):
            root = Path(os.environ["PSEUDOSTEREO_DATA"]) / name
        else:
            raise ValueError(f"{name}: no root given; pass root=... or set {env} or PSEUDOSTEREO_DATA")
    p = Path(root).expanduser()
    if not p.is_dir():
        raise FileNotFoundError(f"{name}: dataset root {p} does not exist or is not a folder")
    return p


def build_dataset(name: str, root=None, split: str = "training", **kwargs):
    """Build a dataset by name (see ``DATASETS``); extra keyword arguments go to its class.

    ``synthetic`` needs no root (``n``, ``seed``, ``size``, ``transform`` and any ``SyntheticConfig`` field);
    ``split`` is ignored there.
    """
    key = name.lower()
    if key not in DATASETS:
        raise ValueError(f"unknown dataset {name!r}; known: {', '.join(DATASETS)}")
    module, cls = DATASETS[key]
    factory = getattr(importlib.import_module(f"{__name__}.{module}"), cls)
    if key == "synthetic":
        if root is not None:
            raise ValueError("synthetic: takes no root (scenes are generated); use make-synthetic to write them")
        return factory(**kwargs)
    return factory(root=resolve_root(key, root), split=split, **kwargs)
