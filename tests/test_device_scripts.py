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
    shape argument and its tables (the timings need a GPU)."""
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
    result = dict(shape="8x3x256x512", rows=2048, times={"pixel": (60e-6, 190e-6), "term": (80e-6, 140e-6)})
    sweep_fill.print_table("forward", [result], ["pixel", "term"])
    sweep_fill.print_table("backward", [result], ["pixel", "term"])
    out = capsys.readouterr().out.splitlines()
    fwd, bwd = out[out.index("### forward") + 3], out[out.index("### backward") + 3]
    assert "60.0 us (1.00x)" in fwd and "80.0 us (1.33x)" in fwd and fwd.rstrip(" |").endswith("pixel")
    assert "140.0 us (0.74x)" in bwd and bwd.rstrip(" |").endswith("term")
