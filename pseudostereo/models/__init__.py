"""The backbone zoo: every model behind one registry (``create_model``, ``list_models``).

See ``docs/models.md`` for the interface, the variants and their parameter counts.
"""
from .layers import StereoModel, count_parameters, to_channels_last
from .registry import create_model, is_model, list_models, model_entrypoint, register_model
from .weights import load_weights

from . import gmstereo, monster, psmnet, tiny  # noqa: E402,F401  (each family registers its variants on import)

__all__ = [
    "StereoModel",
    "count_parameters",
    "create_model",
    "is_model",
    "list_models",
    "model_entrypoint",
    "register_model",
    "load_weights",
    "to_channels_last",
]
