"""The eval / export-kitti commands end to end: fixture predictions, PNG round trips, a tiny checkpoint,
and the shared real samples when ../shared/data is present."""
import json
import math
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from pseudostereo import cli, evaluate as E, metrics as M
from pseudostereo.data import io

SHARED = Path(os.environ.get("PSEUDOSTEREO_SHARED_DATA",
                             Path(__file__).resolve().parents[1].parent / "shared" / "data"))


def _fixture_samples(n=2, h=12, w=40):
    """Small step scenes with known GT: background 10 px, a foreground strip of 20 px."""
    out = []
    for i in range(n):
        disp = torch.full((1, h, w), 10.0)
        disp[:, :, 15 + i : 25 + i] = 20.0
        noc = torch.ones(1, h, w, dtype=torch.bool)
        noc[:, :, 5 + i : 15 + i] = False  # left of the strip: hidden from the right camera
        obj = (disp > 15).long()
        out.append({"left": torch.rand(3, h, w), "right": torch.rand(3, h, w), "disp": disp,
                    "valid": torch.ones(1, h, w, dtype=torch.bool), "noc": noc, "obj_map": obj,
                    "meta": {"dataset": "fixture", "name": f"{i:06d}_10", "size": (h, w)}})
    return out


def test_png_round_trip_invalid_and_exact_zero(tmp_path):
    d = np.array([[0.0, 1.5, 200.25, 7.0]], np.float32)
    v = np.array([[True, True, True, False]])
    io.write_kitti_disparity(tmp_path / "p.png", d, v)
    back, bv = E.read_prediction(tmp_path / "p.png")
    assert bv.tolist() == [[True, True, True, False]]  # 0 = invalid; an exact 0 disparity stays valid
    assert back[0, 0] == pytest.approx(1 / 256)  # ... stored as 1
    assert back[0, 1:3].tolist() == [1.5, 200.25]
    np.save(tmp_path / "q.npy", np.array([[1.0, np.nan, -2.0]], np.float32))
    qd, qv = E.read_prediction(tmp_path / "q.npy")
    assert qv.tolist() == [[True, False, False]] and qd[0, 1] == 0


def test_evaluate_pred_dir_kitti2015_matches_metrics(tmp_path):
    samples = _fixture_samples()
    rng = np.random.default_rng(0)
    preds = []
    for s in samples:
        p = s["disp"][0].numpy() + rng.uniform(-5, 5, s["disp"].shape[1:]).astype(np.float32)
        p = np.clip(p, 0, None)
        io.write_kitti_disparity(tmp_path / "disp_0" / f"{s['meta']['name']}.png", p)
        preds.append(io.read_kitti_disparity(tmp_path / "disp_0" / f"{s['meta']['name']}.png")[0])
    res = E.evaluate(samples, lambda s: E.read_prediction(E.find_prediction(tmp_path, s["meta"]["name"])),
                     M.Kitti2015Protocol())
    # pixel-weighted over both images, as metrics.d1 pooled over the batch
    gt = torch.stack([s["disp"] for s in samples])
    pred = torch.from_numpy(np.stack(preds))[:, None]
    valid = torch.stack([s["valid"] for s in samples])
    noc = torch.stack([s["noc"] for s in samples])
    assert res["groups"]["All"]["D1-all"] == pytest.approx(100 * M.d1(pred, gt, valid))
    assert res["groups"]["Noc"]["D1-all"] == pytest.approx(100 * M.d1(pred, gt, noc))
    bg = valid & (torch.stack([s["obj_map"] for s in samples]) == 0)
    assert res["groups"]["All"]["D1-bg"] == pytest.approx(100 * M.d1(pred, gt, bg))
    assert res["groups"]["All"]["Density"] == 100.0
    table = E.format_table(res)
    assert "D1-bg" in table and "D1-all" in table and "Noc" in table


def test_format_table_kitti2012_and_json_nan(tmp_path):
    p = M.Kitti2012Protocol()
    for s in _fixture_samples():
        p.add(s["disp"][0].numpy() + 2.5, s)
    res = p.result()
    table = E.format_table(res)
    assert "Out@3px" in table and "Avg [px]" in table
    assert res["groups"]["Noc"]["Out-Noc@2px"] == 100.0 and res["groups"]["All"]["Avg-All"] == pytest.approx(2.5)
    path = E.write_json({"x": float("nan"), "y": np.float32(1.5), "z": [np.int64(3)]}, tmp_path / "a.json")
    assert json.loads(path.read_text()) == {"x": None, "y": 1.5, "z": [3]}


def test_eval_cli_synthetic_pred_dir(tmp_path, capsys):
    from pseudostereo.data.synthetic import SyntheticStereo

    ds = SyntheticStereo(n=2, seed=3, size=(48, 96))
    (tmp_path / "pred").mkdir()
    for s in ds:
        d = s["disp"][0].numpy().copy()
        d[:, ::7] += 4.0  # known error on every 7th column
        np.save(tmp_path / "pred" / f"{s['meta']['name']}.npy", d)
    rc = cli.main(["eval", "--dataset", "synthetic", "--num", "2", "--seed", "3", "--size", "48x96",
                   "--pred-dir", str(tmp_path / "pred"), "--json", str(tmp_path / "r.json"),
                   "--save-vis", str(tmp_path / "vis")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "synthetic" in out and "EPE" in out and "flanks" in out
    r = json.loads((tmp_path / "r.json").read_text())
    g = r["result"]["groups"]["All"]
    ncols = len(range(0, 96, 7))
    assert g["EPE"] == pytest.approx(4.0 * ncols / 96)
    assert g["3px"] == pytest.approx(100 * ncols / 96)
    assert r["source"] == {"pred_dir": str(tmp_path / "pred")} and r["versions"]["torch"] == torch.__version__
    assert "n-left" in r["result"]["groups"]["Flanks"]
    assert len(list((tmp_path / "vis").glob("*.png"))) == 2


def test_eval_cli_errors(tmp_path, capsys):
    assert cli.main(["eval", "--dataset", "synthetic", "--num", "1", "--pred-dir", str(tmp_path)]) == 2
    assert "no prediction for sample" in capsys.readouterr().err
    assert cli.main(["eval", "--dataset", "synthetic", "--pred-dir", str(tmp_path / "nope")]) == 2
    assert "--pred-dir" in capsys.readouterr().err
    assert cli.main(["eval", "--dataset", "synthetic", "--num", "1", "--size", "big",
                     "--pred-dir", str(tmp_path)]) == 2
    assert "--size" in capsys.readouterr().err
    assert cli.main(["eval", "--dataset", "synthetic", "--checkpoint", str(tmp_path / "x.pt")]) == 2
    assert "x.pt" in capsys.readouterr().err


def _tiny_checkpoint(path):
    from pseudostereo.checkpoint import save_checkpoint
    from pseudostereo.config import Config, ModelConfig, to_dict
    from pseudostereo.models import create_model

    torch.manual_seed(0)
    kwargs = {"max_disp": 32}
    model = create_model("tiny", **kwargs)
    cfg = Config()
    cfg.model = ModelConfig(name="tiny", kwargs=kwargs)
    save_checkpoint(path, {"config": to_dict(cfg), "model": model.state_dict(), "step": 0})
    return model.eval()


def test_eval_cli_checkpoint_matches_direct_model(tmp_path):
    pytest.importorskip("pseudostereo.checkpoint")
    model = _tiny_checkpoint(tmp_path / "tiny.pt")
    rc = cli.main(["eval", "--dataset", "synthetic", "--num", "1", "--seed", "5", "--size", "32x64",
                   "--checkpoint", str(tmp_path / "tiny.pt"), "--json", str(tmp_path / "r.json")])
    assert rc == 0
    r = json.loads((tmp_path / "r.json").read_text())
    from pseudostereo.data.synthetic import SyntheticStereo

    s = SyntheticStereo(n=1, seed=5, size=(32, 64))[0]
    with torch.no_grad():
        pred = model(s["left"][None], s["right"][None])
    assert r["result"]["groups"]["All"]["EPE"] == pytest.approx(M.epe(pred, s["disp"][None], s["valid"][None]),
                                                                rel=1e-5)
    assert r["source"]["checkpoint"].endswith("tiny.pt")


def test_export_kitti_writes_devkit_pngs_and_zip(tmp_path):
    samples = _fixture_samples(n=2, h=6, w=10)
    preds = {s["meta"]["name"]: np.linspace(0, 70000 / 256, 60, dtype=np.float32).reshape(6, 10)
             for s in samples}
    res = E.export_kitti(samples, lambda s: preds[s["meta"]["name"]], tmp_path / "sub")
    assert res["n"] == 2
    with zipfile.ZipFile(res["zip"]) as z:
        assert sorted(z.namelist()) == ["disp_0/000000_10.png", "disp_0/000001_10.png"]
    import cv2

    raw = cv2.imread(str(tmp_path / "sub" / "disp_0" / "000001_10.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.shape == (6, 10)
    assert raw[0, 0] == 1  # exact 0 is stored as 1 (valid)
    assert raw.max() == 65535  # clamped
    assert (raw > 0).all()  # a submission is dense
    bad = [dict(samples[0], meta={"name": "frame1"})]
    with pytest.raises(ValueError, match="NNNNNN_10"):
        E.export_kitti(bad, lambda s: preds["000000_10"], tmp_path / "bad")


# ---------------------------------------------------------------------------------------------- KITTI layout
def _write_kitti2015_fixture(root: Path, h=16, w=48):
    """Two training frames (occ + noc GT, obj_map) and two testing frames in the KITTI 2015 layout.
    GT: background 8 px on the left half rising to 30 px (an object, obj_map 1) on the right; sparse rows."""
    import cv2

    rng = np.random.default_rng(1)
    gts = []
    for split in ("training", "testing"):
        for i in range(2):
            name = f"{i:06d}_10.png"
            io.write_image(root / split / "image_2" / name, rng.random((3, h, w)))
            io.write_image(root / split / "image_3" / name, rng.random((3, h, w)))
            if split == "testing":
                continue
            d = np.full((h, w), 8.0 + i, np.float32)
            d[:, w // 2 :] = 30.0
            valid = np.ones((h, w), bool)
            valid[::3] = False  # rows without GT
            noc = valid.copy()
            noc[:, w // 2 - 6 : w // 2] = False  # hidden left of the object
            io.write_kitti_disparity(root / split / "disp_occ_0" / name, d, valid)
            io.write_kitti_disparity(root / split / "disp_noc_0" / name, d, noc)
            obj = np.zeros((h, w), np.uint8)
            obj[:, w // 2 :] = 1
            (root / split / "obj_map").mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(root / split / "obj_map" / name), obj)
            gts.append((d, valid, noc, obj))
    return gts


def test_eval_cli_kitti2015_fixture_layout(tmp_path):
    pytest.importorskip("pseudostereo.data.kitti")
    gts = _write_kitti2015_fixture(tmp_path / "kitti")
    preds = []
    for i, (d, _v, _n, _o) in enumerate(gts):
        p = d.copy()
        p[:, :4] += 5.0  # background outliers (5 px > 3 px and > 5 % of 8-9 px)
        p[:, -2:] += 2.0  # foreground: 2 px, not an outlier
        p[0, 10:20] = 0.0  # no estimate there: completed from its neighbours (both equal d)
        pv = np.ones_like(p, bool)
        pv[0, 10:20] = False
        io.write_kitti_disparity(tmp_path / "pred" / "disp_0" / f"{i:06d}_10.png", p, pv)
        preds.append(p)
    rc = cli.main(["eval", "--dataset", "kitti2015", "--root", str(tmp_path / "kitti"), "--pred-dir",
                   str(tmp_path / "pred"), "--json", str(tmp_path / "r.json")])
    assert rc == 0
    r = json.loads((tmp_path / "r.json").read_text())["result"]
    g = r["groups"]
    # hand count per image: GT rows = 16 - 6 = 10; bg outliers 4 px per row; fg pixels 24 per row
    n_all = 2 * 10 * 48
    assert g["All"]["n_pixels"] == n_all
    assert g["All"]["D1-all"] == pytest.approx(100 * 2 * 10 * 4 / n_all)
    assert g["All"]["D1-bg"] == pytest.approx(100 * 4 / 24) and g["All"]["D1-fg"] == 0.0
    assert g["Noc"]["D1-bg"] == pytest.approx(100 * 4 / 18)  # 6 bg pixels per row are occluded
    assert g["All"]["Density"] == 100.0  # row 0 (the holes) has no GT
    assert r["protocol"] == "kitti2015" and r["n_images"] == 2


def test_export_kitti_cli_fixture_and_round_trip(tmp_path):
    pytest.importorskip("pseudostereo.data.kitti")
    pytest.importorskip("pseudostereo.checkpoint")
    _write_kitti2015_fixture(tmp_path / "kitti")
    model = _tiny_checkpoint(tmp_path / "tiny.pt")
    rc = cli.main(["export-kitti", "--checkpoint", str(tmp_path / "tiny.pt"), "--root", str(tmp_path / "kitti"),
                   "--benchmark", "2015", "--out", str(tmp_path / "sub")])
    assert rc == 0
    with zipfile.ZipFile(tmp_path / "sub" / "submission.zip") as z:
        assert sorted(z.namelist()) == ["disp_0/000000_10.png", "disp_0/000001_10.png"]
    from pseudostereo.data import build_dataset

    s = build_dataset("kitti2015", root=tmp_path / "kitti", split="testing")[1]
    with torch.no_grad():
        ref = model(s["left"][None], s["right"][None])[0, 0].numpy()
    d, v = io.read_kitti_disparity(tmp_path / "sub" / "disp_0" / "000001_10.png")
    assert d.shape == (16, 48) and v.all()
    assert np.abs(d - np.maximum(ref, 1 / 256)).max() <= 1 / 512 + 1e-6  # the encoding's rounding
    # the submission folder evaluates as predictions (here against the training GT of the same names)
    assert cli.main(["eval", "--dataset", "kitti2015", "--root", str(tmp_path / "kitti"),
                     "--pred-dir", str(tmp_path / "sub")]) == 0


# ---------------------------------------------------------------------------------------------- shared data
needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason=f"shared data not found at {SHARED}")


@needs_shared
@pytest.mark.parametrize("bench", ["kitti2015", "kitti2012"])
def test_eval_shared_kitti_gt_as_prediction_and_sgbm(tmp_path, bench):
    pytest.importorskip("pseudostereo.data.kitti")
    from pseudostereo.data import build_dataset

    root = SHARED / bench
    ds = build_dataset(bench, root=root)
    for s in ds:  # the GT itself as a sparse submission: completion fills the rest, GT pixels score 0
        io.write_kitti_disparity(tmp_path / "gt" / f"{s['meta']['name']}.png", s["disp"][0], s["valid"][0])
    assert cli.main(["eval", "--dataset", bench, "--root", str(root), "--pred-dir", str(tmp_path / "gt"),
                     "--json", str(tmp_path / "gt.json")]) == 0
    g = json.loads((tmp_path / "gt.json").read_text())["result"]["groups"]
    if bench == "kitti2015":
        assert g["All"]["D1-all"] == 0.0 and g["All"]["Density"] == 100.0 and g["All"]["EPE"] == 0.0
    else:
        assert g["All"]["Out-All@2px"] == 0.0 and g["All"]["Avg-All"] == 0.0
    assert cli.main(["eval", "--dataset", bench, "--root", str(root), "--baseline", "sgbm", "--limit", "1",
                     "--json", str(tmp_path / "sgbm.json"), "--save-vis", str(tmp_path / "vis")]) == 0
    r = json.loads((tmp_path / "sgbm.json").read_text())
    grp = r["result"]["groups"]["All"]
    assert 0 < grp["Density"] < 100  # SGBM leaves its left border strip empty
    assert r["source"]["baseline"] == "opencv-sgbm"
    assert len(list((tmp_path / "vis").glob("*.png"))) == 1


@needs_shared
def test_eval_shared_sceneflow_and_middlebury_sgbm(tmp_path):
    pytest.importorskip("pseudostereo.data.sceneflow")
    pytest.importorskip("pseudostereo.data.middlebury")
    assert cli.main(["eval", "--dataset", "sceneflow", "--root", str(SHARED / "sceneflow"), "--baseline", "sgbm",
                     "--limit", "1", "--json", str(tmp_path / "sf.json")]) == 0
    r = json.loads((tmp_path / "sf.json").read_text())["result"]
    assert r["groups"]["All"]["n_pixels"] <= 960 * 540 and "192" in r["rule"]
    f = r["groups"]["Flanks"]
    assert f["n-left"] > 0 and f["n-right"] > 0 and f["EPE-ratio"] > 1  # SGBM fails left of occluders
    assert cli.main(["eval", "--dataset", "middlebury", "--root", str(SHARED / "middlebury_v2"), "--baseline",
                     "sgbm", "--sgbm-disp", "64", "--json", str(tmp_path / "mb.json")]) == 0
    g = json.loads((tmp_path / "mb.json").read_text())["result"]["groups"]
    assert set(g) >= {"nonocc", "all"} and g["all"]["n_images"] == 4
    assert g["nonocc"]["bad-1.0"] <= g["all"]["bad-1.0"]  # occluded pixels are harder for SGBM


def test_eval_cli_spring_fixture_half_and_full(tmp_path):
    pytest.importorskip("h5py")
    pytest.importorskip("pseudostereo.data.spring")
    h, w = 8, 16
    scene = tmp_path / "spring" / "train" / "0001"
    rng = np.random.default_rng(2)
    io.write_image(scene / "frame_left" / "frame_left_0001.png", rng.random((3, h, w)))
    io.write_image(scene / "frame_right" / "frame_right_0001.png", rng.random((3, h, w)))
    gt2 = np.full((2 * h, 2 * w), 6.0, np.float32)  # stored at twice the image resolution
    gt2[:2] = np.nan  # rows 0-1 of the stored map -> image row 0 has no GT
    io.write_dsp5(scene / "disp1_left" / "disp1_left_0001.dsp5", gt2)
    (tmp_path / "pred").mkdir()
    pred = np.full((h, w), 6.0, np.float32)
    pred[:, :4] = 10.0  # 4 px off in the first four columns
    np.save(tmp_path / "pred" / "0001_0001.npy", pred)
    assert cli.main(["eval", "--dataset", "spring", "--root", str(tmp_path / "spring"), "--pred-dir",
                     str(tmp_path / "pred"), "--json", str(tmp_path / "r.json")]) == 0
    r = json.loads((tmp_path / "r.json").read_text())
    g = r["result"]["groups"]["All"]
    assert g["n_pixels"] == (h - 1) * w and g["EPE"] == pytest.approx(4.0 * 4 / w)
    assert g["3px"] == pytest.approx(100 * 4 / w)
    assert "official" in r["result"]["rule"].lower()
    np.save(tmp_path / "pred" / "0001_0001.npy", pred[::2, ::2] / 2)  # the half-resolution prediction
    assert cli.main(["eval", "--dataset", "spring", "--half", "--root", str(tmp_path / "spring"), "--pred-dir",
                     str(tmp_path / "pred"), "--json", str(tmp_path / "h.json")]) == 0
    r = json.loads((tmp_path / "h.json").read_text())
    assert r["dataset_options"] == {"half": True}
    assert r["result"]["groups"]["All"]["EPE"] == pytest.approx(2.0 * 2 / (w // 2))


def test_eval_cli_limit_and_verbose(capsys):
    assert cli.main(["eval", "--dataset", "synthetic", "--num", "3", "--size", "32x64", "--baseline", "sgbm",
                     "--sgbm-disp", "16", "--limit", "2", "-v"]) == 0
    out = capsys.readouterr().out
    assert out.count("synthetic_s0_") == 2 and "synthetic: 2 images" in out
    assert cli.main(["eval", "--dataset", "synthetic", "--baseline", "sgbm", "--limit", "0"]) == 2
    assert "--limit" in capsys.readouterr().err
