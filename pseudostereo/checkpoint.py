"""Checkpoints: atomic save, exact resume, and ``load_model(path, device) -> (model, config)``.

A checkpoint is one ``torch.save`` file holding everything needed to continue a run:

| key | content |
|---|---|
| ``format`` | ``"pseudostereo-checkpoint"`` |
| ``version`` | int, format version (1) |
| ``config`` | the resolved config as a nested dict (``pseudostereo.config.to_dict``) |
| ``model`` | the backbone's ``state_dict`` (never a DDP/framework wrapper's: keys are the model's own) |
| ``optimizer``, ``scheduler``, ``scaler`` | their ``state_dict`` (``scaler`` None without fp16) |
| ``step`` | int, number of optimiser steps taken (the next step to run) |
| ``rng`` | CPU torch, CUDA torch (per device), numpy and Python RNG states |
| ``extra`` | dict (e.g. the bad-step counter) |

Saving writes ``<name>.tmp`` in the same folder, flushes and fsyncs it, then ``os.replace``s it over the
target: a crash mid-write leaves the previous checkpoint intact.
"""
from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = ["save_checkpoint", "load_checkpoint", "load_model", "rng_state", "set_rng_state", "CheckpointError", "FORMAT"]

FORMAT = "pseudostereo-checkpoint"
VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: missing, corrupt, of another format or another model."""


def rng_state() -> dict:
    """All RNG states a training step may draw from."""
    return {
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "numpy": np.random.get_state(),
        "python": random.getstate(),
    }


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    if state.get("cuda") and torch.cuda.is_available() and len(state["cuda"]) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all(state["cuda"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> Path:
    """Write ``state`` (see the module docstring) atomically to ``path``; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": FORMAT, "version": VERSION, **state}
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(payload, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    dir_fd = os.open(path.parent, os.O_RDONLY)  # make the rename itself durable
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict:
    """Read and check a checkpoint file; raise :class:`CheckpointError` naming the path if unusable."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        # weights_only=False: the file holds RNG states (numpy) and plain config dicts written by us.
        ckpt = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as exc:  # noqa: BLE001  (any unpickling failure means a corrupt file)
        raise CheckpointError(f"checkpoint {path} is corrupt or not a torch file ({type(exc).__name__}: {exc})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a pseudostereo checkpoint (no '{FORMAT}' header)")
    if ckpt.get("version", 0) > VERSION:
        raise CheckpointError(f"checkpoint {path} has format version {ckpt['version']}, this code reads <= {VERSION}")
    for key in ("config", "model", "step"):
        if key not in ckpt:
            raise CheckpointError(f"checkpoint {path} lacks '{key}'")
    return ckpt


def load_model(path: str | Path, device: str | torch.device = "cpu", expect_model: str | None = None):
    """The trained backbone of a checkpoint, in eval mode on ``device``, and its resolved config.

    Args:
        path: checkpoint file written by the trainer.
        device: where to put the model.
        expect_model: if given, the model name the caller needs; another model raises CheckpointError.

    Returns:
        ``(model, config)``: the model in eval mode; config a :class:`pseudostereo.config.Config`.
    """
    from .config import Config, from_dict
    from .models import create_model

    ckpt = load_checkpoint(path)
    try:
        cfg = from_dict(Config, ckpt["config"])
    except ValueError as exc:
        raise CheckpointError(f"checkpoint {path} holds an unreadable config: {exc}") from None
    name = cfg.model.name
    if expect_model is not None and name != expect_model:
        raise CheckpointError(f"checkpoint {path} holds model '{name}', not '{expect_model}'")
    try:
        model = create_model(name, **cfg.model.kwargs)
    except Exception as exc:  # noqa: BLE001  (unknown name or kwargs: report with the path)
        raise CheckpointError(f"checkpoint {path}: cannot build model '{name}' ({exc})") from None
    try:
        model.load_state_dict(ckpt["model"], strict=True)
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        raise CheckpointError(f"checkpoint {path} does not match model '{name}': {first}") from None
    model.to(device).eval()
    return model, cfg
