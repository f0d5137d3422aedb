"""Disparity metrics, named for what they compute, and the benchmarks' protocols.

* :mod:`.core`: ``epe``, ``bad_pixel_rate`` (|e| > t px), ``d1`` (KITTI 2015 rule), ``error_counts``.
* :mod:`.masks`: the evaluation masks (all, noc, occluded-only, background / foreground).
* :mod:`.completion`: the KITTI devkit's completion of missing estimates.
* :mod:`.flanks`: the occlusion-flank metric (left versus right background bands of depth edges).
* :mod:`.protocols`: KITTI 2015, KITTI 2012, SceneFlow / Spring / synthetic (dense) and Middlebury.

Definitions, with the choices made, are in docs/metrics.md.
"""
from .completion import INVALID, kitti_complete
from .core import (
    D1_ABS_THRESH,
    D1_REL_THRESH,
    ErrorCounts,
    abs_error,
    bad_pixel_rate,
    d1,
    d1_outliers,
    epe,
    error_counts,
    to_numpy_map,
)
from .flanks import JUMP_THRESH, MAX_BAND, flank_bands, flank_errors, flank_sums, flank_summary
from .masks import background_mask, foreground_mask, occluded_mask, region_mask
from .protocols import (
    PROTOCOLS,
    DenseProtocol,
    Kitti2012Protocol,
    Kitti2015Protocol,
    MiddleburyProtocol,
    build_protocol,
)

__all__ = [
    "epe", "bad_pixel_rate", "d1", "d1_outliers", "error_counts", "ErrorCounts", "abs_error", "to_numpy_map",
    "D1_ABS_THRESH", "D1_REL_THRESH",
    "kitti_complete", "INVALID",
    "flank_bands", "flank_errors", "flank_sums", "flank_summary", "JUMP_THRESH", "MAX_BAND",
    "background_mask", "foreground_mask", "occluded_mask", "region_mask",
    "Kitti2015Protocol", "Kitti2012Protocol", "DenseProtocol", "MiddleburyProtocol", "build_protocol",
    "PROTOCOLS",
]
