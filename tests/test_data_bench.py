"""benchmarks/bench_data.py runs end to end at smoke-test size and writes its JSON."""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path


def test_bench_data_quick(tmp_path, capsys):
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_data.py"
    spec = importlib.util.spec_from_file_location("bench_data", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "b.json"
    assert mod.main(["--quick", "--kitti-root", str(tmp_path / "no_kitti"), "--json", str(out)]) == 0
    rec = json.loads(out.read_text())
    rows = rec["throughput"]
    assert {r["workers"] for r in rows} == {0, 1} and all(r["samples_per_s"] > 0 for r in rows)
    assert set(rec["occlusion"]) >= {"iou_occluded", "iou_visible", "missed_outside", "false_collision"}
    text = capsys.readouterr().out
    assert "samples/s" in text and "kitti_crops rows skipped" in text
