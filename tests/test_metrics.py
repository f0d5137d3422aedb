"""Hand-computed cases for the per-pixel metrics, the masks, the KITTI completion and the protocols."""
import math

import numpy as np
import pytest
import torch

from pseudostereo import metrics as M


# ---------------------------------------------------------------------------------------------- core
def test_epe_hand_computed_and_mask():
    pred = np.array([[1.0, 2.0], [3.0, 4.0]])
    gt = np.ones((2, 2))
    assert M.epe(pred, gt, None) == pytest.approx(1.5)  # (0 + 1 + 2 + 3) / 4
    mask = np.array([[True, False], [False, True]])
    assert M.epe(pred, gt, mask) == pytest.approx(1.5)  # (0 + 3) / 2
    mask = np.array([[False, True], [False, False]])
    assert M.epe(pred, gt, mask) == pytest.approx(1.0)


def test_shapes_torch_numpy_and_batch_pooling():
    gt = torch.zeros(2, 1, 1, 4)
    pred = torch.zeros(2, 1, 1, 4)
    pred[0, 0, 0, 0] = 8.0  # image 0: one error of 8 px on 4 pixels; image 1: none
    mask = torch.ones(2, 1, 1, 4, dtype=torch.bool)
    mask[1, 0, 0, 2:] = False  # image 1 has 2 masked pixels
    # pooled over the 6 masked pixels, not the mean of per-image EPEs (2 and 0)
    assert M.epe(pred, gt, mask) == pytest.approx(8.0 / 6)
    assert M.epe(pred[0], gt[0], mask[0]) == pytest.approx(2.0)  # [1, H, W]
    assert M.epe(pred[0, 0].numpy(), gt[0, 0].numpy(), mask[0, 0].numpy()) == pytest.approx(2.0)  # [H, W]


def test_empty_mask_is_nan():
    z = np.zeros((3, 3))
    m = np.zeros((3, 3), bool)
    assert math.isnan(M.epe(z, z, m))
    assert math.isnan(M.d1(z, z, m))
    assert math.isnan(M.bad_pixel_rate(z, z, m, 3.0))


def test_bad_pixel_rate_is_strict():
    gt = np.zeros((1, 4))
    pred = np.array([[0.5, 1.0, 1.0001, 3.0]])
    assert M.bad_pixel_rate(pred, gt, None, 1.0) == pytest.approx(2 / 4)  # 1.0001 and 3.0
    assert M.bad_pixel_rate(pred, gt, None, 3.0) == 0.0  # |e| = 3 is not > 3
    assert M.bad_pixel_rate(pred, gt, None, 0.5) == pytest.approx(3 / 4)


def test_d1_five_percent_boundary():
    # gt 100: |e| = 5 is exactly 5 % (not an outlier), 5.25 is above; both are 3-px outliers.
    # gt 80: |e| = 3.5 is > 3 px but < 4 px = 5 %: a 3-px outlier, not a D1 outlier.
    # gt 40: |e| = 3.5 > 3 px and > 2 px = 5 %: outlier.  gt 10: |e| = 3 is not > 3 px.
    gt = np.array([[100.0, 100.0, 80.0, 40.0, 10.0]])
    pred = gt + np.array([[5.0, 5.25, -3.5, 3.5, 3.0]])
    m = np.ones_like(gt, bool)
    assert M.d1(pred, gt, m) == pytest.approx(2 / 5)
    assert M.bad_pixel_rate(pred, gt, m, 3.0) == pytest.approx(4 / 5)
    out = M.d1_outliers(np.abs(pred - gt), gt)
    assert out.tolist() == [[False, True, False, True, False]]


def test_bad_input_names_argument():
    with pytest.raises(ValueError, match="pred and gt"):
        M.epe(np.zeros((2, 2)), np.zeros((2, 3)), None)
    with pytest.raises(ValueError, match="mask"):
        M.epe(np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)))  # not bool
    with pytest.raises(ValueError, match="pred must have shape"):
        M.epe(np.zeros((2, 2, 2)), np.zeros((2, 2)), None)
    with pytest.raises(ValueError, match="gt is not finite"):
        M.epe(np.zeros((1, 2)), np.array([[np.nan, 1.0]]), np.ones((1, 2), bool))
    with pytest.raises(ValueError, match="threshold"):
        M.bad_pixel_rate(np.zeros((1, 2)), np.zeros((1, 2)), None, -1)


def test_error_counts_sum():
    gt = np.full((1, 4), 50.0)
    pred = gt + np.array([[0.0, 1.5, 2.5, 10.0]])
    c = M.error_counts(pred, gt, None, thresholds=(1, 2, 3))
    assert c.n == 4 and c.abs_err_sum == pytest.approx(14.0)
    assert c.bad == {1.0: 3, 2.0: 2, 3.0: 1} and c.d1 == 1


# ---------------------------------------------------------------------------------------------- masks
def test_masks_noc_occ_bg_fg():
    valid = np.array([[True, True, True, False]])
    noc = np.array([[True, False, True, False]])
    obj = np.array([[0, 0, 2, 1]])
    assert M.occluded_mask(valid, noc).tolist() == [[False, True, False, False]]
    assert M.background_mask(valid, obj).tolist() == [[True, True, False, False]]
    assert M.foreground_mask(valid, obj).tolist() == [[False, False, True, False]]
    s = {"valid": torch.from_numpy(valid)[None], "noc": torch.from_numpy(noc)[None],
         "obj_map": torch.from_numpy(obj)[None]}
    assert M.region_mask(s, "occ").shape == (1, 1, 4)
    assert M.region_mask(s, "fg")[0].tolist() == [[False, False, True, False]]
    with pytest.raises(ValueError, match="obj_map"):
        M.region_mask({"valid": s["valid"]}, "bg")


# ---------------------------------------------------------------------------------------------- completion
def test_completion_row_interior_leading_trailing():
    d = np.array([[-1, 2, -1, -1, 5, -1, 3, -1, -1]], float)
    # leading run <- 2; interior runs <- min(2, 5) = 2 and min(5, 3) = 3; trailing run <- 3
    assert M.kitti_complete(d).tolist() == [[2, 2, 2, 2, 5, 3, 3, 3, 3]]


def test_completion_with_explicit_valid_and_zero_estimates():
    d = np.array([[0.0, 7.0, 0.0, 4.0]])
    v = np.array([[False, True, False, True]])
    assert M.kitti_complete(d, v).tolist() == [[7, 7, 4, 4]]
    # a valid estimate of exactly 0 stays 0 (the devkit's test is d >= 0)
    assert M.kitti_complete(np.array([[0.0, -1.0, 6.0]])).tolist() == [[0, 0, 6]]


def test_completion_empty_rows_devkit_rule():
    d = np.full((5, 3), -1.0)
    d[1] = [1, -1, 3]
    d[3] = [-1, 4, -1]
    out = M.kitti_complete(d)
    assert out[1].tolist() == [1, 1, 3]
    assert out[3].tolist() == [4, 4, 4]
    assert out[0].tolist() == out[1].tolist()  # above the first row with estimates: copied down
    assert out[4].tolist() == out[3].tolist()  # below the last: copied up
    assert out[2].tolist() == [-1, -1, -1]  # between them: the devkit leaves its invalid marker
    assert (M.kitti_complete(np.full((2, 2), -1.0)) == -1).all()


# ---------------------------------------------------------------------------------------------- protocols
def _sample(gt, valid, noc=None, obj=None, name="x"):
    s = {"disp": torch.tensor(gt, dtype=torch.float32)[None], "valid": torch.tensor(valid)[None],
         "meta": {"name": name}}
    if noc is not None:
        s["noc"] = torch.tensor(noc)[None]
    if obj is not None:
        s["obj_map"] = torch.tensor(obj, dtype=torch.int64)[None]
    return s


def _two_image_set():
    """Image A: 10 GT pixels, 1 outlier (10 %). Image B: 90 GT pixels, no outlier."""
    gt_a = np.full((1, 10), 20.0)
    pred_a = gt_a.copy()
    pred_a[0, 0] = 30.0
    gt_b = np.full((3, 30), 20.0)
    return [(pred_a, _sample(gt_a, np.ones_like(gt_a, bool), np.ones_like(gt_a, bool), name="a")),
            (gt_b.copy(), _sample(gt_b, np.ones_like(gt_b, bool), np.ones_like(gt_b, bool), name="b"))]


def test_kitti2015_pixel_weighted_vs_kitti2012_per_image():
    p15, p12 = M.Kitti2015Protocol(), M.Kitti2012Protocol()
    for pred, s in _two_image_set():
        p15.add(pred, s)
        p12.add(pred, s)
    r15, r12 = p15.result(), p12.result()
    assert r15["groups"]["All"]["D1-all"] == pytest.approx(1.0)  # 1 / 100 pixels
    assert r15["groups"]["Noc"]["D1-all"] == pytest.approx(1.0)
    assert r12["groups"]["All"]["Out-All@3px"] == pytest.approx(5.0)  # (10 % + 0 %) / 2 images
    assert r12["groups"]["Noc"]["Avg-Noc"] == pytest.approx((10 / 10 + 0) / 2)
    assert r15["groups"]["All"]["EPE"] == pytest.approx(10 / 100)
    assert "D1-bg" not in r15["groups"]["All"]  # no obj_map: not invented


def test_kitti2015_bg_fg_noc_density_and_completion():
    gt = np.array([[10.0, 10.0, 40.0, 40.0, 10.0, 10.0]])
    valid = np.ones_like(gt, bool)
    noc = np.array([[True, True, True, True, False, True]])
    obj = np.array([[0, 0, 1, 1, 0, 0]])
    pred = np.array([[10.0, 0.0, 40.0, 40.0, 0.0, 10.0]])
    pv = np.array([[True, False, True, True, False, True]])  # pixels 1 and 4 have no estimate
    p = M.Kitti2015Protocol()
    p.add(pred, _sample(gt, valid, noc, obj), pred_valid=pv)
    g = p.result()["groups"]
    # completion: pixel 1 <- min(10, 40) = 10 (right), pixel 4 <- min(40, 10) = 10 (right): no outliers
    assert g["All"]["D1-all"] == 0.0 and g["All"]["Density"] == pytest.approx(100 * 4 / 6)
    assert g["Noc"]["n_pixels"] == 5 and g["Noc"]["Density"] == pytest.approx(100 * 4 / 5)
    pred2 = np.array([[10.0, 10.0, 30.0, 40.0, 10.0, 20.0]])  # fg outlier at 2, bg outlier at 5
    p = M.Kitti2015Protocol()
    p.add(pred2, _sample(gt, valid, noc, obj))
    g = p.result()["groups"]
    assert g["All"]["D1-fg"] == pytest.approx(50.0) and g["All"]["D1-bg"] == pytest.approx(25.0)
    assert g["All"]["D1-all"] == pytest.approx(100 * 2 / 6)
    assert g["Noc"]["D1-bg"] == pytest.approx(100 / 3)  # bg noc pixels 0, 1, 5


def test_dense_protocol_max_disp_noc_occ():
    gt = np.array([[10.0, 10.0, 200.0, 10.0]])
    pred = np.array([[10.0, 12.5, 100.0, 14.0]])
    noc = np.array([[True, True, True, False]])
    p = M.build_protocol("sceneflow")  # d_gt < 192
    p.add(pred, _sample(gt, np.ones_like(gt, bool), noc))
    g = p.result()["groups"]
    assert g["All"]["n_pixels"] == 3 and g["All"]["EPE"] == pytest.approx((0 + 2.5 + 4) / 3)
    assert g["All"]["1px"] == pytest.approx(200 / 3) and g["All"]["3px"] == pytest.approx(100 / 3)
    assert g["Noc"]["EPE"] == pytest.approx(1.25) and g["Occ"]["EPE"] == pytest.approx(4.0)
    assert "192" in p.result()["rule"]


def test_middlebury_per_image_average():
    gt1 = np.full((1, 4), 10.0)
    pred1 = gt1 + np.array([[0.0, 0.75, 1.5, 5.0]])
    gt2 = np.full((1, 2), 10.0)
    p = M.MiddleburyProtocol()
    p.add(pred1, _sample(gt1, np.ones((1, 4), bool), np.array([[True, True, True, False]])))
    p.add(gt2.copy(), _sample(gt2, np.ones((1, 2), bool), np.ones((1, 2), bool)))
    g = p.result()["groups"]
    assert g["all"]["bad-0.5"] == pytest.approx((75 + 0) / 2)
    assert g["all"]["bad-4.0"] == pytest.approx((25 + 0) / 2)
    assert g["nonocc"]["bad-1.0"] == pytest.approx((100 / 3 + 0) / 2)
    assert g["all"]["avgerr"] == pytest.approx((7.25 / 4 + 0) / 2)


def test_protocol_rejects_wrong_size_and_unknown_dataset():
    p = M.Kitti2015Protocol()
    with pytest.raises(ValueError, match="pred has shape"):
        p.add(np.zeros((2, 2)), _sample(np.zeros((2, 3)), np.ones((2, 3), bool)))
    with pytest.raises(ValueError, match="dataset must be one of"):
        M.build_protocol("kitti2030")


def test_kitti_noc_only_samples_score_noc_group_only():
    gt = np.full((1, 4), 20.0)
    s = _sample(gt, np.ones_like(gt, bool), np.ones_like(gt, bool))
    s["meta"]["gt"] = "noc"  # a KITTI loader with gt="noc": disp / valid come from the noc map
    for proto in (M.Kitti2015Protocol(), M.Kitti2012Protocol()):
        proto.add(gt + 4.0, s)
        assert list(proto.result()["groups"]) == ["Noc"]


def test_middlebury_disc_group():
    gt = np.full((1, 4), 10.0)
    s = _sample(gt, np.ones((1, 4), bool), np.ones((1, 4), bool))
    s["disc"] = torch.tensor([[[True, True, False, False]]])
    p = M.MiddleburyProtocol()
    p.add(gt + np.array([[3.0, 0.0, 3.0, 3.0]]), s)
    g = p.result()["groups"]
    assert g["disc"]["bad-2.0"] == pytest.approx(50.0) and g["all"]["bad-2.0"] == pytest.approx(75.0)


def test_d1_boundary_decided_in_float32_like_the_devkit():
    # |e| / d_gt exactly 5 % (4 / 80 and 6 / 120 are 0.05f in float32): not an outlier, though |e| > 3 px;
    # one quantisation step (1/256 px) more is an outlier
    gt = np.array([[80.0, 120.0]])
    pred = np.array([[84.0, 126.0]])  # 6 / 120 = 0.05f as well
    assert M.d1(pred, gt, None) == 0.0
    assert M.d1(pred + 1 / 256, gt, None) == 1.0
