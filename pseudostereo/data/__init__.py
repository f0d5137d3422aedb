"""Stereo data: file readers/writers, synthetic scenes with exact ground truth, dataset loaders, and the
training-time pipeline. See docs/data.md and docs/conventions.md ("Samples")."""
from . import io

__all__ = ["io"]
