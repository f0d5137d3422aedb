"""pseudostereo: self-supervised stereo matching with pseudo-stereo inputs (CVPR 2026).

``import pseudostereo`` loads the compiled op ``torch.ops.pseudostereo.render``.
"""
from .ops import HAS_EXTENSION, RenderOutput, render

__version__ = "0.1.0"
__all__ = ["render", "RenderOutput", "HAS_EXTENSION", "__version__"]
