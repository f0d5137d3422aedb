"""benchmarks/sass_report.py, the static SASS report that lets a machine without a GPU see what a kernel change does
to registers, spills and instructions: its parsers on a sample of nvdisasm and ptxas output (everywhere), and the
whole report on a small kernel where nvcc and nvdisasm are found (skipped otherwise, as on CI's machine, which has
nvcc but no nvdisasm)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
try:
    import sass_report
finally:
    sys.path.remove(str(ROOT / "benchmarks"))

SASS = """\
\t.target\tsm_90

//--------------------- .text._Z3fooPf --------------------------
\t.section\t.text._Z3fooPf,"ax",@progbits
_Z3fooPf:
.text._Z3fooPf:
\t//## File "/src/csrc/cuda/a.cuh", line 10
        /*0000*/                   LDC R1, c[0x0][0x28] ;
        /*0010*/                   STL [R1], RZ ;
\t//## File "/src/csrc/cuda/a.cuh", line 12 inlined at "/src/csrc/cuda/b.cu", line 3
        /*0020*/              @!P2 ATOMS.CAST.SPIN.64 P0, [R2], R4, R6 ;
        /*0030*/               @P0 LDL R7, [R1] ;
        /*0040*/                   EXIT ;
.L_x_0:
//--------------------- .text._Z3barv --------------------------
\t.section\t.text._Z3barv,"ax",@progbits
\t//## File "/src/csrc/cuda/a.cuh", line 20
        /*0000*/                   BAR.SYNC.DEFER_BLOCKING 0x0 ;
        /*0010*/                   EXIT ;
"""

PTXAS = """\
ptxas info    : Compiling entry function '_Z3fooPf' for 'sm_90'
ptxas info    : Function properties for _Z3fooPf
    8 bytes stack frame, 4 bytes spill stores, 4 bytes spill loads
ptxas info    : Used 40 registers, used 0 barriers, 8 bytes cumulative stack size
ptxas info    : Compiling entry function '_Z3barv' for 'sm_90'
ptxas info    : Function properties for _Z3barv
    0 bytes stack frame, 0 bytes spill stores, 0 bytes spill loads
ptxas info    : Used 6 registers, used 1 barriers
"""


def test_parsers_and_report_on_a_sample():
    kernels = sass_report.parse_sass(SASS)
    assert sorted(kernels) == ["_Z3barv", "_Z3fooPf"]
    assert kernels["_Z3fooPf"] == [("a.cuh", 10, "LDC"), ("a.cuh", 10, "STL"), ("a.cuh", 12, "ATOMS.CAST.SPIN.64"),
                                   ("a.cuh", 12, "LDL"), ("a.cuh", 12, "EXIT")]
    assert kernels["_Z3barv"] == [("a.cuh", 20, "BAR.SYNC.DEFER_BLOCKING"), ("a.cuh", 20, "EXIT")]
    ptxas = sass_report.parse_ptxas(PTXAS)
    assert ptxas["_Z3fooPf"] == dict(registers=40, spill_stores=4, spill_loads=4)
    assert ptxas["_Z3barv"] == dict(registers=6, spill_stores=0, spill_loads=0)
    text = sass_report.report(kernels["_Z3fooPf"], ptxas["_Z3fooPf"], top=2)
    assert "ptxas: 40 registers, spill stores 4 bytes, spill loads 4 bytes" in text
    assert "instructions: 5" in text
    assert "spill instructions: STL at a.cuh:10, LDL at a.cuh:12" in text
    assert "ATOMS.CAST.SPIN.64 1" in text
    assert text.splitlines()[-2:] == ["     3  a.cuh:12", "     2  a.cuh:10"]
    ranged = sass_report.report(kernels["_Z3fooPf"], None, lines=("a.cuh", 10, 12)).splitlines()
    assert [line.split()[:2] for line in ranged[-3:]] == [["2", "10"], ["0", "11"], ["3", "12"]]


def test_lines_argument_is_checked():
    import argparse

    assert sass_report.parse_lines("fused_forward.cuh:180-270") == ("fused_forward.cuh", 180, 270)
    for bad in ("fused_forward.cuh", "f.cuh:9-3", "f.cuh:0-3", "f.cuh:a-b"):
        with pytest.raises(argparse.ArgumentTypeError, match="FILE:FIRST-LAST"):
            sass_report.parse_lines(bad)


def test_report_of_a_compiled_kernel(tmp_path):
    cuda_home = os.environ.get("CUDA_HOME", "/usr/local/cuda")
    if not (Path(cuda_home) / "bin" / "nvcc").is_file():
        pytest.skip("no nvcc")
    if sass_report.find_nvdisasm(cuda_home) is None:
        pytest.skip("no nvdisasm (NVDISASM, the PATH, CUDA_HOME or the pip wheel nvidia-cuda-nvdisasm)")
    source = tmp_path / "k.cu"
    source.write_text(
        "__global__ void zmax(unsigned long long* keys, const unsigned long long* v, int n) {\n"
        "  extern __shared__ unsigned long long s[];\n"
        "  for (int i = threadIdx.x; i < n; i += blockDim.x) atomicMax(s + (v[i] & 255), v[i]);\n"
        "  __syncthreads();\n"
        "  if (threadIdx.x < 256) keys[threadIdx.x] = s[threadIdx.x];\n"
        "}\n")
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "sass_report.py"), "--source", str(source),
                          "--kernel", "zmax", "--lines", "k.cu:1-6"], capture_output=True, text=True, check=True).stdout
    assert "## zmax(unsigned long long*, unsigned long long const*, int)" in out
    assert "ptxas: " in out and " registers, spill stores 0 bytes" in out
    assert "ATOMS" in out and "BAR.SYNC" in out
    counts = {int(line.split()[1]): int(line.split()[0]) for line in out.splitlines()[-6:]}
    assert counts[3] > 0 and counts[2] == 0
    missing = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "sass_report.py"), "--source", str(source),
                              "--kernel", "nothing"], capture_output=True, text=True)
    assert missing.returncode != 0 and "matches --kernel 'nothing'" in missing.stderr
