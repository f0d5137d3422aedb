"""`pseudostereo make-synthetic` writes a set every KITTI 2015 reader can read."""
from __future__ import annotations

import json

import cv2
import numpy as np
import torch

from pseudostereo.cli import main
from pseudostereo.data import build_dataset
from pseudostereo.data.synthetic import SyntheticConfig, generate_sample


def test_make_synthetic_writes_kitti2015_layout(tmp_path, capsys):
    out = tmp_path / "syn"
    assert main(["make-synthetic", str(out), "--n", "2", "--seed", "3", "--size", "32", "64"]) == 0
    t = out / "training"
    for d in ("image_2", "image_3", "disp_occ_0", "disp_noc_0", "obj_map"):
        assert sorted(p.name for p in (t / d).iterdir()) == ["000000_10.png", "000001_10.png"], d
    raw = cv2.imread(str(t / "disp_occ_0" / "000001_10.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.shape == (32, 64) and (raw > 0).all()
    ref = generate_sample(3, 1, SyntheticConfig(size=(32, 64)))
    s = build_dataset("kitti2015", root=out)[1]
    assert torch.equal(s["left"], ref["left"]) and torch.equal(s["right"], ref["right"])  # 8-bit already
    assert (s["disp"] - ref["disp"]).abs().max() <= 0.5 / 256 + 1e-6
    assert torch.equal(s["noc"], ref["noc"]) and torch.equal(s["obj_map"], ref["obj_map"])
    rec = json.loads((out / "synthetic.json").read_text())
    assert rec["seed"] == 3 and rec["n"] == 2 and rec["config"]["size"] == [32, 64]
    assert "wrote 2 synthetic scenes" in capsys.readouterr().out
    # a second run refuses to overwrite, unless asked
    assert main(["make-synthetic", str(out), "--n", "1", "--size", "32", "64"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main(["make-synthetic", str(out), "--n", "1", "--size", "32", "64", "--overwrite", "--no-camera"]) == 0


def test_make_synthetic_bad_arguments(tmp_path, capsys):
    assert main(["make-synthetic", str(tmp_path / "a"), "--n", "0"]) == 2
    assert "--n must be >= 1" in capsys.readouterr().err
    assert main(["make-synthetic", str(tmp_path / "b"), "--n", "1", "--size", "4", "4"]) == 2
    assert "size" in capsys.readouterr().err
