"""Every loader on fixture files written here in the dataset's real on-disk layout (tiny images)."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from pseudostereo.data import build_dataset, io, resolve_root

H, W = 6, 10


def _img(path, seed):
    rgb = np.random.default_rng(seed).random((3, H, W)).astype(np.float32)
    io.write_image(path, rgb)
    return io.read_image(path)


def _grey(path, arr):
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), arr)


def _disp(seed, h=H, w=W):
    return (np.random.default_rng(seed).random((h, w)) * 8 + 0.5).astype(np.float32)


# ---------------------------------------------------------------------------------------------- KITTI
def _kitti2015(root, frames=(0, 1, 2)):
    t = root / "training"
    for i in frames:
        name = f"{i:06d}_10.png"
        _img(t / "image_2" / name, i)
        _img(t / "image_3" / name, 100 + i)
        _img(t / "image_2" / f"{i:06d}_11.png", 200 + i)  # other time step: not a stereo frame with GT
        _img(t / "image_3" / f"{i:06d}_11.png", 300 + i)
        d = _disp(i)
        occ_valid = np.ones((H, W), bool)
        occ_valid[0] = False
        noc_valid = occ_valid.copy()
        noc_valid[:, :2] = False
        if i != 2:  # frame 2 lacks disp_occ_0, like the shared samples
            io.write_kitti_disparity(t / "disp_occ_0" / name, d, occ_valid)
            _grey(t / "obj_map" / name, np.full((H, W), i, np.uint8))
        if i != 0:  # frame 0 lacks disp_noc_0
            io.write_kitti_disparity(t / "disp_noc_0" / name, d, noc_valid)
    _img(root / "testing" / "image_2" / "000000_10.png", 7)
    _img(root / "testing" / "image_3" / "000000_10.png", 8)


def test_kitti2015_gt_choices_and_missing_maps(tmp_path):
    _kitti2015(tmp_path)
    ds = build_dataset("kitti2015", root=tmp_path)
    assert ds.names() == ["000000_10", "000001_10"]  # frame 2 has no occ GT: skipped; _11 frames ignored
    s0, s1 = ds[0], ds[1]
    assert "noc" not in s0 and "noc" in s1  # frame 0 lacks disp_noc_0
    assert s1["valid"].sum() == (H - 1) * W and s1["noc"].sum() == (H - 1) * (W - 2)
    np.testing.assert_allclose(s1["disp"][0, 1:].numpy(), _disp(1)[1:], atol=0.5 / 256)
    assert (s1["disp"][0, 0] == 0).all()
    assert s1["obj_map"].dtype == torch.int64 and (s1["obj_map"] == 1).all()
    assert s1["meta"]["size"] == (H, W) and s1["meta"]["dataset"] == "kitti2015"
    noc = build_dataset("kitti2015", root=tmp_path, gt="noc")
    assert noc.names() == ["000001_10", "000002_10"]
    s = noc[1]
    assert torch.equal(s["valid"], s["noc"]) and s["valid"].sum() == (H - 1) * (W - 2)
    keep = build_dataset("kitti2015", root=tmp_path, missing_gt="keep")
    assert len(keep) == 3 and "disp" not in keep[2]
    with pytest.raises(FileNotFoundError, match="disp_occ_0.*000002_10.png"):
        build_dataset("kitti2015", root=tmp_path, missing_gt="error")
    images = build_dataset("kitti2015", root=tmp_path, gt=None)
    assert len(images) == 3 and set(images[0]) == {"left", "right", "meta"}
    test = build_dataset("kitti2015", root=tmp_path, split="testing")
    assert len(test) == 1 and "disp" not in test[0]
    with pytest.raises(ValueError, match="testing split has no ground truth"):
        build_dataset("kitti2015", root=tmp_path, split="testing", gt="occ")


def test_kitti_errors_name_the_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        build_dataset("kitti2015", root=tmp_path / "nowhere")
    (tmp_path / "training" / "image_2").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match=r"no frames found.*expected layout: ROOT/\{training,testing\}/image_2"):
        build_dataset("kitti2015", root=tmp_path, gt=None)
    _img(tmp_path / "training" / "image_2" / "000000_10.png", 0)
    with pytest.raises(FileNotFoundError, match="right image .*image_3/000000_10.png"):
        build_dataset("kitti2015", root=tmp_path, gt=None)
    _img(tmp_path / "training" / "image_3" / "000000_10.png", 1)
    (tmp_path / "training" / "disp_occ_0").mkdir()
    (tmp_path / "training" / "disp_occ_0" / "000000_10.png").write_bytes(b"garbage")
    ds = build_dataset("kitti2015", root=tmp_path)
    with pytest.raises(ValueError, match="disp_occ_0/000000_10.png"):
        ds[0]
    with pytest.raises(ValueError, match="unknown dataset"):
        build_dataset("kitty", root=tmp_path)


def test_kitti_size_mismatch_is_reported(tmp_path):
    t = tmp_path / "training"
    _img(t / "image_2" / "000000_10.png", 0)
    _img(t / "image_3" / "000000_10.png", 1)
    io.write_kitti_disparity(t / "disp_occ_0" / "000000_10.png", np.ones((H + 1, W), np.float32))
    with pytest.raises(ValueError, match="disp_occ_0/000000_10.png.*left image"):
        build_dataset("kitti2015", root=tmp_path)[0]


def test_kitti2012_colour_and_grey(tmp_path):
    t = tmp_path / "training"
    for i in (0, 1):
        name = f"{i:06d}_10.png"
        _img(t / "colored_0" / name, i)
        _img(t / "colored_1" / name, 10 + i)
        io.write_kitti_disparity(t / "disp_occ" / name, _disp(i))
    _grey(t / "image_0" / "000000_10.png", np.full((H, W), 50, np.uint8))
    _grey(t / "image_1" / "000000_10.png", np.full((H, W), 60, np.uint8))
    ds = build_dataset("kitti2012", root=tmp_path)
    assert len(ds) == 2 and "noc" not in ds[0] and "obj_map" not in ds[0]
    grey = build_dataset("kitti2012", root=tmp_path, color=False, missing_gt="keep")
    s = grey[0]
    assert s["left"].shape == (3, H, W) and torch.allclose(s["left"], torch.full((3, H, W), 50 / 255))


# ---------------------------------------------------------------------------------------------- SceneFlow
def _sceneflow(root):
    ft = root / "FlyingThings3D"
    out = {}
    for split, letter, seq, frame in (("TRAIN", "A", "0000", "0006"), ("TRAIN", "B", "0001", "0007"),
                                      ("TEST", "A", "0002", "0008")):
        for view, seed in (("left", 1), ("right", 2)):
            _img(ft / "frames_cleanpass" / split / letter / seq / view / f"{frame}.png", seed)
            _img(ft / "frames_finalpass" / split / letter / seq / view / f"{frame}.png", seed + 5)
        d = _disp(int(seq))
        io.write_pfm(ft / "disparity" / split / letter / seq / "left" / f"{frame}.pfm", d)
        out[(split, letter)] = d
    io.write_pfm(ft / "disparity" / "TRAIN" / "A" / "0000" / "right" / "0006.pfm", _disp(99))
    mk = root / "monkaa"
    for view in ("left", "right"):
        _img(mk / "frames_cleanpass" / "a_rain_of_stones_x2" / view / "0000.png", 3)
    io.write_pfm(mk / "disparity" / "a_rain_of_stones_x2" / "left" / "0000.pfm", _disp(5))
    dr = root / "Driving"
    for view in ("left", "right"):
        _img(dr / "frames_cleanpass" / "15mm_focallength" / "scene_forwards" / "fast" / view / "0001.png", 4)
    io.write_pfm(dr / "disparity" / "15mm_focallength" / "scene_forwards" / "fast" / "left" / "0001.pfm", _disp(6))
    return out


def test_sceneflow_splits_subsets_passes(tmp_path):
    disps = _sceneflow(tmp_path)
    ds = build_dataset("sceneflow", root=tmp_path)
    assert ds.names() == ["FlyingThings3D_TRAIN_A_0000_0006", "FlyingThings3D_TRAIN_B_0001_0007"]
    s = ds[0]
    np.testing.assert_array_equal(s["disp"][0].numpy(), disps[("TRAIN", "A")])
    assert s["valid"].all() and "noc" not in s
    np.testing.assert_array_equal(s["disp_right"][0].numpy(), _disp(99))
    assert "disp_right" not in ds[1]
    test = build_dataset("sceneflow", root=tmp_path, split="testing")
    assert len(test) == 1 and test[0]["meta"]["split"] == "testing"
    allsets = build_dataset("sceneflow", root=tmp_path, subsets=("flyingthings3d", "monkaa", "driving"))
    assert len(allsets) == 4
    assert allsets.names()[2] == "Monkaa_a_rain_of_stones_x2_0000"
    assert allsets.names()[3] == "Driving_15mm_focallength_scene_forwards_fast_0001"
    final = build_dataset("sceneflow", root=tmp_path, pass_="finalpass")
    assert not torch.equal(final[0]["left"], s["left"]) and final[0]["meta"]["pass"] == "finalpass"
    with pytest.raises(ValueError, match="only FlyingThings3D has a test split"):
        build_dataset("sceneflow", root=tmp_path, split="testing", subsets=("monkaa",))
    (tmp_path / "FlyingThings3D" / "disparity" / "TRAIN" / "B" / "0001" / "left" / "0007.pfm").unlink()
    with pytest.raises(FileNotFoundError, match="disparity .*TRAIN/B/0001/left/0007.pfm"):
        build_dataset("sceneflow", root=tmp_path)


def test_sceneflow_missing_subset(tmp_path):
    with pytest.raises(FileNotFoundError, match="FlyingThings3D not found.*expected layout"):
        build_dataset("sceneflow", root=tmp_path)


# ---------------------------------------------------------------------------------------------- Spring
def _spring(root):
    pytest.importorskip("h5py")
    for scene in ("0001", "0002"):
        for n in (1, 2):
            _img(root / "train" / scene / "frame_left" / f"frame_left_{n:04d}.png", n)
            _img(root / "train" / scene / "frame_right" / f"frame_right_{n:04d}.png", n + 1)
            gt = _disp(n, 2 * H, 2 * W)
            gt[0, 0] = np.nan
            if not (scene == "0002" and n == 2):
                io.write_dsp5(root / "train" / scene / "disp1_left" / f"disp1_left_{n:04d}.dsp5", gt)
                io.write_dsp5(root / "train" / scene / "disp1_right" / f"disp1_right_{n:04d}.dsp5", gt + 1)
    _img(root / "test" / "0003" / "frame_left" / "frame_left_0001.png", 5)
    _img(root / "test" / "0003" / "frame_right" / "frame_right_0001.png", 6)


def test_spring_gt_subsampled_and_half_resolution(tmp_path):
    _spring(tmp_path)
    ds = build_dataset("spring", root=tmp_path)
    assert ds.names() == ["0001_0001", "0001_0002", "0002_0001"]
    s = ds[0]
    gt = _disp(1, 2 * H, 2 * W)
    assert s["disp"].shape == (1, H, W)
    np.testing.assert_array_equal(s["disp"][0, 1:, 1:].numpy(), gt[::2, ::2][1:, 1:])
    assert not s["valid"][0, 0, 0] and s["disp"][0, 0, 0] == 0 and s["valid"].sum() == H * W - 1
    np.testing.assert_allclose(s["disp_right"][0, 1:, 1:].numpy(), gt[::2, ::2][1:, 1:] + 1)
    half = build_dataset("spring", root=tmp_path, half=True)
    h = half[0]
    assert h["left"].shape == (3, H // 2, W // 2) and h["disp"].shape == (1, H // 2, W // 2)
    np.testing.assert_allclose(h["disp"][0, 1:, 1:].numpy(), gt[::4, ::4][1:, 1:] / 2)
    np.testing.assert_allclose(h["left"][:, 0, 0].numpy(), s["left"][:, :2, :2].mean((1, 2)).numpy(), atol=1e-6)
    assert len(build_dataset("spring", root=tmp_path, missing_gt="keep")) == 4
    test = build_dataset("spring", root=tmp_path, split="test")
    assert len(test) == 1 and "disp" not in test[0]


def test_spring_without_h5py_says_pip_install(tmp_path, monkeypatch):
    _spring(tmp_path)
    ds = build_dataset("spring", root=tmp_path)
    import builtins

    real = builtins.__import__

    def no_h5py(name, *a, **k):
        if name == "h5py":
            raise ImportError("No module named 'h5py'")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_h5py)
    with pytest.raises(ImportError, match="pip install h5py"):
        ds[0]


# ---------------------------------------------------------------------------------------------- Middlebury
def test_middlebury_v2_palette_masks_and_scale(tmp_path):
    pil = pytest.importorskip("PIL.Image")
    d = tmp_path / "tsukuba"
    _img(d / "imL.png", 1)
    _img(d / "imR.png", 2)
    (d / "info.txt").write_text("16\n15\n")
    levels = np.arange(H * W, dtype=np.uint8).reshape(H, W) % 15
    gt = (levels * 16).astype(np.uint8)
    # groundtruth as a palette PNG whose indices differ from the grey levels
    idx = (255 - gt).astype(np.uint8)
    pal = []
    for i in range(256):
        pal += [255 - i] * 3
    im = pil.fromarray(idx, mode="P")
    im.putpalette(pal)
    im.save(d / "groundtruth.png")
    allm = np.full((H, W), 255, np.uint8)
    allm[:, 0] = 0
    cv2.imwrite(str(d / "all.png"), allm)
    nonocc = allm.copy()
    nonocc[:, 1] = 0
    cv2.imwrite(str(d / "nonocc.png"), nonocc)
    disc = np.full((H, W), 128, np.uint8)
    disc[2] = 255
    cv2.imwrite(str(d / "disc.png"), disc)
    s = build_dataset("middlebury", root=tmp_path)[0]
    valid = (gt > 0) & (allm == 255)
    np.testing.assert_array_equal(s["valid"][0].numpy(), valid)
    np.testing.assert_allclose(s["disp"][0].numpy(), np.where(valid, gt / 16.0, 0))
    np.testing.assert_array_equal(s["noc"][0].numpy(), valid & (nonocc == 255))
    assert s["disc"][0].sum() == W and s["meta"]["scale"] == 16 and s["meta"]["ndisp"] == 15
    (d / "info.txt").write_text("x\n")
    with pytest.raises(ValueError, match="info.txt.*scale"):
        build_dataset("middlebury", root=tmp_path)[0]


def test_middlebury_2014_pfm_inf_and_masks(tmp_path):
    d = tmp_path / "trainingQ" / "Adirondack"
    _img(d / "im0.png", 1)
    _img(d / "im1.png", 2)
    gt = _disp(3)
    gt[1, 1] = np.inf
    io.write_pfm(d / "disp0GT.pfm", gt)
    mask = np.full((H, W), 255, np.uint8)
    mask[:, :3] = 128
    cv2.imwrite(str(d / "mask0nocc.png"), mask)
    (d / "calib.txt").write_text("cam0=[1 0 0; 0 1 0; 0 0 1]\nndisp=64\nwidth=10\n")
    t = tmp_path / "testQ" / "Australia"
    _img(t / "im0.png", 3)
    _img(t / "im1.png", 4)
    ds = build_dataset("middlebury", root=tmp_path, split="trainingQ")
    s = ds[0]
    assert ds.names() == ["Adirondack"] and s["meta"]["format"] == "2014" and s["meta"]["ndisp"] == 64
    assert not s["valid"][0, 1, 1] and s["disp"][0, 1, 1] == 0 and s["valid"].sum() == H * W - 1
    assert s["noc"].sum() == H * (W - 3) - 0 and not s["noc"][0, :, :3].any()
    test = build_dataset("middlebury", root=tmp_path, split="testQ", missing_gt="keep")
    assert len(test) == 1 and "disp" not in test[0]
    with pytest.raises(FileNotFoundError, match="no frames found"):
        build_dataset("middlebury", root=tmp_path, split="testQ")
    with pytest.raises(FileNotFoundError, match=r"scene\(s\) \['Nope'\] not found"):
        build_dataset("middlebury", root=tmp_path, split="trainingQ", scenes=["Nope"])


# ---------------------------------------------------------------------------------------------- folder
def test_folder_pairs_and_list_file(tmp_path):
    a = _img(tmp_path / "left" / "a.png", 1)
    _img(tmp_path / "right" / "a.png", 2)
    _img(tmp_path / "left" / "b.png", 3)
    cv2.imwrite(str(tmp_path / "right" / "b.jpg"), np.zeros((H, W, 3), np.uint8))
    (tmp_path / "left" / "notes.txt").write_text("not an image")
    ds = build_dataset("folder", root=tmp_path)
    assert ds.names() == ["a", "b"] and set(ds[0]) == {"left", "right", "meta"}
    np.testing.assert_array_equal(ds[0]["left"].numpy(), a)
    (tmp_path / "pairs.txt").write_text("# my pairs\nleft/b.png right/b.jpg\n\nleft/a.png right/a.png\n")
    lst = build_dataset("folder", root=tmp_path, list_file="pairs.txt")
    assert lst.names() == ["b", "a"]
    (tmp_path / "bad.txt").write_text("left/a.png\n")
    with pytest.raises(ValueError, match="bad.txt:1: expected 'LEFT RIGHT'"):
        build_dataset("folder", root=tmp_path, list_file="bad.txt")
    (tmp_path / "gone.txt").write_text("left/a.png right/zzz.png\n")
    with pytest.raises(FileNotFoundError, match="gone.txt:1: image .*zzz.png"):
        build_dataset("folder", root=tmp_path, list_file="gone.txt")
    _img(tmp_path / "left" / "c.png", 5)
    with pytest.raises(FileNotFoundError, match="no right image named c"):
        build_dataset("folder", root=tmp_path)


def test_folder_size_mismatch(tmp_path):
    _img(tmp_path / "left" / "a.png", 1)
    io.write_image(tmp_path / "right" / "a.png", np.zeros((3, H, W + 1), np.float32))
    with pytest.raises(ValueError, match="right/a.png has size"):
        build_dataset("folder", root=tmp_path)[0]


def test_root_from_environment(tmp_path, monkeypatch):
    _img(tmp_path / "pairs" / "left" / "a.png", 1)
    _img(tmp_path / "pairs" / "right" / "a.png", 2)
    monkeypatch.delenv("PSEUDOSTEREO_FOLDER_ROOT", raising=False)
    monkeypatch.delenv("PSEUDOSTEREO_DATA", raising=False)
    with pytest.raises(ValueError, match="PSEUDOSTEREO_FOLDER_ROOT or PSEUDOSTEREO_DATA"):
        build_dataset("folder")
    monkeypatch.setenv("PSEUDOSTEREO_FOLDER_ROOT", str(tmp_path / "pairs"))
    assert len(build_dataset("folder")) == 1
    monkeypatch.delenv("PSEUDOSTEREO_FOLDER_ROOT")
    monkeypatch.setenv("PSEUDOSTEREO_DATA", str(tmp_path))
    (tmp_path / "pairs").rename(tmp_path / "folder")
    assert resolve_root("folder") == tmp_path / "folder"


def test_image_cache_decodes_each_file_once(tmp_path, monkeypatch):
    _kitti2015(tmp_path)
    plain = build_dataset("kitti2015", root=tmp_path)
    ref = [plain[i] for i in range(len(plain))]
    cached = build_dataset("kitti2015", root=tmp_path, cache=True)
    calls = []
    real = io.decode_image
    monkeypatch.setattr(io, "decode_image", lambda p: calls.append(p) or real(p))
    for _ in range(3):
        for i in range(len(cached)):
            s, r = cached[i], ref[i]
            assert torch.equal(s["left"], r["left"]) and torch.equal(s["right"], r["right"])
    assert len(calls) == 2 * len(cached)
    s = cached[0]
    s["left"] += 1  # samples are copies: the cache is not modified
    assert torch.equal(cached[0]["left"], plain[0]["left"])
