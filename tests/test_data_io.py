"""Round trips and error messages of pseudostereo.data.io."""
from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from pseudostereo.data import io

SHARED = Path(os.environ.get("PSEUDOSTEREO_SHARED_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))


def test_kitti_round_trip_exact_on_256_grid(tmp_path):
    rng = np.random.default_rng(0)
    d = (rng.integers(0, 65535, size=(7, 11)) / 256.0).astype(np.float32)
    valid = rng.random((7, 11)) > 0.3
    valid[0, 0] = True
    d[0, 0] = 0.0  # exact zero must stay valid (stored as 1)
    io.write_kitti_disparity(tmp_path / "d.png", d, valid)
    raw = cv2.imread(str(tmp_path / "d.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw[0, 0] == 1
    assert (raw[~valid] == 0).all()
    back, vback = io.read_kitti_disparity(tmp_path / "d.png")
    assert back.dtype == np.float32 and vback.dtype == bool
    np.testing.assert_array_equal(vback, valid)
    expect = np.where(valid, d, 0)
    expect[0, 0] = 1 / 256
    np.testing.assert_array_equal(back, expect)


def test_kitti_rounding_clamp_and_default_valid(tmp_path):
    d = np.array([[1.0 / 512 + 1e-6, 3.3, 300.0, -1.0, np.nan]], dtype=np.float32)
    io.write_kitti_disparity(tmp_path / "d.png", torch.from_numpy(d))  # torch accepted, default valid
    raw = cv2.imread(str(tmp_path / "d.png"), cv2.IMREAD_UNCHANGED)
    assert raw.tolist() == [[1, round(3.3 * 256), 65535, 0, 0]]
    back, valid = io.read_kitti_disparity(tmp_path / "d.png")
    assert valid.tolist() == [[True, True, True, False, False]]
    assert abs(back[0, 1] - 3.3) <= 0.5 / 256


def test_kitti_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.png"):
        io.read_kitti_disparity(tmp_path / "nope.png")
    (tmp_path / "bad.png").write_bytes(b"not a png at all")
    with pytest.raises(ValueError, match="bad.png"):
        io.read_kitti_disparity(tmp_path / "bad.png")
    cv2.imwrite(str(tmp_path / "u8.png"), np.zeros((4, 4), np.uint8))
    with pytest.raises(ValueError, match="uint16"):
        io.read_kitti_disparity(tmp_path / "u8.png")
    with pytest.raises(ValueError, match="negative or not finite"):
        io.write_kitti_disparity(tmp_path / "x.png", np.array([[-1.0]]), np.array([[True]]))
    with pytest.raises(ValueError, match=r"disp must have shape"):
        io.write_kitti_disparity(tmp_path / "x.png", np.zeros((2, 2, 2)))


@pytest.mark.parametrize("channels", [1, 3])
def test_pfm_round_trip(tmp_path, channels):
    rng = np.random.default_rng(channels)
    shape = (5, 9) if channels == 1 else (5, 9, 3)
    a = rng.normal(size=shape).astype(np.float32)
    a.flat[0] = np.inf
    io.write_pfm(tmp_path / "a.pfm", a)
    b = io.read_pfm(tmp_path / "a.pfm")
    assert b.dtype == np.float32 and b.shape == shape
    np.testing.assert_array_equal(a, b)


def test_pfm_big_endian_bottom_up(tmp_path):
    # hand-written big-endian file: rows stored bottom-up
    a = np.arange(6, dtype=np.float32).reshape(2, 3)
    (tmp_path / "b.pfm").write_bytes(b"Pf\n3 2\n1.0\n" + np.flipud(a).astype(">f4").tobytes())
    np.testing.assert_array_equal(io.read_pfm(tmp_path / "b.pfm"), a)
    # header with W and H on separate lines
    (tmp_path / "c.pfm").write_bytes(b"Pf\n3\n2\n-1.0\n" + np.flipud(a).astype("<f4").tobytes())
    np.testing.assert_array_equal(io.read_pfm(tmp_path / "c.pfm"), a)


def test_pfm_errors(tmp_path):
    (tmp_path / "t.pfm").write_bytes(b"Pf\n3 2\n-1.0\n" + b"\0" * 8)
    with pytest.raises(ValueError, match="t.pfm.*truncated"):
        io.read_pfm(tmp_path / "t.pfm")
    (tmp_path / "m.pfm").write_bytes(b"P6\n3 2\n255\n")
    with pytest.raises(ValueError, match="m.pfm.*not a PFM"):
        io.read_pfm(tmp_path / "m.pfm")
    with pytest.raises(FileNotFoundError, match="z.pfm"):
        io.read_pfm(tmp_path / "z.pfm")


def test_dsp5_round_trip(tmp_path):
    pytest.importorskip("h5py")
    d = np.random.default_rng(1).random((6, 8)).astype(np.float32) * 50
    d[2, 3] = np.nan
    io.write_dsp5(tmp_path / "d.dsp5", d)
    back = io.read_dsp5(tmp_path / "d.dsp5")
    np.testing.assert_array_equal(np.isnan(back), np.isnan(d))
    np.testing.assert_array_equal(back[~np.isnan(d)], d[~np.isnan(d)])
    disp, valid = io.read_disparity(tmp_path / "d.dsp5")
    assert not valid[2, 3] and disp[2, 3] == 0 and valid.sum() == 47
    (tmp_path / "bad.dsp5").write_bytes(b"nothing")
    with pytest.raises(ValueError, match="bad.dsp5"):
        io.read_dsp5(tmp_path / "bad.dsp5")


def test_dsp5_without_h5py_names_pip(tmp_path, monkeypatch):
    import builtins

    (tmp_path / "d.dsp5").write_bytes(b"x")
    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "h5py":
            raise ImportError("No module named 'h5py'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(ImportError, match="pip install h5py"):
        io.read_dsp5(tmp_path / "d.dsp5")


def test_read_image_formats(tmp_path):
    rgb = np.zeros((4, 5, 3), np.uint8)
    rgb[..., 0] = 255  # red in RGB order
    cv2.imwrite(str(tmp_path / "c.png"), rgb[..., ::-1])
    img = io.read_image(tmp_path / "c.png")
    assert img.shape == (3, 4, 5) and img.dtype == np.float32
    assert img[0].min() == 1.0 and img[1:].max() == 0.0
    cv2.imwrite(str(tmp_path / "g16.png"), np.full((3, 2), 65535, np.uint16))
    g = io.read_image(tmp_path / "g16.png")
    assert g.shape == (3, 3, 2) and np.allclose(g, 1.0)
    cv2.imwrite(str(tmp_path / "a.png"), np.full((2, 2, 4), 128, np.uint8))
    assert io.read_image(tmp_path / "a.png").shape == (3, 2, 2)
    io.write_image(tmp_path / "w.png", img)
    np.testing.assert_array_equal(io.read_image(tmp_path / "w.png"), img)
    with pytest.raises(FileNotFoundError, match="missing.png"):
        io.read_image(tmp_path / "missing.png")
    (tmp_path / "trunc.png").write_bytes((tmp_path / "c.png").read_bytes()[:20])
    with pytest.raises(ValueError, match="trunc.png"):
        io.read_image(tmp_path / "trunc.png")


def test_palette_png_read_as_grey(tmp_path):
    # a palette PNG whose palette index differs from the grey level it shows
    pil = pytest.importorskip("PIL.Image")
    idx = np.array([[0, 1], [2, 1]], np.uint8)
    im = pil.fromarray(idx, mode="P")
    im.putpalette([0, 0, 0, 200, 200, 200, 64, 64, 64] + [0] * (253 * 3))
    im.save(tmp_path / "p.png")
    assert io.read_grey(tmp_path / "p.png").tolist() == [[0, 200], [64, 200]]
    assert np.allclose(io.read_image(tmp_path / "p.png")[1], np.array([[0, 200], [64, 200]]) / 255)


@pytest.mark.skipif(not (SHARED / "kitti2015").is_dir(), reason="shared data not present")
def test_real_kitti_and_pfm_files():
    d, v = io.read_kitti_disparity(SHARED / "kitti2015/training/disp_occ_0/000000_10.png")
    assert d.shape == (375, 1242) and 0.1 < v.mean() < 0.6 and d.max() < 256
    pfm = SHARED / "sceneflow/FlyingThings3D/disparity/TRAIN/A/0000/left/0006.pfm"
    if pfm.is_file():
        a = io.read_pfm(pfm)
        assert a.shape == (540, 960) and np.isfinite(a).all()
