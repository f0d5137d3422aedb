"""A folder of the user's own stereo pairs, no ground truth: self-supervised training runs on any scene.

Two layouts:

* ``ROOT/left/NAME.ext`` and ``ROOT/right/NAME.ext`` with matching names (``.png``, ``.jpg``, ``.jpeg``,
  ``.bmp``, ``.ppm``, ``.tif``, ``.tiff``, ``.webp``; the extensions may differ between the two views);
* a list file: one pair per line, ``LEFT RIGHT`` (whitespace-separated, paths relative to ``ROOT`` or
  absolute; blank lines and lines starting with ``#`` are ignored).

Samples have ``left``, ``right`` and ``meta`` only.
"""
from __future__ import annotations

from pathlib import Path

from .base import StereoDataset, check_sizes

__all__ = ["FolderPairs", "IMAGE_EXTS"]

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".tif", ".tiff", ".webp")


class FolderPairs(StereoDataset):
    """Pairs from ``left/`` + ``right/`` or from a list file (see module doc).

    Args:
        root: the folder.
        split: ignored (accepted so that ``build_dataset`` treats every dataset alike).
        left_dir, right_dir: sub-folder names (default ``left``, ``right``).
        list_file: a list file (relative to ``root`` or absolute); overrides the folders.
    """

    name = "folder"
    layout = "ROOT/left/NAME.png + ROOT/right/NAME.png (matching names), or a list file of 'LEFT RIGHT' lines"

    def __init__(self, root, split: str = "training", left_dir: str = "left", right_dir: str = "right",
                 list_file=None, transform=None, cache: bool = False):
        super().__init__(root, split, transform, cache)
        if list_file is not None:
            lf = Path(list_file)
            lf = lf if lf.is_absolute() else self.root / lf
            if not lf.is_file():
                raise FileNotFoundError(f"folder: list file {lf} does not exist")
            for n, line in enumerate(lf.read_text().splitlines(), start=1):
                line = line.strip()
                if not line or line.startswith("#"):
                    continue
                parts = line.split()
                if len(parts) != 2:
                    raise ValueError(f"{lf}:{n}: expected 'LEFT RIGHT', got {line!r}")
                lp, rp = (Path(p) if Path(p).is_absolute() else self.root / p for p in parts)
                for p in (lp, rp):
                    if not p.is_file():
                        raise FileNotFoundError(f"{lf}:{n}: image {p} does not exist")
                self.entries.append({"name": lp.stem, "left": lp, "right": rp})
            self._require_entries(lf)
            return
        ldir, rdir = self.root / left_dir, self.root / right_dir
        for d in (ldir, rdir):
            if not d.is_dir():
                raise FileNotFoundError(f"folder: {d} does not exist (expected layout: {self.layout})")
        rights = {p.stem: p for p in rdir.iterdir() if p.suffix.lower() in IMAGE_EXTS}
        for lp in sorted(p for p in ldir.iterdir() if p.suffix.lower() in IMAGE_EXTS):
            rp = rights.get(lp.stem)
            if rp is None:
                raise FileNotFoundError(f"folder: no right image named {lp.stem}.* in {rdir} for {lp}")
            self.entries.append({"name": lp.stem, "left": lp, "right": rp})
        self._require_entries(ldir)

    def load(self, e: dict) -> dict:
        s = {"left": self.read_image(e["left"]), "right": self.read_image(e["right"])}
        if s["left"].shape != s["right"].shape:
            raise ValueError(f"folder: {e['right']} has size {tuple(s['right'].shape[-2:])}, but {e['left']} "
                             f"has size {tuple(s['left'].shape[-2:])}")
        check_sizes(s, {"left": e["left"], "right": e["right"]})
        h, w = s["left"].shape[-2:]
        s["meta"] = {"dataset": self.name, "name": e["name"], "size": (int(h), int(w))}
        return s
