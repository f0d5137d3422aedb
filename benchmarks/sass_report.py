"""Static SASS of the CUDA kernels per source line, on a machine without a GPU.

Compiles one CUDA source of csrc/ (default csrc/cuda/render_kernel.cu, every dtype's kernels) to a cubin with the
build's code-generation flags (setup.py's -O3 --fmad=false -lineinfo) for one architecture, disassembles it with
nvdisasm -g, and reports for each kernel whose demangled name matches --kernel (a regular expression):
ptxas's registers and spills, the instruction count, the opcode mix, where the spills are (STL / LDL by source
line), and the source lines with the most instructions (or each line of --lines FILE:FIRST-LAST). These are
static counts, what the code is and not how often it runs: on a GPU, gpu_all.sh's ncu_source says where the
warps wait. Needs nvcc (CUDA_HOME or /usr/local/cuda) and nvdisasm (on the PATH, $NVDISASM, in CUDA_HOME, or from
the pip wheel nvidia-cuda-nvdisasm), and the headers of the torch it runs under: a CUDA build's for the .cu files
(they include c10/cuda; benchmarks/prebuild_device_ext.sh makes a venv with one), a CPU build's suffice for a
source that includes only headers of csrc/cuda and an explicit instantiation.

    $VENV/bin/python benchmarks/sass_report.py --kernel 'render_fused_kernel<float, float>'     # about 3 min
    $VENV/bin/python benchmarks/sass_report.py --kernel 'render_fused_kernel<float, float>' \
        --lines fused_forward.cuh:180-270                       # VENV: a CUDA build of torch, such as 2.11.0+cu130
"""
from __future__ import annotations

import argparse
import collections
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLAGS = ["-O3", "--fmad=false", "-lineinfo", "-std=c++17", "--expt-relaxed-constexpr"]  # setup.py's, for codegen
LINE = re.compile(r'//## File "(?P<file>[^"]+)", line (?P<line>\d+)')
INSTR = re.compile(r"^\s+/\*[0-9a-f]+\*/\s+(?:@!?U?P[T0-9]+\s+)?(?P<op>[A-Z0-9_]+(?:\.[A-Z0-9_]+)*)")
SECTION = re.compile(r"^\s*\.section\s+\.text\.(?P<name>[^,\s]+)")


def parse_sass(text):
    """{mangled kernel name: [(source file name, line, opcode), ...]} from `nvdisasm -g` output."""
    kernels, current, where = {}, None, ("?", 0)
    for raw in text.splitlines():
        m = SECTION.match(raw)
        if m:
            current, where = kernels.setdefault(m.group("name"), []), ("?", 0)
            continue
        m = LINE.search(raw)
        if m:
            where = (Path(m.group("file")).name, int(m.group("line")))
            continue
        m = INSTR.match(raw)
        if m and current is not None:
            current.append((*where, m.group("op")))
    return kernels


def parse_ptxas(text):
    """{mangled name: {"registers": n, "spill_stores": bytes, "spill_loads": bytes}} from `ptxas -v` output."""
    info, name = {}, None
    for raw in text.splitlines():
        m = re.search(r"Compiling entry function '([^']+)'|Function properties for (\S+)", raw)
        if m:
            name = m.group(1) or m.group(2)
            info.setdefault(name, {})
            continue
        m = re.search(r"(\d+) bytes spill stores, (\d+) bytes spill loads", raw)
        if m and name:
            info[name].update(spill_stores=int(m.group(1)), spill_loads=int(m.group(2)))
            continue
        m = re.search(r"Used (\d+) registers", raw)
        if m and name:
            info[name]["registers"] = int(m.group(1))
    return info


def demangle(names):
    if not names or shutil.which("c++filt") is None:
        return {n: n for n in names}
    out = subprocess.run(["c++filt"], input="\n".join(names), capture_output=True, text=True, check=True).stdout
    return dict(zip(names, out.splitlines()))


def report(instrs, ptxas, top=25, lines=None):
    """The text report of one kernel's instructions [(file, line, opcode)] and its ptxas line."""
    out = []
    if ptxas:
        out.append(f"ptxas: {ptxas.get('registers', '?')} registers, spill stores {ptxas.get('spill_stores', '?')} "
                   f"bytes, spill loads {ptxas.get('spill_loads', '?')} bytes")
    out.append(f"instructions: {len(instrs)}")
    mix = collections.Counter(op.split(".")[0] for _, _, op in instrs)
    out.append("opcodes: " + ", ".join(f"{op} {n}" for op, n in mix.most_common(16)))
    wide = collections.Counter(op for _, _, op in instrs
                               if op.startswith(("ATOM", "RED", "LDG", "STG", "LDS", "STS", "LDL", "STL", "BAR", "CALL")))
    out.append("memory, atomics, barriers, calls: " + ", ".join(f"{op} {n}" for op, n in sorted(wide.items())))
    spills = [(f, ln, op) for f, ln, op in instrs if op.startswith(("STL", "LDL"))]
    out.append("spill instructions: " + (", ".join(f"{op} at {f}:{ln}" for f, ln, op in spills) or "none"))
    per_line = collections.Counter((f, ln) for f, ln, _ in instrs)
    if lines:
        name, first, last = lines
        out.append(f"instructions per line of {name}:{first}-{last}:")
        src = _source_lines(name)
        for ln in range(first, last + 1):
            text = src[ln - 1].rstrip() if src and ln <= len(src) else ""
            out.append(f"{per_line.get((name, ln), 0):6d}  {ln:5d}  {text[:100]}")
    else:
        out.append(f"the {top} lines with the most instructions:")
        for (f, ln), n in per_line.most_common(top):
            out.append(f"{n:6d}  {f}:{ln}")
    return "\n".join(out)


def _source_lines(name):
    hits = sorted(ROOT.glob(f"csrc/**/{name}"))
    return hits[0].read_text().splitlines() if hits else None


def find_nvdisasm(cuda_home):
    for cand in (os.environ.get("NVDISASM"), shutil.which("nvdisasm"), str(Path(cuda_home) / "bin" / "nvdisasm")):
        if cand and Path(cand).is_file():
            return cand
    try:  # the pip wheel nvidia-cuda-nvdisasm puts it under site-packages/nvidia/cu*/bin
        import nvidia

        for base in nvidia.__path__:
            hits = sorted(Path(base).glob("cu*/bin/nvdisasm"))
            if hits:
                return str(hits[-1])
    except ImportError:
        pass
    return None


def parse_lines(text):
    m = re.fullmatch(r"([^:]+):(\d+)-(\d+)", text)
    if not m or int(m.group(2)) > int(m.group(3)) or int(m.group(2)) < 1:
        raise argparse.ArgumentTypeError(f"expected FILE:FIRST-LAST, such as fused_forward.cuh:180-270, got '{text}'")
    return m.group(1), int(m.group(2)), int(m.group(3))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--source", type=Path, default=ROOT / "csrc" / "cuda" / "render_kernel.cu")
    p.add_argument("--kernel", default=".", help="regular expression on the demangled kernel names (default: all)")
    p.add_argument("--arch", default="sm_90")
    p.add_argument("--top", type=int, default=25)
    p.add_argument("--lines", type=parse_lines, default=None, help="FILE:FIRST-LAST, every line's count")
    args = p.parse_args(argv)
    if not args.source.is_file():
        sys.exit(f"sass_report.py: --source {args.source} is not a file")
    cuda_home = os.environ.get("CUDA_HOME", "/usr/local/cuda")
    nvcc = Path(cuda_home) / "bin" / "nvcc"
    if not nvcc.is_file():
        sys.exit(f"sass_report.py: no nvcc at {nvcc} (set CUDA_HOME)")
    nvdisasm = find_nvdisasm(cuda_home)
    if nvdisasm is None:
        sys.exit("sass_report.py: no nvdisasm (set NVDISASM, or pip install nvidia-cuda-nvdisasm)")
    import torch
    from torch.utils import cpp_extension

    includes = [*cpp_extension.include_paths(), sysconfig.get_paths()["include"], str(ROOT / "csrc")]
    abi = int(torch._C._GLIBCXX_USE_CXX11_ABI)
    with tempfile.TemporaryDirectory() as tmp:
        cubin = Path(tmp) / "k.cubin"
        cmd = [str(nvcc), *FLAGS, f"-arch={args.arch}", "-Xptxas", "-v", "-cubin", "-o", str(cubin),
               f"-D_GLIBCXX_USE_CXX11_ABI={abi}", *(f"-I{i}" for i in includes), str(args.source)]
        built = subprocess.run(cmd, capture_output=True, text=True)
        if built.returncode != 0:
            sys.exit(f"sass_report.py: nvcc failed:\n{built.stderr[-4000:]}")
        sass = subprocess.run([nvdisasm, "-g", "-c", str(cubin)], capture_output=True, text=True)
        if sass.returncode != 0:
            sys.exit(f"sass_report.py: nvdisasm failed:\n{sass.stderr[-2000:]}")
    kernels, ptxas = parse_sass(sass.stdout), parse_ptxas(built.stderr + built.stdout)
    names = demangle(sorted(kernels))
    pattern = re.compile(args.kernel)
    chosen = [n for n in sorted(kernels) if pattern.search(names[n])]
    if not chosen:
        sys.exit(f"sass_report.py: no kernel of {args.source.name} matches --kernel {args.kernel!r}")
    print(f"# {args.source.relative_to(ROOT) if args.source.is_relative_to(ROOT) else args.source}, {args.arch}, "
          f"nvcc {' '.join(FLAGS)}")
    for n in chosen:
        print(f"\n## {names[n]}\n{report(kernels[n], ptxas.get(n), args.top, args.lines)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
