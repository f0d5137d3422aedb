"""Model registry, timm style: ``@register_model`` entry points, ``create_model``, ``list_models``.

An entry point is a function named after the variant (``psmnet``, ``gmstereo_scale2_regrefine3``, ...) that
takes keyword arguments and returns an ``nn.Module`` following the stereo model interface of
``docs/conventions.md`` ("Models"). Registering a function is all it takes for the model to be covered by
``tests/test_models.py``, which is parametrised over :func:`list_models`.
"""
from __future__ import annotations

import fnmatch
from typing import Callable

import torch.nn as nn

__all__ = ["register_model", "create_model", "list_models", "is_model", "model_entrypoint"]

_MODEL_ENTRYPOINTS: dict[str, Callable[..., nn.Module]] = {}
_MODEL_FAMILY: dict[str, str] = {}


def register_model(fn: Callable[..., nn.Module]) -> Callable[..., nn.Module]:
    """Decorator: register ``fn`` under its ``__name__`` (the variant name). Duplicate names are an error."""
    name = fn.__name__
    if name in _MODEL_ENTRYPOINTS:
        raise ValueError(f"model {name!r} is already registered (by {_MODEL_ENTRYPOINTS[name].__module__})")
    _MODEL_ENTRYPOINTS[name] = fn
    _MODEL_FAMILY[name] = fn.__module__.rsplit(".", 1)[-1]
    return fn


def _ensure_loaded() -> None:
    # The families register themselves on import; importing the package imports all of them.
    import importlib

    importlib.import_module(__package__)


def list_models(pattern: str = "*") -> list[str]:
    """Sorted names of registered models matching the shell-style ``pattern`` (e.g. ``"gmstereo*"``)."""
    _ensure_loaded()
    return sorted(n for n in _MODEL_ENTRYPOINTS if fnmatch.fnmatchcase(n, pattern))


def is_model(name: str) -> bool:
    _ensure_loaded()
    return name in _MODEL_ENTRYPOINTS


def model_entrypoint(name: str) -> Callable[..., nn.Module]:
    _ensure_loaded()
    try:
        return _MODEL_ENTRYPOINTS[name]
    except KeyError:
        raise ValueError(
            f"unknown model {name!r}; registered models: {', '.join(sorted(_MODEL_ENTRYPOINTS))}"
        ) from None


def create_model(name: str, pretrained: str | None = None, **kwargs) -> nn.Module:
    """Build the registered model ``name`` with keyword arguments ``kwargs`` (the variant's config fields).

    Args:
        name: a name from :func:`list_models`.
        pretrained: optional path of a local weights file, loaded with
            :func:`pseudostereo.models.weights.load_weights` (key remapping for public checkpoint formats).
        **kwargs: overrides of the variant's config dataclass fields; an unknown key raises ``TypeError``
            naming it.

    Returns:
        The model, in train mode (as ``nn.Module`` constructors leave it), on the CPU.
    """
    model = model_entrypoint(name)(**kwargs)
    model.model_name = name  # lets checkpoints record which entry point rebuilds the model
    if pretrained is not None:
        from .weights import load_weights

        load_weights(model, pretrained)
    return model
