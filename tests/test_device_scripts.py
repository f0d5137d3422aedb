"""The shell scripts: the GPU-machine scripts in benchmarks/ (a device call is too scarce to spend on a shell syntax
error), the emulation's sanitizer runner and CI's own; and the build stamp that decides whether gpu_all.sh may reuse
an extension instead of building it."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p for p in [*(ROOT / "benchmarks").glob("*.sh"), *(ROOT / "tests" / "emulated_cuda").glob("*.sh"),
                              ROOT / ".ci" / "run"] if p.is_file())
pytestmark = pytest.mark.skipif(not SCRIPTS or shutil.which("bash") is None, reason="needs the checkout and bash")


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_script_parses(script):
    subprocess.run(["bash", "-n", str(script)], check=True, capture_output=True)


def _stamp(tree: Path, arch: str = "9.0") -> str:
    env = {"PATH": "/usr/bin:/bin", "PYTHON": sys.executable, "TORCH_CUDA_ARCH_LIST": arch}
    out = subprocess.run(["bash", str(tree / "benchmarks" / "ext_stamp.sh")], check=True, capture_output=True,
                         text=True, env=env)
    return out.stdout.strip()


def test_build_stamp_follows_sources_torch_and_arch(tmp_path):
    import torch

    tree = tmp_path / "tree"
    shutil.copytree(ROOT / "csrc", tree / "csrc")
    shutil.copy(ROOT / "setup.py", tree / "setup.py")
    (tree / "benchmarks").mkdir()
    shutil.copy(ROOT / "benchmarks" / "ext_stamp.sh", tree / "benchmarks" / "ext_stamp.sh")
    first = _stamp(tree)
    assert first.startswith(f"torch={torch.__version__} arch=9.0 sources=")
    assert _stamp(tree) == first
    assert _stamp(tree, arch="8.0") != first
    header = tree / "csrc" / "render_common.h"
    header.write_text(header.read_text() + "\n// changed\n")
    changed = _stamp(tree)
    assert changed != first
    (tree / "csrc" / "cuda" / "new.cuh").write_text("#pragma once\n")
    added = _stamp(tree)
    assert added not in (first, changed)
    (tree / "setup.py").write_text((tree / "setup.py").read_text() + "\n# changed\n")
    assert _stamp(tree) not in (first, changed, added)


def test_sweep_fill_parses_its_shapes_and_tables(capsys):
    """benchmarks/sweep_fill.py, the tool that sets auto's row thresholds, on what a CPU machine can check: its
    shape and mode arguments and its tables (the timings need a GPU)."""
    import argparse

    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import sweep_fill
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    assert sweep_fill.parse_shape("8x3x256x512") == (8, 3, 256, 512)
    for bad in ("8x3", "8x3x256x0", "8x3xax512"):
        with pytest.raises(argparse.ArgumentTypeError, match="expected BxCxHxW"):
            sweep_fill.parse_shape(bad)
    assert sweep_fill.parse_mode("fused") == ("fused", None, None, None, None, None)
    assert sweep_fill.parse_mode("fused:6") == ("fused", 6, None, None, None, None)
    assert sweep_fill.parse_mode("split:8:3") == ("split", 8, 3, None, None, None)
    assert sweep_fill.parse_mode("split::4") == ("split", None, 4, None, None, None)
    assert sweep_fill.parse_mode("split:::128") == ("split", None, None, 128, None, None)
    assert sweep_fill.parse_mode("split::8:256") == ("split", None, 8, 256, None, None)
    assert sweep_fill.parse_mode("split::::rows") == ("split", None, None, None, "rows", None)
    assert sweep_fill.parse_mode("split::8:128:band") == ("split", None, 8, 128, "band", None)
    assert sweep_fill.parse_mode("split:::::warp") == ("split", None, None, None, None, "warp")
    assert sweep_fill.parse_mode("split::::rows:band") == ("split", None, None, None, "rows", "band")
    for bad in ("fused:", "fused:0", "fused:257", "fused:x", "split::", "split:1:2:3", "split:4:0", "split:::64",
                "split:1:2:128:4", "split:::", "split::::fused", "split::::", "split:1:2:128:rows:5",
                "split:::::tile", "split:::::", "split:1:2:128:rows:warp:x"):
        with pytest.raises(argparse.ArgumentTypeError, match="MODE\\[:ROWS"):
            sweep_fill.parse_mode(bad)
    result = dict(shape="8x3x256x512", rows=2048, times={"pixel": (60e-6, 190e-6), "term": (80e-6, 140e-6)})
    sweep_fill.print_table("forward", [result], ["pixel", "term"])
    sweep_fill.print_table("backward", [result], ["pixel", "term"])
    out = capsys.readouterr().out.splitlines()
    fwd, bwd = out[out.index("### forward") + 3], out[out.index("### backward") + 3]
    assert "60.0 us (1.00x)" in fwd and "80.0 us (1.33x)" in fwd and fwd.rstrip(" |").endswith("pixel")
    assert "140.0 us (0.74x)" in bwd and bwd.rstrip(" |").endswith("term")


def test_ab_ext_times_both_builds_and_restores_the_new_one(tmp_path):
    """benchmarks/ab_ext.sh on a CPU machine: a stand-in for sweep_fill.py (on the PATH's `python`) writes the
    timings of whichever build is in place, so the test checks that each round runs under each build, that the
    working tree's build is back in place afterwards, and the summary's ratios."""
    tree = tmp_path / "tree"
    (tree / "benchmarks").mkdir(parents=True)
    (tree / "pseudostereo").mkdir()
    shutil.copy(ROOT / "benchmarks" / "ab_ext.sh", tree / "benchmarks" / "ab_ext.sh")
    (tree / "pseudostereo" / "_C.abi3.so").write_text("new\n")
    (tmp_path / "base.so").write_text("base\n")
    # the stand-in: forward 50 us under the new build, 100 us under the base; backward 80 us under both
    (tree / "benchmarks" / "sweep_fill.py").write_text(
        "import json, sys\n"
        "build = open('pseudostereo/_C.abi3.so').read().strip()\n"
        "path = sys.argv[sys.argv.index('--json') + 1]\n"
        "shapes = sys.argv[sys.argv.index('--shapes') + 1:sys.argv.index('--rounds')]\n"
        "fwd = 50e-6 if build == 'new' else 100e-6\n"
        "res = [dict(shape=s, rows=1, times={'pixel': [fwd, 80e-6]}) for s in shapes]\n"
        "json.dump(dict(card='stand-in', torch='x', cuda='y', fill_iters=4, rounds=1, results=res), open(path, 'w'))\n"
        "print('swept under', build)\n")
    bindir = tmp_path / "bin"
    bindir.mkdir()
    (bindir / "python").symlink_to(sys.executable)
    out = tmp_path / "out"
    env = {"PATH": f"{bindir}:/usr/bin:/bin", "OUT": str(out), "AB_SHAPES": "1x3x8x8 2x3x8x8"}
    subprocess.run(["bash", str(tree / "benchmarks" / "ab_ext.sh"), str(tmp_path / "base.so"), "pixel"], check=True,
                   capture_output=True, text=True, env=env)
    assert (tree / "pseudostereo" / "_C.abi3.so").read_text() == "new\n"
    text = (out / "ab.txt").read_text()
    assert text.count("swept under new") == 2 and text.count("swept under base") == 2
    rows = [line for line in text.splitlines() if line.startswith("| 1x3x8x8 |") or line.startswith("| 2x3x8x8 |")]
    assert len(rows) == 2
    for row in rows:
        assert "| 50.0 us | 100.0 us | 0.500 | 80.0 us | 80.0 us | 1.000 |" in row
    assert (out / "ab.tgz").is_file()
    missing = subprocess.run(["bash", str(tree / "benchmarks" / "ab_ext.sh"), str(tmp_path / "none.so")],
                             capture_output=True, text=True, env=env)
    assert missing.returncode == 2 and "BASE_SO" in missing.stderr
