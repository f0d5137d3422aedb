"""Training pipeline: crops, wide crops, stereo flip, colour factors, evaluation padding."""
from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader

from pseudostereo.data import SyntheticStereo
from pseudostereo.data.augment import apply_color, sample_color_factors, stereo_flip
from pseudostereo.data.pipeline import TrainPipeline, pad_to_multiple, unpad, worker_init_fn
from pseudostereo.data.synthetic import SyntheticConfig, generate_sample


def _kitti_like(h=40, w=100):
    g = torch.Generator().manual_seed(0)
    return {
        "left": torch.rand(3, h, w, generator=g), "right": torch.rand(3, h, w, generator=g),
        "disp": torch.rand(1, h, w, generator=g) * 10, "valid": torch.rand(1, h, w, generator=g) > 0.5,
        "obj_map": torch.randint(0, 3, (1, h, w), generator=g),
        "meta": {"dataset": "kitti2015", "name": "000000_10", "size": (h, w), "frame": 0},
    }


def test_stereo_flip_of_synthetic_sample_is_a_valid_stereo_pair():
    s = generate_sample(0, 1, SyntheticConfig(size=(64, 128), camera=False))
    f = stereo_flip(s)
    assert torch.equal(f["left"], s["right"].flip(-1)) and torch.equal(f["right"], s["left"].flip(-1))
    assert torch.equal(f["disp"], s["disp_right"].flip(-1)) and torch.equal(f["disp_right"], s["disp"].flip(-1))
    assert torch.equal(f["noc"], s["noc_right"].flip(-1)) and torch.equal(f["obj_map"], s["obj_map_right"].flip(-1))
    assert f["meta"]["flipped"] and not s["meta"].get("flipped", False)
    # the flipped pair obeys the convention: left x matches right x - d on non-occluded pixels
    h, w = 64, 128
    xs = torch.arange(w).float().expand(h, w) - f["disp"][0]
    ys = torch.arange(h).float()[:, None].expand(h, w)
    grid = torch.stack([xs / (w - 1) * 2 - 1, ys / (h - 1) * 2 - 1], -1)[None]
    warped = F.grid_sample(f["right"][None], grid, align_corners=True)[0]
    err = (warped - f["left"]).abs().mean(0)[f["noc"][0]].mean()
    assert err < 0.01
    assert torch.equal(stereo_flip(f)["left"], s["left"])


def test_stereo_flip_left_only_gt_moves_to_the_right_view():
    s = _kitti_like()
    f = stereo_flip(s)
    assert "disp" not in f and torch.equal(f["disp_right"], s["disp"].flip(-1))
    assert "valid" not in f and "obj_map_right" in f


def test_pipeline_shapes_and_wide_crop():
    s = _kitti_like(60, 700)
    p = TrainPipeline(crop=(32, 64), margin=16, flip_p=0.0, generator=torch.Generator().manual_seed(1))
    b = p(s)
    assert b["left"].shape == (3, 32, 64) and b["left_wide"].shape == (3, 32, 80)
    assert torch.equal(b["left_wide"][:, :, :64], b["left"]) and torch.equal(b["right_wide"][:, :, :64], b["right"])
    y0, x0 = b["meta"]["crop"]
    assert torch.equal(b["left_wide"], s["left"][:, y0:y0 + 32, x0:x0 + 80])
    assert torch.equal(b["disp"], s["disp"][:, y0:y0 + 32, x0:x0 + 64])
    assert b["color"].shape == (2, 2) and b["meta"]["wide_real"] == 80
    assert set(b) == {"left", "right", "left_wide", "right_wide", "color", "disp", "valid", "obj_map", "meta"}


def test_pipeline_narrow_image_repeats_last_column():
    s = _kitti_like(32, 70)
    b = TrainPipeline(crop=(32, 64), margin=16, flip_p=0.0)(s)
    x0 = b["meta"]["crop"][1]
    real = 70 - x0
    assert b["meta"]["wide_real"] == real
    assert torch.equal(b["left_wide"][:, :, :real], s["left"][:, :, x0:])
    assert torch.equal(b["left_wide"][:, :, real:], s["left"][:, :, -1:].expand(-1, -1, 80 - real))
    with pytest.raises(ValueError, match="000000_10.*smaller than the crop"):
        TrainPipeline(crop=(64, 64))(s)


def test_pipeline_flip_keeps_batch_keys_fixed():
    s = _kitti_like()
    p = TrainPipeline(crop=(16, 32), margin=8, flip_p=1.0)
    b = p(s)
    assert b["meta"]["flipped"]
    assert set(b) == {"left", "right", "left_wide", "right_wide", "color", "disp", "valid", "obj_map", "meta"}
    assert not b["valid"].any() and (b["disp"] == 0).all() and (b["obj_map"] == -1).all()
    # the images are the flipped pair
    y0, x0 = b["meta"]["crop"]
    assert torch.equal(b["left"], s["right"].flip(-1)[:, y0:y0 + 16, x0:x0 + 32])


def test_flip_probability_is_about_half():
    p = TrainPipeline(crop=(8, 8), margin=0, generator=torch.Generator().manual_seed(0))
    s = _kitti_like(8, 8)
    n = sum(p(s)["meta"]["flipped"] for _ in range(400))
    assert 160 < n < 240


def test_synthetic_batches_collate_with_workers():
    ds = SyntheticStereo(n=4, seed=0, size=(48, 96), transform=TrainPipeline(crop=(32, 64), margin=16))
    dl = DataLoader(ds, batch_size=2, num_workers=1, worker_init_fn=worker_init_fn)
    b = next(iter(dl))
    assert b["left_wide"].shape == (2, 3, 32, 80) and b["disp_right"].shape == (2, 1, 32, 64)
    assert b["color"].shape == (2, 2, 2) and len(b["meta"]["name"]) == 2


def test_color_factors_ranges():
    g = torch.Generator().manual_seed(0)
    f = torch.stack([sample_color_factors(g) for _ in range(500)])
    assert f.shape == (500, 2, 2) and f.dtype == torch.float32
    assert f.min() >= 0.5 * 0.95 - 1e-6 and f.max() <= 1.5 * 1.05 + 1e-6
    ratio = f[:, 0] / f[:, 1]  # left / right: only the per-view part differs
    assert ratio.min() >= 0.95 / 1.05 - 1e-6 and ratio.max() <= 1.05 / 0.95 + 1e-6
    assert f[:, 0, 0].std() > 0.2


def test_apply_color_known_values():
    img = torch.tensor([0.2, 0.4]).view(1, 1, 1, 2).expand(1, 3, 1, 2).contiguous()
    out = apply_color(img, torch.tensor([[2.0, 1.0]]))
    assert torch.allclose(out, img * 2)
    # contrast 0.5 about the grey mean 0.3: 0.2 -> 0.25, 0.4 -> 0.35
    out = apply_color(img, torch.tensor([[1.0, 0.5]]))
    assert torch.allclose(out[0, :, 0], torch.tensor([0.25, 0.35]).expand(3, 2))
    out = apply_color(img, torch.tensor([[3.0, 3.0]]))
    assert out.max() == 1.0 and out.min() >= 0
    with pytest.raises(ValueError, match="factors must"):
        apply_color(img, torch.ones(2, 2))
    with pytest.raises(ValueError, match="images must"):
        apply_color(img[0], torch.ones(1, 2))


@pytest.mark.parametrize("where", ["bottom_right", "top_right", "center"])
def test_pad_and_unpad(where):
    x = torch.rand(2, 3, 37, 50)
    y, pad = pad_to_multiple(x, 16, where=where)
    assert y.shape == (2, 3, 48, 64) and sum(pad) == 11 + 14
    assert torch.equal(unpad(y, pad), x)
    assert torch.equal(unpad(y[:, :1], pad), x[:, :1])
    z, pad0 = pad_to_multiple(x[0], 1)
    assert z is x[0] or torch.equal(z, x[0])
    assert tuple(pad0) == (0, 0, 0, 0)
    with pytest.raises(ValueError, match="multiple"):
        pad_to_multiple(x, 0)


@pytest.mark.parametrize("width", [200, 90])
def test_pipeline_flip_equals_flip_then_crop(width):
    """Cropping first and flipping the crops gives exactly stereo_flip(sample) cropped at the same origin."""
    s = generate_sample(0, 2, SyntheticConfig(size=(40, width)))
    p = TrainPipeline(crop=(24, 64), margin=32, flip_p=1.0, generator=torch.Generator().manual_seed(3))
    for _ in range(5):
        b = p(s)
        f = stereo_flip(s)
        y0, x0 = b["meta"]["crop"]
        real = b["meta"]["wide_real"]
        assert real == min(96, width - x0)
        assert torch.equal(b["left_wide"][:, :, :real], f["left"][:, y0:y0 + 24, x0:x0 + real])
        assert torch.equal(b["right_wide"][:, :, :real], f["right"][:, y0:y0 + 24, x0:x0 + real])
        for k in ("disp", "disp_right", "noc", "noc_right", "obj_map", "obj_map_right", "valid"):
            assert torch.equal(b[k], f[k][:, y0:y0 + 24, x0:x0 + 64]), k


def test_workers_do_not_deadlock_after_parallel_opencv(tmp_path):
    """A DataLoader worker forked after the parent ran OpenCV's thread pool used to hang in cv2.setNumThreads.

    The hang was intermittent (about one run in two of the data tests); this runs the scenario with 4 forked
    workers so that a regression has a fair chance to show, bounded by a timeout instead of hanging CI."""
    import subprocess
    import sys
    from pathlib import Path

    script = tmp_path / "fork_after_cv2.py"
    script.write_text(
        "import cv2, numpy as np, torch\n"
        "cv2.setNumThreads(2)\n"
        "x = np.random.rand(256, 512, 3).astype(np.float32)\n"
        "for _ in range(20):\n"
        "    cv2.GaussianBlur(x, (0, 0), 1.0); cv2.resize(x, (1024, 512))\n"
        "from torch.utils.data import DataLoader\n"
        "from pseudostereo.data import SyntheticStereo\n"
        "from pseudostereo.data.pipeline import TrainPipeline, worker_init_fn\n"
        "ds = SyntheticStereo(n=4, seed=0, size=(48, 96), transform=TrainPipeline(crop=(32, 64), margin=16))\n"
        "for _ in range(2):\n"
        "    b = next(iter(DataLoader(ds, batch_size=2, num_workers=2, worker_init_fn=worker_init_fn)))\n"
        "print('ok', tuple(b['left'].shape))\n"
    )
    root = str(Path(__file__).resolve().parents[1])
    env = {**__import__("os").environ, "PYTHONPATH": root}
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "ok (2, 3, 32, 64)" in r.stdout
