"""pseudostereo: self-supervised stereo matching with pseudo-stereo inputs (CVPR 2026).

``import pseudostereo`` loads the compiled op ``torch.ops.pseudostereo.render``.
"""
from .ops import HAS_EXTENSION, RenderOutput, render, soft_argmin_upsample

__version__ = "0.1.0"
__all__ = ["render", "RenderOutput", "soft_argmin_upsample", "HAS_EXTENSION", "__version__"]
