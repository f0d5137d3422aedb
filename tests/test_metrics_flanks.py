"""The occlusion-flank bands on crafted step scenes: positions and widths exact."""
import math

import numpy as np
import pytest
import torch

from pseudostereo import metrics as M


def _where(b):
    return np.flatnonzero(b).tolist()


def test_step_scene_band_positions_and_widths():
    row = np.full(40, 10.0)
    row[15:25] = 16.0  # foreground: rise 10 -> 16 between x=14 and 15, fall 16 -> 10 between 24 and 25
    gt = np.tile(row, (3, 1))
    left, right = M.flank_bands(gt)
    assert left.shape == gt.shape and left.dtype == bool
    for y in range(3):
        assert _where(left[y]) == [9, 10, 11, 12, 13, 14]  # 6 px left of the foreground's left edge
        assert _where(right[y]) == [25, 26, 27, 28, 29, 30]  # 6 px right of its right edge


def test_width_rounding_threshold_and_cap():
    # rise of 4.5 -> width 5 (round half up); jump of exactly 2 is not an edge
    row = np.array([0.0] * 10 + [4.5] * 5 + [6.5] * 5)
    left, right = M.flank_bands(row[None])
    assert _where(left[0]) == [5, 6, 7, 8, 9] and not right.any()
    # a 100 px jump gives a 64 px band (capped), clipped by the image border
    row = np.array([1.0] * 80 + [101.0] * 10)
    left, _ = M.flank_bands(row[None])
    assert _where(left[0]) == list(range(16, 80))
    row = np.array([1.0] * 30 + [101.0] * 10)
    left, _ = M.flank_bands(row[None])
    assert _where(left[0]) == list(range(0, 30))


def test_band_stops_at_next_edge_and_at_invalid_gt():
    # two foreground strips; the left band of the second stops at the first strip's right edge
    row = np.array([5.0] * 6 + [30.0] * 2 + [5.0] * 3 + [40.0] * 4)
    left, right = M.flank_bands(row[None])
    assert _where(left[0]) == [0, 1, 2, 3, 4, 5, 8, 9, 10]  # 25 px band clipped by border / by edge 7|8
    assert _where(right[0]) == [8, 9, 10]  # fall at 7|8 (width 25) stops at the next edge 10|11
    valid = np.ones((1, row.size), bool)
    valid[0, 9] = False  # invalid GT is never in a band
    left, right = M.flank_bands(row[None], valid)
    assert 9 not in _where(left[0]) and 9 not in _where(right[0])


def test_flank_errors_ratio_and_shapes():
    row = np.full(40, 10.0)
    row[15:25] = 16.0
    gt = torch.tensor(np.tile(row, (2, 1)), dtype=torch.float32)[None, None]  # [1, 1, 2, 40]
    pred = gt.clone()
    pred[..., 9:15] = 16.0  # left band smeared to foreground: |e| = 6 > 3 px and > 5 %
    pred[..., 25] = 11.0  # one right-band pixel off by 1
    f = M.flank_errors(pred, gt)
    assert f["n_left"] == 12 and f["n_right"] == 12
    assert f["epe_left"] == pytest.approx(6.0) and f["d1_left"] == 1.0
    assert f["epe_right"] == pytest.approx(2 / 12) and f["d1_right"] == 0.0
    assert f["ratio_epe"] == pytest.approx(36.0)
    assert math.isnan(f["ratio_d1"])  # right D1 is 0: ratio undefined
    assert set(f) == {"epe_left", "epe_right", "d1_left", "d1_right", "ratio_epe", "ratio_d1",
                      "n_left", "n_right"}
    lb, rb = M.flank_bands(gt)
    assert lb.shape == (1, 1, 2, 40)
    f2 = M.flank_errors(pred[0, 0].numpy(), gt[0, 0].numpy())
    assert {k: v for k, v in f2.items() if k != "ratio_d1"} == {k: v for k, v in f.items() if k != "ratio_d1"}


def test_flat_scene_has_no_bands():
    f = M.flank_errors(np.zeros((4, 8)), np.full((4, 8), 3.0))
    assert f["n_left"] == 0 and f["n_right"] == 0 and math.isnan(f["epe_left"])
