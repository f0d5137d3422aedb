"""Colour maps, the devkit error map, overlays and panels: known colours and PNG output."""
import cv2
import numpy as np
import pytest
import torch

from pseudostereo import vis


def test_kitti_colormap_known_colours():
    d = np.array([[0.0, 114.0, 500.0, 1000.0, -1.0]])
    c = vis.kitti_colormap(d, max_disp=1000.0)
    assert c.shape == (1, 5, 3) and c.dtype == np.uint8
    assert c[0, 0].tolist() == [0, 0, 0]  # first knot: black
    assert c[0, 1].tolist() == [0, 0, 255]  # 114 / 1000 = end of the first bin: second knot (blue)
    assert np.abs(c[0, 2].astype(int) - 127).max() <= 1  # half-way between magenta and green
    assert c[0, 3].tolist() == [255, 255, 255]  # the maximum: white
    assert c[0, 4].tolist() == [0, 0, 0]  # invalid: black
    # default scale = the map's maximum
    assert vis.kitti_colormap(torch.tensor([[[0.0, 7.0]]]))[0, 1].tolist() == [255, 255, 255]


def test_perceptual_colormap_invalid_black_and_monotone_brightness():
    d = np.linspace(0, 64, 9)[None]
    valid = np.ones_like(d, bool)
    valid[0, 4] = False
    c = vis.perceptual_colormap(d, 64.0, valid)
    assert c[0, 4].tolist() == [0, 0, 0]
    lum = c[0, [0, 2, 6, 8]].astype(float) @ np.array([0.299, 0.587, 0.114])
    assert (np.diff(lum) > 0).all()
    with pytest.raises(ValueError, match="cmap"):
        vis.colorize(d, cmap="jet")


def test_error_map_tiers_occlusion_and_no_gt():
    gt = np.array([[100.0, 100.0, 100.0, 0.0, 40.0]])
    pred = gt + np.array([[0.0, 6.0, 6.0, 9.0, 100.0]])
    valid = gt > 0
    noc = np.array([[True, True, False, True, True]])
    e = vis.error_map(pred, gt, valid, noc, dilate=False)
    assert e[0, 0].tolist() == [49, 54, 149]  # no error: the coldest tier
    assert e[0, 1].tolist() == [254, 224, 144]  # min(6/3, 20*6/100) = 1.2: tier [1, 2)
    assert e[0, 2].tolist() == [127, 112, 72]  # the same error, occluded: half intensity
    assert e[0, 3].tolist() == [0, 0, 0]  # no GT
    assert e[0, 4].tolist() == [165, 0, 38]  # min(33.3, 50) >= 16: the hottest tier


def test_error_map_devkit_dilation():
    gt = np.zeros((5, 5))
    gt[2, 2] = 10.0  # one interior GT pixel paints its 3x3 block
    gt[0, 4] = 10.0  # a border pixel is not painted by the devkit's loop
    e = vis.error_map(gt.copy(), gt)
    painted = e.any(axis=2)
    assert painted.sum() == 9 and painted[1:4, 1:4].all() and not painted[0, 4]


def test_overlay_and_flank_overlay():
    img = torch.zeros(3, 2, 2)
    m = torch.tensor([[True, False], [False, False]])
    o = vis.overlay_mask(img, m, (255, 0, 0), 0.5)
    assert o[0, 0].tolist() == [128, 0, 0] and o[1, 1].tolist() == [0, 0, 0]
    with pytest.raises(ValueError, match="alpha"):
        vis.overlay_mask(img, m, alpha=2.0)
    row = np.full(20, 5.0)
    row[10:] = 12.0  # rise of 7 px at 9|10: left band 3..9
    f = vis.flank_overlay(np.zeros((3, 1, 20), np.float32), row[None], alpha=1.0)
    assert f[0, 9].tolist() == [230, 30, 30] and f[0, 2].tolist() == [0, 0, 0]


def test_panel_layout_and_png_round_trip(tmp_path):
    h, w = 8, 40
    left = torch.rand(3, h, w)
    gt = torch.full((1, h, w), 10.0)
    pred = gt + 1.0
    p = vis.panel(left, pred, gt)
    assert p.shape == (4 * h, w, 3)  # wide image: stacked vertically, 4 tiles
    p2 = vis.panel(left[:, :, :8], pred[..., :8], layout="auto")
    assert p2.shape == (h, 2 * 8, 3)
    path = vis.save_panel(tmp_path / "sub" / "panel.png", left, pred, gt, labels=False)
    back = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    assert (back == vis.panel(left, pred, gt, labels=False)).all()
    assert (back[:h] == vis.image_to_uint8(left)).all()
    with pytest.raises(ValueError, match="pred has shape"):
        vis.panel(left, pred[..., :5])


def test_panel_pred_valid_blacks_out_missing_estimates():
    h, w = 4, 20
    left = torch.rand(3, h, w)
    pred = torch.full((1, h, w), 10.0)
    pv = torch.ones(1, h, w, dtype=torch.bool)
    pv[..., :5] = False
    p = vis.panel(left, pred, labels=False, layout="vertical", pred_valid=pv, max_disp=20.0)
    tile = p[h : 2 * h]
    assert (tile[:, :5] == 0).all() and (tile[:, 5:] > 0).any()
