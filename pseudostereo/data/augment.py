"""Training-time augmentations: the stereo flip and colour augmentation of network inputs.

* :func:`stereo_flip` mirrors both views and swaps them: the mirrored right view is a valid left view
  (``x_R = x_L - d`` becomes, after mirroring, a left/right pair with the same positive disparities).
  Ground truth follows: the new left-view GT is the mirrored old right-view GT and vice versa.
* :func:`sample_color_factors` / :func:`apply_color`: brightness and contrast factors, shared
  ``U(0.5, 1.5)`` times per-view ``U(0.95, 1.05)`` (as the authors' code). They are applied to copies used as
  network inputs only; the images of the photometric loss stay untouched (docs/conventions.md).
"""
from __future__ import annotations

import torch

__all__ = ["stereo_flip", "sample_color_factors", "apply_color", "GT_PAIRS", "GREY_WEIGHTS"]

# (left-view key, right-view key) of every ground-truth map a sample may carry
GT_PAIRS = (("disp", "disp_right"), ("valid", "valid_right"), ("noc", "noc_right"), ("obj_map", "obj_map_right"))
GREY_WEIGHTS = (0.299, 0.587, 0.114)  # ITU-R BT.601 luma, for the contrast's grey mean


def stereo_flip(sample: dict) -> dict:
    """Mirror both views horizontally and swap them (a new dict; tensors [C, H, W], last axis mirrored).

    ``left' = flip(right)``, ``right' = flip(left)``; for each GT pair ``(k, k_right)``:
    ``k' = flip(k_right)`` and ``k_right' = flip(k)``. A GT map whose counterpart is absent moves to the other
    view (e.g. KITTI's left-only ``disp`` becomes ``disp_right``) and the key it leaves is removed: keys are
    never filled with invented values here (the training pipeline decides how to keep batch keys fixed).
    ``meta["flipped"]`` toggles.
    """
    for k in ("left", "right"):
        if k not in sample:
            raise KeyError(f"stereo_flip: sample lacks {k!r}")
    out = {k: v for k, v in sample.items() if k not in {"left", "right"} and not any(k in p for p in GT_PAIRS)}
    out["left"] = sample["right"].flip(-1)
    out["right"] = sample["left"].flip(-1)
    for lk, rk in GT_PAIRS:
        if rk in sample:
            out[lk] = sample[rk].flip(-1)
        if lk in sample:
            out[rk] = sample[lk].flip(-1)
    if "meta" in sample:
        meta = dict(sample["meta"])
        meta["flipped"] = not meta.get("flipped", False)
        out["meta"] = meta
    return out


def sample_color_factors(generator: torch.Generator | None = None,
                         shared: tuple[float, float] = (0.5, 1.5),
                         per_view: tuple[float, float] = (0.95, 1.05)) -> torch.Tensor:
    """Colour factors of one sample: float32 [2, 2] ``[[brightness_L, contrast_L], [brightness_R, contrast_R]]``.

    Brightness and contrast each get one shared factor ``U(*shared)`` times a per-view factor ``U(*per_view)``.
    """
    u = torch.rand(6, generator=generator, dtype=torch.float64)
    s = shared[0] + (shared[1] - shared[0]) * u[:2]  # shared brightness, contrast
    v = per_view[0] + (per_view[1] - per_view[0]) * u[2:].view(2, 2)  # per view, per factor
    return (s[None, :] * v).to(torch.float32)


def apply_color(images: torch.Tensor, factors: torch.Tensor) -> torch.Tensor:
    """Brightness then contrast about the per-image grey mean, clamped to [0, 1] (a new tensor).

    ``out = clamp((img * b - m) * c + m, 0, 1)`` with ``m`` the mean over the image of the BT.601 grey
    level of ``img * b``.

    Args:
        images: float [B, 3, H, W] in [0, 1] (any view).
        factors: [B, 2] ``(brightness, contrast)`` per image (e.g. ``batch["color"][:, 0]`` for the left
            view, ``[:, 1]`` for the right view).

    Returns:
        [B, 3, H, W], the images' dtype and device. Differentiable (the factors are constants in practice).
    """
    if not isinstance(images, torch.Tensor) or images.dim() != 4 or images.shape[1] != 3:
        raise ValueError(f"images must be a tensor of shape [B, 3, H, W], got {getattr(images, 'shape', type(images))}")
    if not images.is_floating_point():
        raise TypeError(f"images must be floating, got {images.dtype}")
    if not isinstance(factors, torch.Tensor) or factors.shape != (images.shape[0], 2):
        raise ValueError(
            f"factors must be a tensor of shape [B, 2] = [{images.shape[0]}, 2], got {getattr(factors, 'shape', type(factors))}"
        )
    f = factors.to(device=images.device, dtype=images.dtype)
    b = f[:, 0].view(-1, 1, 1, 1)
    c = f[:, 1].view(-1, 1, 1, 1)
    x = images * b
    w = torch.tensor(GREY_WEIGHTS, dtype=images.dtype, device=images.device).view(1, 3, 1, 1)
    m = (x * w).sum(1, keepdim=True).mean(dim=(2, 3), keepdim=True)
    return ((x - m) * c + m).clamp(0.0, 1.0)
