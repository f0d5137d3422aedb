"""Loaders on the real samples in ../shared/data (known sizes, valid fractions, photometric sanity)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from pseudostereo.data import build_dataset

SHARED = Path(os.environ.get("PSEUDOSTEREO_SHARED_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))
pytestmark = pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/data is not present")


def _photo_err(s, scale):
    """Mean |left - warp(right, scale * disp)| over valid GT pixels (bilinear, sample at x - d)."""
    left, right, disp, valid = s["left"], s["right"], s["disp"] * scale, s["valid"][0]
    _, h, w = left.shape
    xs = torch.arange(w, dtype=torch.float32).expand(h, w) - disp[0]
    ys = torch.arange(h, dtype=torch.float32)[:, None].expand(h, w)
    grid = torch.stack([xs / (w - 1) * 2 - 1, ys / (h - 1) * 2 - 1], -1)[None]
    warped = F.grid_sample(right[None], grid, align_corners=True)[0]
    inside = valid & (xs >= 0)
    return (warped - left).abs().mean(0)[inside].mean().item()


def _gt_is_right(s):
    e = _photo_err(s, 1.0)
    assert e < _photo_err(s, 0.9) and e < _photo_err(s, 1.1), s["meta"]["name"]


def test_kitti2015_real():
    root = SHARED / "kitti2015"
    occ = build_dataset("kitti2015", root=root)
    assert occ.names() == ["000000_10", "000001_10"]
    s = occ[1]
    assert s["left"].shape == (3, 375, 1242) and "noc" in s  # frame 1 has both maps
    assert "noc" not in occ[0]
    frac = s["valid"].float().mean().item()
    assert 0.15 < frac < 0.5
    assert s["noc"].sum() <= s["valid"].sum() and s["noc"].float().mean() > 0.9 * frac
    _gt_is_right(s)
    noc = build_dataset("kitti2015", root=root, gt="noc")
    assert noc.names() == [f"{i:06d}_10" for i in range(1, 6)]
    assert len(build_dataset("kitti2015", root=root, gt=None)) == 6


def test_kitti2012_real():
    ds = build_dataset("kitti2012", root=SHARED / "kitti2012")
    assert ds.names() == ["000000_10", "000001_10", "000070_10"]
    s = ds[2]
    assert s["left"].shape[1:] == s["disp"].shape[1:] and abs(s["left"].shape[2] - 1241) <= 1
    assert 0.15 < s["valid"].float().mean() < 0.5 and "noc" in s
    _gt_is_right(s)
    grey = build_dataset("kitti2012", root=SHARED / "kitti2012", color=False)
    assert grey.names() == ["000070_10"]


def test_sceneflow_real():
    ds = build_dataset("sceneflow", root=SHARED / "sceneflow")
    assert len(ds) == 2 and len(build_dataset("sceneflow", root=SHARED / "sceneflow", split="testing")) == 2
    s = ds[0]
    assert s["left"].shape == (3, 540, 960) and s["valid"].all() and s["disp"].min() > 0
    _gt_is_right(s)


@pytest.mark.parametrize("scene,size,scale", [("tsukuba", (288, 384), 16), ("venus", (383, 434), 8),
                                              ("teddy", (375, 450), 4), ("cones", (375, 450), 4)])
def test_middlebury_v2_real(scene, size, scale):
    s = build_dataset("middlebury", root=SHARED / "middlebury_v2", scenes=[scene])[0]
    assert tuple(s["left"].shape[1:]) == size and s["meta"]["scale"] == scale
    assert 0.75 < s["valid"].float().mean() <= 1 and s["noc"].sum() < s["valid"].sum()
    assert s["disp"].max() <= s["meta"]["ndisp"] + 1  # venus reaches 19.125 with 19 levels
    _gt_is_right(s)
