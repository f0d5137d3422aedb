"""The synthetic scenes' ground truth is exact: photometric consistency, occlusion masks, determinism."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from pseudostereo.data import build_dataset
from pseudostereo.data.occlusion import occlusion_disagreement
from pseudostereo.data.synthetic import (
    Scene, Surface, SyntheticConfig, SyntheticStereo, _atlas, _texture_params, generate_sample, render_scene,
)

KEYS = {"left", "right", "disp", "valid", "noc", "disp_right", "valid_right", "noc_right", "obj_map",
        "obj_map_right", "meta"}


def _warp(src: torch.Tensor, disp: torch.Tensor, sign: float) -> torch.Tensor:
    """Sample src [3, H, W] bilinearly at column x + sign * disp (disp [1, H, W])."""
    _, h, w = src.shape
    xs = torch.arange(w, dtype=torch.float32).expand(h, w) + sign * disp[0]
    ys = torch.arange(h, dtype=torch.float32)[:, None].expand(h, w)
    grid = torch.stack([xs / (w - 1) * 2 - 1, ys / (h - 1) * 2 - 1], -1)[None]
    return F.grid_sample(src[None], grid, align_corners=True)[0]


def test_sample_keys_shapes_ranges():
    ds = build_dataset("synthetic", n=3, seed=7, size=(64, 128))
    assert len(ds) == 3
    s = ds[2]
    assert set(s) == KEYS
    for k in ("left", "right"):
        assert s[k].shape == (3, 64, 128) and s[k].dtype == torch.float32
        assert 0 <= s[k].min() and s[k].max() <= 1
    for k in ("disp", "disp_right"):
        assert s[k].shape == (1, 64, 128) and s[k].dtype == torch.float32
        assert s[k].min() >= 1.0 - 1e-4 and s[k].max() <= 128 / 4 + 1e-3
    for k in ("valid", "noc", "valid_right", "noc_right"):
        assert s[k].shape == (1, 64, 128) and s[k].dtype == torch.bool
    assert s["valid"].all() and s["obj_map"].dtype == torch.int64 and s["obj_map"].min() >= 0
    assert s["meta"] == {"dataset": "synthetic", "name": "synthetic_s7_000002", "size": (64, 128), "seed": 7,
                         "index": 2, "num_objects": s["meta"]["num_objects"]}
    with pytest.raises(IndexError):
        ds[3]


def test_deterministic_for_seed_and_index():
    a = generate_sample(3, 5, SyntheticConfig(size=(48, 96)))
    b = generate_sample(3, 5, SyntheticConfig(size=(48, 96)))
    c = generate_sample(3, 6, SyntheticConfig(size=(48, 96)))
    for k in KEYS - {"meta"}:
        assert torch.equal(a[k], b[k]), k
    assert not torch.equal(a["left"], c["left"])


def test_config_errors():
    with pytest.raises(ValueError, match="size"):
        SyntheticConfig(size=(4, 4))
    with pytest.raises(ValueError, match="min_disp"):
        SyntheticConfig(size=(32, 64), min_disp=20)
    with pytest.raises(TypeError, match="bogus"):
        SyntheticStereo(n=2, bogus=1)
    with pytest.raises(ValueError, match="n must be"):
        SyntheticStereo(n=0)
    with pytest.raises(ValueError, match="takes no root"):
        build_dataset("synthetic", root="/tmp")


def test_max_disp_follows_size():
    assert SyntheticConfig(size=(100, 400)).disp_max == 100
    assert SyntheticConfig(size=(100, 400), max_disp=60).disp_max == 60


def _photometric(s, view):
    if view == "left":
        est, ref, mask = _warp(s["right"], s["disp"], -1.0), s["left"], s["noc"][0]
        disp = s["disp"]
    else:
        est, ref, mask = _warp(s["left"], s["disp_right"], +1.0), s["right"], s["noc_right"][0]
        disp = s["disp_right"]
    errs = {}
    for f in (1.0, 0.95, 1.05):
        src = s["right"] if view == "left" else s["left"]
        w = _warp(src, disp * f, -1.0 if view == "left" else 1.0)
        errs[f] = (w - ref).abs().mean(0)[mask].mean().item()
    return errs


@pytest.mark.parametrize("view", ["left", "right"])
def test_warping_with_gt_reproduces_the_view(view):
    cfg = SyntheticConfig(size=(128, 256), camera=False, quantize=False)
    for i in range(6):
        e = _photometric(generate_sample(11, i, cfg), view)
        assert e[1.0] < 0.01, (i, e)
        assert e[0.95] > 3 * e[1.0] and e[1.05] > 3 * e[1.0], (i, e)


def _tiny_scene(w=40, h=6):
    rng = np.random.default_rng(0)
    bg = Surface(plane=(0.0, 0.0, 2.0), kind="background", bbox=(0, w + 20, 0, h),
                 texture=_texture_params(rng, (w / 2, h / 2), False))
    # a square at disparity 10 covering left columns 20..29 (half-planes u >= 19.5, u <= 29.5)
    hp = np.array([[-1.0, 0.0, -19.5], [1.0, 0.0, 29.5], [0.0, -1.0, 1.0], [0.0, 1.0, 100.0]])
    sq = Surface(plane=(0.0, 0.0, 10.0), kind="polygon", halfplanes=hp, bbox=(19.5, 29.5, -1, 100),
                 texture=_texture_params(rng, (25, 3), False))
    return Scene(size=(h, w), surfaces=[bg, sq], atlas=_atlas(rng), camera=[{}, {}])


def test_exact_occlusion_on_a_hand_made_scene():
    r = render_scene(_tiny_scene(), quantize=False)
    row = r["noc"][3]
    # left view: columns 0, 1 fall outside the right image (x - 2 < -0.5); background columns whose right
    # position x - 2 lies under the square (right columns 9.5 .. 19.5) are occluded: x in 12..19
    expect = np.ones(40, bool)
    expect[[0, 1]] = False
    expect[12:20] = False
    np.testing.assert_array_equal(row, expect)
    assert (r["obj_map"][3, 20:30] == 1).all() and (r["obj_map"][3, :20] == 0).all()
    np.testing.assert_allclose(r["disp"][3, 20:30], 10.0)
    # right view: the square occupies right columns 10..19; background right columns whose left position
    # x + 2 lies under the square (left 19.5 .. 29.5) are occluded: x in 18..27 minus the square itself
    rrow = r["noc_right"][3]
    assert (r["obj_map_right"][3, 10:20] == 1).all()
    expect_r = np.ones(40, bool)
    expect_r[20:28] = False
    expect_r[38:] = False  # x + 2 >= 39.5 leaves the left image
    np.testing.assert_array_equal(rrow, expect_r)


def test_render_estimate_agrees_with_exact_occlusion():
    """The issue's acceptance test: the exact occlusion mask agrees with render(left, disp, 1).valid.

    Median IoU over scenes >= 0.9 for the visible sets (noc vs valid); the occluded sets also agree well,
    and both known kinds of disagreement do occur (the generator keeps such scenes)."""
    cfg = SyntheticConfig(camera=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the reference-render fallback warning
        rows = [occlusion_disagreement(generate_sample(0, i, cfg)) for i in range(12)]
    assert np.median([r["iou_visible"] for r in rows]) >= 0.9
    assert np.median([r["iou_occluded"] for r in rows]) >= 0.85
    assert max(r["missed_outside"] for r in rows) > 0.001  # occluders outside the left image
    assert max(r["false_collision"] for r in rows) > 0.001  # collisions on compressed slanted surfaces


def test_camera_differences_change_only_photometry():
    a = generate_sample(2, 0, SyntheticConfig(size=(64, 128), camera=True))
    b = generate_sample(2, 0, SyntheticConfig(size=(64, 128), camera=False))
    assert torch.equal(a["disp"], b["disp"]) and torch.equal(a["noc"], b["noc"])
    assert not torch.equal(a["right"], b["right"])
    assert (a["right"] - b["right"]).abs().mean() < 0.1


def test_prewrapped_atlas_read_matches_wrapping_remap():
    """The fast texture read (coordinates reduced into one period, in-bounds remap on the padded atlas)
    reads the same atlas values as cv2.remap's own BORDER_WRAP: bit-identical where the reduction is exact
    (p, q >= 0 or <= -S), within float32 rounding of the reduced coordinate elsewhere."""
    import cv2

    from pseudostereo.data.synthetic import ATLAS_SIZE, _atlas_coords, _wrap_atlas

    rng = np.random.default_rng(1)
    atlas = _atlas(rng)
    p = rng.uniform(-3 * ATLAS_SIZE, 4 * ATLAS_SIZE, size=(64, 200)).astype(np.float32)
    q = rng.uniform(-3 * ATLAS_SIZE, 4 * ATLAS_SIZE, size=(64, 200)).astype(np.float32)
    p[0, :8] = [0.0, -0.0, -1e-9, -1e-3, 255.99998, 256.0, -256.0, -255.99998]  # edge cases
    q[0, :8] = p[0, :8][::-1]
    ref = cv2.remap(atlas, p, q, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    fast = cv2.remap(_wrap_atlas(atlas), _atlas_coords(p), _atlas_coords(q), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)
    exact = ((p >= 0) | (p <= -ATLAS_SIZE)) & ((q >= 0) | (q <= -ATLAS_SIZE))
    assert exact.mean() > 0.5 and (~exact).sum() > 100
    np.testing.assert_array_equal(fast[exact], ref[exact])
    assert np.abs(fast[~exact] - ref[~exact]).max() < 1e-3  # unit-std noise; coordinate error <= 2**-17
    red = _atlas_coords(p)
    assert red.min() >= 0 and red.max() <= ATLAS_SIZE


def test_texture_is_independent_of_the_block_size(monkeypatch):
    """Blocked texture evaluation gives the same values as one pass over the region (left and right view
    coordinate layouts)."""
    import pseudostereo.data.synthetic as syn

    rng = np.random.default_rng(2)
    atlas_w = syn._wrap_atlas(_atlas(rng))
    s = Surface(plane=(0.0, 0.0, 5.0), kind="background", bbox=(0, 200, 0, 50),
                texture=_texture_params(rng, (100, 25), False))
    y = np.arange(50, dtype=np.float32)[:, None]
    for u in (np.arange(150, dtype=np.float32)[None] - 40.25,  # left view: one row for all rows
              rng.uniform(-300, 300, size=(50, 150)).astype(np.float32)):  # right view: per pixel
        for pattern in range(4):
            s.texture["pattern"] = pattern
            monkeypatch.setattr(syn, "_BLOCK", 10 ** 9)
            whole = syn._texture(s, atlas_w, u, y)
            monkeypatch.setattr(syn, "_BLOCK", 700)
            blocked = syn._texture(s, atlas_w, u, y)
            np.testing.assert_array_equal(whole, blocked)
            assert whole.shape == (3, 50, 150) and np.isfinite(whole).all()
