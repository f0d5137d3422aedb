"""Loading weights from a local file, with key remapping for public checkpoint formats.

``load_weights(model, path)`` accepts

* a plain ``state_dict`` (``torch.save(model.state_dict(), path)``);
* a dict wrapping it under ``"state_dict"``, ``"model"`` or ``"model_state"`` (the official PSMNet and
  GMStereo/UniMatch release files, and this project's checkpoints);
* keys prefixed by ``module.`` (saved from ``nn.DataParallel`` / DDP), which are stripped.

Then the model's own ``remap_state_dict(state_dict)`` (when the class defines one) translates a public
format to this implementation's names, e.g. Depth-Anything-V2 keys into MonSter's monocular encoder.
Missing or unexpected keys and shape mismatches raise a ``ValueError`` naming the file and the keys.
"""
from __future__ import annotations

import os
from collections.abc import Mapping

import torch
import torch.nn as nn

__all__ = ["load_weights", "read_state_dict", "strip_prefix"]

_WRAPPER_KEYS = ("state_dict", "model", "model_state", "model_state_dict")


def strip_prefix(state: Mapping[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    """Remove ``prefix`` from every key that has it (other keys unchanged)."""
    return {(k[len(prefix):] if k.startswith(prefix) else k): v for k, v in state.items()}


def read_state_dict(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """Read a tensor dict from ``path`` (``weights_only`` unpickling), unwrapping the usual containers."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"weights file not found: {path}")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated file, a pickle with code objects, not a torch file ...
        raise ValueError(f"cannot read weights file {path}: {type(exc).__name__}: {exc}") from exc
    for _ in range(2):  # e.g. {"model": {"state_dict": ...}} is not seen, but one nesting level is common
        if isinstance(obj, Mapping) and not any(isinstance(v, torch.Tensor) for v in obj.values()):
            for key in _WRAPPER_KEYS:
                if key in obj and isinstance(obj[key], Mapping):
                    obj = obj[key]
                    break
    if not isinstance(obj, Mapping) or not obj:
        raise ValueError(f"weights file {path} does not hold a state dict (got {type(obj).__name__})")
    state = {k: v for k, v in obj.items() if isinstance(v, torch.Tensor)}
    if not state:
        raise ValueError(f"weights file {path} holds no tensors (keys: {list(obj)[:8]})")
    if all(k.startswith("module.") for k in state):
        state = strip_prefix(state, "module.")
    return state


def load_weights(model: nn.Module, path: str | os.PathLike, strict: bool = True) -> dict[str, list[str]]:
    """Load a local weights file into ``model`` in place.

    Args:
        model: a model of the zoo (or any module).
        path: the file (see the module docstring for the accepted layouts).
        strict: when True, any missing or unexpected key is an error; when False, they are returned.
            Shape mismatches are always an error.

    Returns:
        ``{"missing": [...], "unexpected": [...]}`` (both empty after a strict load).
    """
    state = read_state_dict(path)
    remap = getattr(model, "remap_state_dict", None)
    if callable(remap):
        try:
            state = remap(state)
        except ValueError as exc:
            raise ValueError(f"weights file {path}: {exc}") from exc
    own = model.state_dict()
    bad_shapes = [
        f"{k}: file {tuple(v.shape)} vs model {tuple(own[k].shape)}"
        for k, v in state.items()
        if k in own and own[k].shape != v.shape
    ]
    if bad_shapes:
        raise ValueError(f"weights file {path} does not fit {type(model).__name__}: " + "; ".join(bad_shapes[:10]))
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if strict and (missing or unexpected):
        raise ValueError(
            f"weights file {path} does not match {type(model).__name__}: "
            f"{len(missing)} missing keys {missing[:6]}, {len(unexpected)} unexpected keys {unexpected[:6]}"
        )
    model.load_state_dict(state, strict=False)
    return {"missing": missing, "unexpected": unexpected}
