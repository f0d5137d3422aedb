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
