"""Common machinery of the dataset loaders: an indexed list of file entries, loaded on demand.

A loader finds its frames in the dataset's real on-disk layout when it is built (so a wrong root or an empty
split fails at once, naming the path and the layout expected) and reads files in ``__getitem__`` (so
DataLoader workers share the work). Every sample is the dict of docs/conventions.md.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from . import io

__all__ = ["StereoDataset", "image_tensor", "map_tensor", "mask_tensor", "check_sizes", "MISSING_GT_POLICIES"]

MISSING_GT_POLICIES = ("skip", "keep", "error")


class StereoDataset(Dataset):
    """Base class: ``entries`` is a list of dicts (file paths and meta), ``load(entry)`` reads one sample.

    Args:
        root: dataset root folder.
        split: split name (loader-specific).
        transform: optional callable applied to each sample (e.g. ``TrainPipeline``).
        cache: keep decoded images in memory (as stored, uint8: about 1.4 MB per KITTI image) so that later
            epochs skip PNG decoding; each DataLoader worker holds its own cache (use persistent workers).
    """

    name = "stereo"
    layout = ""  # one-line description of the expected layout, used in error messages

    def __init__(self, root, split: str, transform=None, cache: bool = False):
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"{self.name}: dataset root {self.root} does not exist or is not a folder "
                                    f"(expected layout: {self.layout})")
        self.split = split
        self.transform = transform
        self.cache = bool(cache)
        self._images: dict[str, np.ndarray] = {}
        self.entries: list[dict] = []

    def read_image(self, path) -> torch.Tensor:
        """float32 [3, H, W] RGB in [0, 1], from the cache of decoded images when ``cache`` is on."""
        if not self.cache:
            return image_tensor(path)
        key = str(path)
        raw = self._images.get(key)
        if raw is None:
            raw = self._images[key] = io.decode_image(path)
        return torch.from_numpy(io.image_to_float(raw))

    def _require_entries(self, where: Path) -> None:
        if not self.entries:
            raise FileNotFoundError(
                f"{self.name}: no frames found for split {self.split!r} under {where} "
                f"(expected layout: {self.layout})"
            )

    def __len__(self) -> int:
        return len(self.entries)

    def __getitem__(self, index: int) -> dict:
        if not -len(self.entries) <= index < len(self.entries):
            raise IndexError(f"index {index} out of range for {len(self.entries)} {self.name} frames")
        sample = self.load(self.entries[index])
        return self.transform(sample) if self.transform is not None else sample

    def load(self, entry: dict) -> dict:  # pragma: no cover - abstract
        raise NotImplementedError

    def names(self) -> list[str]:
        """Frame names, in order (``meta["name"]`` of each sample)."""
        return [e["name"] for e in self.entries]

    def __repr__(self) -> str:
        return f"{type(self).__name__}(root={str(self.root)!r}, split={self.split!r}, frames={len(self)})"


def image_tensor(path) -> torch.Tensor:
    """float32 [3, H, W] RGB in [0, 1]."""
    return torch.from_numpy(io.read_image(path))


def map_tensor(a: np.ndarray) -> torch.Tensor:
    """float32 [1, H, W] from a [H, W] array (non-finite values become 0)."""
    a = np.asarray(a, dtype=np.float32)
    if not np.isfinite(a).all():
        a = np.where(np.isfinite(a), a, 0).astype(np.float32)
    return torch.from_numpy(np.ascontiguousarray(a))[None]


def mask_tensor(a: np.ndarray) -> torch.Tensor:
    """bool [1, H, W] from a [H, W] array."""
    return torch.from_numpy(np.ascontiguousarray(np.asarray(a, dtype=bool)))[None]


def check_sizes(sample: dict, paths: dict) -> None:
    """Raise ValueError naming the files when the maps of a sample do not share the left view's size."""
    h, w = sample["left"].shape[-2:]
    for k, v in sample.items():
        if isinstance(v, torch.Tensor) and tuple(v.shape[-2:]) != (h, w):
            src = paths.get(k, "?")
            raise ValueError(f"{src}: {k} has size {tuple(v.shape[-2:])}, but the left image "
                             f"{paths.get('left', '?')} has size {(h, w)}")


def check_policy(missing_gt: str) -> None:
    if missing_gt not in MISSING_GT_POLICIES:
        raise ValueError(f"missing_gt must be one of {MISSING_GT_POLICIES}, got {missing_gt!r}")
