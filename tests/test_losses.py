"""Losses and occlusion masks: hand-computed values, and semantics on synthetic scenes with exact GT."""
from __future__ import annotations

import math
import warnings

import pytest
import torch

from pseudostereo import losses, render
from pseudostereo.occlusion import erode_keep, occlusion_mask, occlusion_scores, slanted_region

warnings.filterwarnings("ignore", message=".*pure-PyTorch reference render.*")


@pytest.fixture(scope="module")
def scenes():
    from pseudostereo.data.synthetic import SyntheticStereo

    # camera differences off: the two views then agree exactly on visible surfaces (up to 8-bit rounding)
    ds = SyntheticStereo(n=4, seed=7, size=(96, 192), camera=False)
    return [ds[i] for i in range(len(ds))]


def _iou_occluded(keep, gt_keep):
    a, b = ~keep, ~gt_keep
    return float((a & b).sum()) / max(float((a | b).sum()), 1.0)


# ---------------------------------------------------------------------------------------------- warp


def test_warp_ramp_exact_and_inside():
    w = 10
    img = torch.arange(w, dtype=torch.float64).view(1, 1, 1, w).expand(1, 2, 3, w).contiguous()
    d = torch.full((1, 1, 3, w), 2.5, dtype=torch.float64)
    out, inside = losses.warp(img, d, -1)  # sample at x - 2.5
    x = torch.arange(w, dtype=torch.float64)
    assert torch.allclose(out[0, 0, 0, 3:], x[3:] - 2.5)
    assert inside[0, 0, 0].tolist() == [False] * 3 + [True] * 7
    assert torch.all(out[0, :, :, :3] == 0)  # border value of column 0
    out, inside = losses.warp(img, d, +1)  # sample at x + 2.5
    assert torch.allclose(out[0, 0, 0, :7], x[:7] + 2.5)
    assert inside[0, 0, 0].tolist() == [True] * 7 + [False] * 3
    assert torch.all(out[0, :, :, 7:] == w - 1)


def test_warp_right_border_and_per_sample_sign():
    img = torch.rand(2, 3, 4, 6)
    d = torch.zeros(2, 1, 4, 6)
    out, inside = losses.warp(img, d, torch.tensor([1.0, -1.0]))
    assert torch.allclose(out, img) and inside.all()
    d = torch.ones(2, 1, 4, 6)
    out, _ = losses.warp(img, d, torch.tensor([1.0, -1.0]))
    assert torch.allclose(out[0, :, :, :5], img[0, :, :, 1:])
    assert torch.allclose(out[1, :, :, 1:], img[1, :, :, :5])


def test_warp_gradient_wrt_disparity():
    w = 8
    img = (0.5 * torch.arange(w, dtype=torch.float64)).view(1, 1, 1, w).expand(1, 1, 2, w).contiguous()
    d = torch.full((1, 1, 2, w), 1.25, dtype=torch.float64, requires_grad=True)
    out, inside = losses.warp(img, d, -1)
    (out * inside).sum().backward()
    # d out / d d = -slope = -0.5 wherever the sample is inside
    assert torch.allclose(d.grad[inside], torch.full_like(d.grad[inside], -0.5))


def test_warp_bad_input_names_argument():
    with pytest.raises(ValueError, match="disparity"):
        losses.warp(torch.rand(1, 3, 4, 4), torch.rand(1, 2, 4, 4), -1)
    with pytest.raises(ValueError, match="sign"):
        losses.warp(torch.rand(2, 3, 4, 4), torch.rand(2, 1, 4, 4), torch.ones(3))


# ------------------------------------------------------------------------------------- SSIM and pe


def test_ssim_identical_is_one():
    a = torch.rand(2, 3, 8, 9, dtype=torch.float64)
    assert torch.allclose(losses.ssim(a, a), torch.ones_like(a))
    assert torch.allclose(losses.photometric_error(a, a), torch.zeros(2, 1, 8, 9, dtype=torch.float64))


def test_ssim_and_pe_on_constant_images_by_hand():
    a = torch.full((1, 3, 5, 5), 0.2, dtype=torch.float64)
    b = torch.full((1, 3, 5, 5), 0.4, dtype=torch.float64)
    c1, c2 = 0.01**2, 0.03**2
    expect_ssim = (2 * 0.2 * 0.4 + c1) * c2 / ((0.04 + 0.16 + c1) * c2)
    assert torch.allclose(losses.ssim(a, b), torch.full_like(a, expect_ssim))
    expect_pe = 0.85 * (1 - expect_ssim) / 2 + 0.15 * 0.2
    assert torch.allclose(losses.photometric_error(a, b, 0.85), torch.full((1, 1, 5, 5), expect_pe, dtype=torch.float64))
    # alpha = 0: pure L1
    assert torch.allclose(losses.photometric_error(a, b, 0.0), torch.full((1, 1, 5, 5), 0.2, dtype=torch.float64))


def test_ssim_hand_computed_window():
    # 3x3 image, centre pixel: window = whole image (no padding involved)
    a = torch.tensor([[0.0, 1.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 0.0]], dtype=torch.float64)
    b = torch.ones(3, 3, dtype=torch.float64) * 0.5
    s = losses.ssim(a.view(1, 1, 3, 3), b.view(1, 1, 3, 3))[0, 0, 1, 1]
    mu_a, mu_b = a.mean(), 0.5
    var_a = (a * a).mean() - mu_a**2
    c1, c2 = 0.01**2, 0.03**2
    expect = (2 * mu_a * mu_b + c1) * c2 / ((mu_a**2 + mu_b**2 + c1) * (var_a + c2))
    assert math.isclose(float(s), float(expect), rel_tol=1e-12)


def test_masked_mean_denominators():
    e = torch.tensor([1.0, 2.0, 3.0, 4.0]).view(1, 1, 2, 2)
    k = torch.tensor([True, False, True, False]).view(1, 1, 2, 2)
    assert float(losses.masked_mean(e, k, "kept")) == pytest.approx(2.0)
    assert float(losses.masked_mean(e, k, "all")) == pytest.approx(1.0)
    assert float(losses.masked_mean(e, None)) == pytest.approx(2.5)
    assert float(losses.masked_mean(e, torch.zeros_like(k))) == 0.0
    with pytest.raises(ValueError, match="denominator"):
        losses.masked_mean(e, k, "some")


# ------------------------------------------------------------------------------------ smoothness


def test_smoothness_by_hand():
    d = torch.tensor([1.0, 2.0, 3.0]).view(1, 1, 1, 3)  # mean 2 -> D* = [0.5, 1, 1.5]
    img = torch.tensor([0.0, 0.0, 1.0]).view(1, 1, 1, 3).expand(1, 3, 1, 3)
    # x-gradients |0.5|, |0.5| with weights exp(0), exp(-1); no y-gradients (H = 1)
    expect = (0.5 * 1 + 0.5 * math.exp(-1)) / 2
    assert float(losses.smoothness_loss(d, img)) == pytest.approx(expect, rel=1e-6)
    # scale invariance of the mean normalisation
    assert float(losses.smoothness_loss(10 * d, img)) == pytest.approx(expect, rel=1e-5)
    assert float(losses.smoothness_loss(torch.full((1, 1, 4, 4), 3.0), torch.rand(1, 3, 4, 4))) == pytest.approx(0.0, abs=1e-7)


def test_smoothness_ramp():
    f = losses.smoothness_weight
    assert f(0) == pytest.approx(0.001)
    assert f(5000) == pytest.approx(0.125)
    assert f(10_000) == pytest.approx(0.5)
    assert f(50_000) == pytest.approx(0.5)
    assert f(100) == pytest.approx(0.001)  # 0.5 * 1e-4 < 0.001: the clip
    assert f(5000, shape="linear") == pytest.approx(0.001 + 0.499 * 0.5)
    assert f(20_000, shape="linear") == pytest.approx(0.5)
    assert f(3, shape="constant") == 0.5
    with pytest.raises(ValueError, match="ramp"):
        f(3, shape="cubic")


# ------------------------------------------------------------ semantics on synthetic scenes (exact GT)


def test_warp_with_gt_reconstructs_both_views(scenes):
    for s in scenes:
        left, right = s["left"][None], s["right"][None]
        dl, dr = s["disp"][None], s["disp_right"][None]
        # eroded: 3x3 SSIM windows that straddle an occlusion boundary see unmatched pixels
        noc_l, noc_r = erode_keep(s["noc"][None]), erode_keep(s["noc_right"][None])
        # L branch: the left view from the real right view sampled at x - D^L
        wl, _ = losses.warp(right, dl, -1)
        pe_l = losses.photometric_error(left, wl)
        # R branch: the right view from the real left view sampled at x + D^R
        wr, _ = losses.warp(left, dr, +1)
        pe_r = losses.photometric_error(right, wr)
        good_l, good_r = float(pe_l[noc_l].mean()), float(pe_r[noc_r].mean())
        assert good_l < 0.015 and good_r < 0.015, (good_l, good_r)
        # a wrong scale is clearly worse, and so is the wrong sign
        assert float(losses.photometric_error(left, losses.warp(right, 1.05 * dl, -1)[0])[noc_l].mean()) > 1.5 * good_l
        assert float(losses.photometric_error(right, losses.warp(left, 0.95 * dr, +1)[0])[noc_r].mean()) > 1.5 * good_r
        assert float(losses.photometric_error(left, losses.warp(right, dl, +1)[0])[noc_l].mean()) > 3 * good_l


def test_occlusion_from_gt_matches_exact_occlusion_each_branch(scenes):
    for test in ("strict", "tolerant"):
        for s in scenes:
            kl = occlusion_mask(s["disp"][None], +1.0, test=test, erode=False)
            kr = occlusion_mask(s["disp_right"][None], -1.0, test=test, erode=False)
            iou_l = _iou_occluded(kl, s["noc"][None])
            iou_r = _iou_occluded(kr, s["noc_right"][None])
            assert iou_l > 0.7 and iou_r > 0.7, (test, iou_l, iou_r)
            # a sign error in a direction must fail
            wrong_l = _iou_occluded(occlusion_mask(s["disp"][None], -1.0, test=test, erode=False), s["noc"][None])
            wrong_r = _iou_occluded(occlusion_mask(s["disp_right"][None], +1.0, test=test, erode=False), s["noc_right"][None])
            assert wrong_l < 0.5 * iou_l and wrong_r < 0.5 * iou_r


def test_occluded_side_is_left_of_occluders_in_left_view():
    # background d=2 with a foreground block d=6 at columns 10..19: the left view's occlusion lies left of it
    d = torch.full((1, 1, 1, 40), 2.0)
    d[..., 10:20] = 6.0
    keep = occlusion_mask(d, +1.0, test="tolerant", erode=False)[0, 0, 0]
    occluded = (~keep).nonzero().flatten().tolist()
    assert occluded == [0, 1, 6, 7, 8, 9]  # 0, 1: leave the image; 6..9: hidden behind the block
    keep_r = occlusion_mask(d, -1.0, test="tolerant", erode=False)[0, 0, 0]
    assert (~keep_r).nonzero().flatten().tolist() == [20, 21, 22, 23, 38, 39]


def test_strict_marks_slanted_collisions_tolerant_does_not():
    # one slanted surface compressed in the other view: d rises 0.3 px per px
    d = (5.0 + 0.3 * torch.arange(40.0)).view(1, 1, 1, 40)
    strict = occlusion_mask(d, +1.0, test="strict", erode=False)
    tolerant = occlusion_mask(d, +1.0, test="tolerant", erode=False)
    inside = (torch.arange(40.0) - d[0, 0, 0] >= -0.5)
    assert (~strict[0, 0, 0] & inside).sum() > 5  # collisions called occlusions
    assert (~tolerant[0, 0, 0] & inside).sum() == 0


def test_erosion_grows_occlusion_not_border():
    keep = torch.ones(1, 1, 5, 7, dtype=torch.bool)
    keep[0, 0, 2, 3] = False
    er = erode_keep(keep)
    assert (~er).sum() == 9 and not er[0, 0, 1:4, 2:5].any()
    assert erode_keep(torch.ones(1, 1, 3, 3, dtype=torch.bool)).all()


def test_occlusion_scores_counts():
    keep = torch.tensor([True, False, False, True]).view(1, 1, 1, 4)
    gt = torch.tensor([True, False, True, False]).view(1, 1, 1, 4)
    valid = torch.ones_like(keep)
    c = occlusion_scores(keep, gt, valid, slanted=torch.tensor([False, False, True, False]).view(1, 1, 1, 4))
    assert (c["tp"], c["fp"], c["fn"], c["valid"], c["slanted"], c["slanted_fp"]) == (1, 1, 1, 4, 1, 1)
    sl = slanted_region(torch.tensor([1.0, 1.1, 1.2, 5.0]).view(1, 1, 1, 4), valid)
    assert sl[0, 0, 0].tolist() == [True, True, True, False]


def test_pseudo_view_from_gt_matches_true_other_view(scenes):
    for s in scenes:
        left, right = s["left"][None], s["right"][None]
        # P^L = render(I^L, D^L, +1) is a synthetic right view: equal to I^R where the right view is visible
        # in the left one and a source landed (before hole filling)
        out = render(left, s["disp"][None], 1.0, 0)
        vis = s["noc_right"][None] & ~out.hole
        err = (out.image - right).abs().mean(1, keepdim=True)[vis]
        assert float(err.mean()) < 0.03
        # the rendered disparity is the right view's disparity there (up to the rounding of the target
        # column: a source lands within 0.5 px of its exact position, on slanted surfaces that is a change)
        derr = (out.disparity - s["disp_right"][None]).abs()[vis]
        assert float(derr.median()) < 0.05 and float(derr.mean()) < 0.25
        # the mirror case: render(I^R, D^R, -1) is a synthetic left view
        out_r = render(right, s["disp_right"][None], -1.0, 0)
        vis_l = s["noc"][None] & ~out_r.hole
        assert float((out_r.image - left).abs().mean(1, keepdim=True)[vis_l].mean()) < 0.03
        # and a wrong direction does not match
        out_w = render(left, s["disp"][None], -1.0, 0)
        assert float((out_w.image - right).abs().mean(1, keepdim=True)[vis].mean()) > 2 * float(err.mean())
