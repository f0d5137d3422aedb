"""From samples to fixed-shape training batches, and padding for evaluation.

:class:`TrainPipeline` (docs/conventions.md, "Training batches") turns a sample dict into:

========================== ===================== ===================================================
key                        shape                 meaning
========================== ===================== ===================================================
``left``, ``right``        float32 [3, h, w]     real crops, untouched (used by the photometric loss)
``left_wide``,             float32 [3, h, w+m]   same origin, extended ``m = margin`` columns to the
``right_wide``                                   right; columns ``0 .. w-1`` equal ``left``/``right``
``color``                  float32 [2, 2]        ``[[b_L, c_L], [b_R, c_R]]`` colour factors
``disp``, ``valid``, ...   [1, h, w]             GT cropped the same way, where the dataset has it
``meta``                   dict                  ``dataset``, ``name``, ``size``, ``flipped``, ``crop``
========================== ===================== ===================================================

Order: stereo flip (p = ``flip_p``) of the whole sample, then one random crop origin ``(y0, x0)`` for the
crop and its wide version. When the image is narrower than ``w + margin`` the origin is drawn in
``[0, W - w]`` and the wide crop's columns beyond the image repeat its last column (``meta["wide_real"]``
gives how many wide columns are real image). An image smaller than the crop itself is an error.

GT keys stay fixed across a batch: when a flipped sample lacks the other view's GT (KITTI has left-view GT
only), the left-view maps of that sample say "no ground truth": ``disp`` 0, ``valid``/``noc`` False,
``obj_map`` -1 (unknown). Right-view maps appear in the batch only if the dataset has both views' GT.
GT in training batches is for monitoring only; the loss never sees it.

:func:`pad_to_multiple` / :func:`unpad` pad evaluation inputs to the model's ``size_multiple`` and crop
predictions back.
"""
from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

from .augment import GT_PAIRS, sample_color_factors

__all__ = ["TrainPipeline", "Padding", "pad_to_multiple", "unpad", "worker_init_fn"]

_NO_GT = {"disp": 0, "valid": False, "noc": False, "obj_map": -1}


class TrainPipeline:
    """Random flip, random crop + wide crop, and colour factors; see the module docstring.

    Args:
        crop: (h, w) of the training crop (default (256, 512)).
        margin: columns added to the right for the wide crop (default 128; 0 gives ``[3, h, w]`` wide crops).
        flip_p: probability of the stereo flip per sample.
        color: sample colour factors (else ``color`` is all ones).
        generator: optional ``torch.Generator``; default: torch's global generator (seeded per DataLoader
            worker by PyTorch).
    """

    def __init__(self, crop: tuple[int, int] = (256, 512), margin: int = 128, flip_p: float = 0.5,
                 color: bool = True, generator: torch.Generator | None = None):
        if len(crop) != 2 or min(crop) < 1:
            raise ValueError(f"crop must be (h, w) with h, w >= 1, got {crop}")
        if isinstance(margin, bool) or not isinstance(margin, int) or margin < 0:
            raise ValueError(f"margin must be an int >= 0, got {margin!r}")
        if not 0.0 <= flip_p <= 1.0:
            raise ValueError(f"flip_p must be in [0, 1], got {flip_p}")
        self.crop = (int(crop[0]), int(crop[1]))
        self.margin, self.flip_p, self.color, self.generator = margin, float(flip_p), bool(color), generator

    def _rand(self) -> float:
        return torch.rand((), generator=self.generator).item()

    def _randint(self, hi: int) -> int:
        """Uniform int in [0, hi]."""
        return int(torch.randint(0, hi + 1, (), generator=self.generator).item())

    def __call__(self, sample: dict) -> dict:
        for k in ("left", "right"):
            if k not in sample:
                raise KeyError(f"TrainPipeline: sample lacks {k!r}")
        name = sample.get("meta", {}).get("name", "?")
        _, H, W = sample["left"].shape
        h, w = self.crop
        if H < h or W < w:
            raise ValueError(f"{name}: image {H}x{W} is smaller than the crop {h}x{w}; pass a smaller crop")
        # left-view maps if either view has them; right-view maps only if both views do, so that flipped
        # and unflipped samples give the same keys
        keep = {}
        for lk, rk in GT_PAIRS:
            if lk in sample or rk in sample:
                ref = sample[lk] if lk in sample else sample[rk]
                keep[lk] = (ref.dtype, _NO_GT[lk])
                if lk in sample and rk in sample:
                    keep[rk] = (ref.dtype, _NO_GT[lk])
        flipped = self.flip_p > 0 and self._rand() < self.flip_p
        y0 = self._randint(H - h)
        wide = w + self.margin
        x0 = self._randint(W - wide if W >= wide else W - w)
        real = min(wide, W - x0)  # columns of the wide crop that are real image

        # Crop first, flip the crops: the same result as flipping the whole sample (augment.stereo_flip)
        # and cropping at (y0, x0), without copying full-size images.
        def take(t: torch.Tensor, width: int) -> torch.Tensor:
            if flipped:  # output columns x0 .. x0+width-1 are original columns W-1-x0 .. W-x0-width, mirrored
                return t[:, y0:y0 + h, W - x0 - width:W - x0].flip(-1)
            return t[:, y0:y0 + h, x0:x0 + width]

        src_l, src_r = (sample["right"], sample["left"]) if flipped else (sample["left"], sample["right"])
        left_wide, right_wide = _pad_right(take(src_l, real), wide), _pad_right(take(src_r, real), wide)
        out = {
            "left": left_wide[:, :, :w].contiguous(),
            "right": right_wide[:, :, :w].contiguous(),
            "left_wide": left_wide,
            "right_wide": right_wide,
            "color": sample_color_factors(self.generator) if self.color else torch.ones(2, 2),
        }
        for k, (dtype, fill) in keep.items():
            src = _counterpart(k) if flipped else k
            if src in sample:
                out[k] = take(sample[src], w).contiguous()
            else:  # flipped sample without the other view's map: "no ground truth here"
                out[k] = torch.full((1, h, w), fill, dtype=dtype)
        meta = sample.get("meta", {})
        out["meta"] = {
            "dataset": str(meta.get("dataset", "")),
            "name": str(meta.get("name", "")),
            "size": tuple(meta.get("size", (H, W))),
            "flipped": bool(flipped),
            "crop": (y0, x0),
            "wide_real": real,
        }
        return out


def _pad_right(c: torch.Tensor, wide: int) -> torch.Tensor:
    """[C, h, wide]: ``c`` [C, h, <= wide] with its last column repeated to reach ``wide`` columns."""
    missing = wide - c.shape[-1]
    if missing > 0:
        c = torch.cat([c, c[:, :, -1:].expand(-1, -1, missing)], dim=-1)
    return c.contiguous()


def _counterpart(key: str) -> str:
    """The other view's key of a GT map (``disp`` <-> ``disp_right``)."""
    return key[: -len("_right")] if key.endswith("_right") else key + "_right"


class Padding(NamedTuple):
    """Padding added on each side, in pixels."""

    top: int
    bottom: int
    left: int
    right: int


def pad_to_multiple(x: torch.Tensor, multiple: int, mode: str = "replicate",
                    where: str = "bottom_right") -> tuple[torch.Tensor, Padding]:
    """Pad [B, C, H, W] or [C, H, W] so that H and W are multiples of ``multiple``.

    Args:
        multiple: the model's ``size_multiple`` (>= 1).
        mode: ``F.pad`` mode (``replicate`` default, ``constant`` for zeros, ``reflect``).
        where: ``"bottom_right"`` (default: pixel coordinates of the original stay the same), ``"top_right"``
            (PSMNet's KITTI habit) or ``"center"``. Padding both views equally on any side keeps disparities.

    Returns:
        ``(padded, padding)``; ``unpad(pred, padding)`` crops a prediction of the padded size back.
    """
    if isinstance(multiple, bool) or not isinstance(multiple, int) or multiple < 1:
        raise ValueError(f"multiple must be an int >= 1, got {multiple!r}")
    if x.dim() not in (3, 4):
        raise ValueError(f"x must have shape [B, C, H, W] or [C, H, W], got {tuple(x.shape)}")
    h, w = x.shape[-2:]
    ph, pw = (-h) % multiple, (-w) % multiple
    if where == "bottom_right":
        pad = Padding(0, ph, 0, pw)
    elif where == "top_right":
        pad = Padding(ph, 0, 0, pw)
    elif where == "center":
        pad = Padding(ph // 2, ph - ph // 2, pw // 2, pw - pw // 2)
    else:
        raise ValueError(f"where must be 'bottom_right', 'top_right' or 'center', got {where!r}")
    if ph == 0 and pw == 0:
        return x, pad
    squeeze = x.dim() == 3
    y = x[None] if squeeze else x
    if not y.is_floating_point() and mode != "constant":
        y = F.pad(y.float(), (pad.left, pad.right, pad.top, pad.bottom), mode=mode).to(x.dtype)
    else:
        y = F.pad(y, (pad.left, pad.right, pad.top, pad.bottom), mode=mode)
    return (y[0] if squeeze else y), pad


def unpad(x: torch.Tensor, padding: Padding) -> torch.Tensor:
    """Crop the padding of :func:`pad_to_multiple` off ``x`` [..., H_padded, W_padded]."""
    top, bottom, left, right = padding
    h, w = x.shape[-2:]
    return x[..., top:h - bottom, left:w - right]


def worker_init_fn(worker_id: int) -> None:
    """DataLoader worker setup: one torch thread per worker (no oversubscription of the cores).

    OpenCV is already single-threaded (set when ``pseudostereo.data.io`` is imported, in the parent); it is
    deliberately not touched here: ``cv2.setNumThreads`` in a forked worker deadlocks when the parent's
    OpenCV pool had started (see ``pseudostereo/data/io.py``).
    """
    torch.set_num_threads(1)
