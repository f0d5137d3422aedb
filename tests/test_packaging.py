"""The source distribution carries everything the extension build needs (setup.py names only the .cpp/.cu
files; the headers come from MANIFEST.in)."""
from __future__ import annotations

import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(not (ROOT / "setup.py").is_file(), reason="needs the source checkout")
def test_sdist_carries_every_extension_source_and_header(tmp_path):
    # a fresh egg-info: setuptools would otherwise reuse the file list (SOURCES.txt) of an earlier build
    egg = tmp_path / "egg"
    egg.mkdir()
    subprocess.run([sys.executable, "setup.py", "-q", "egg_info", "--egg-base", str(egg), "sdist", "-d", str(tmp_path)],
                   cwd=ROOT, check=True, capture_output=True)
    (archive,) = tmp_path.glob("pseudostereo-*.tar.gz")
    with tarfile.open(archive) as tar:
        packed = {Path(*Path(name).parts[1:]).as_posix() for name in tar.getnames()}
    wanted = {p.relative_to(ROOT).as_posix() for p in (ROOT / "csrc").rglob("*")
              if p.suffix in {".h", ".cuh", ".cpp", ".cu"}}
    assert any(w.endswith(".cuh") for w in wanted) and "csrc/render_common.h" in wanted
    assert wanted - packed == set()
    assert {"setup.py", "pyproject.toml", "README.md", "MANIFEST.in"} <= packed
