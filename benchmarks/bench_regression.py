"""Microbenchmark of soft_argmin_upsample (PSMNet's disparity regression): kernel against the reference.

    python benchmarks/bench_regression.py                   # CPU (2 threads) and CUDA if present
    python benchmarks/bench_regression.py --device cuda --json out.json

The op upsamples a [B, d, h, w] cost trilinearly to [B, D, H, W] and takes the soft-argmin over the D planes.
The reference (``pseudostereo.reference.soft_argmin_upsample``) is ``F.interpolate`` + softmax + expectation,
which stores the [B, D, H, W] volume; the kernel never does. For each shape: forward and backward (of the
sum of the output) median times, the speedup over the reference measured in the same run, and the peak memory
above the inputs on CUDA. CUDA times use CUDA events.
"""
from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_models import Timer  # noqa: E402
from pseudostereo import ops, reference  # noqa: E402

#: name -> (cost shape [B, d, h, w], output (D, H, W)): PSMNet at the paper's batch and at a KITTI frame
SHAPES = {
    "psmnet-train": ((8, 48, 64, 128), (192, 256, 512)),
    "psmnet-kitti": ((1, 48, 96, 312), (192, 384, 1248)),
    "small": ((2, 48, 16, 32), (192, 64, 128)),
}


def timed(fn, device, warmup, iters):
    """Median seconds of ``fn`` (CUDA events on a GPU, perf_counter on the CPU; bench_models.Timer)."""
    return statistics.median(Timer(torch.device(device))(fn, warmup, iters)) / 1e3


def bench(device, name, iters):
    (shape, size) = SHAPES[name]
    cost = torch.randn(shape, device=device) * 3
    grad = torch.ones(shape[0], 1, *size[1:], device=device)
    rows = []
    for impl, fn in (("reference", reference.soft_argmin_upsample),
                     ("kernel", torch.ops.pseudostereo.soft_argmin_upsample)):
        c = cost.clone().requires_grad_()
        fwd = timed(lambda: fn(cost, *size), device, 2, iters)

        def backward():
            torch.autograd.grad(fn(c, *size), c, grad)

        fwd_bwd = timed(backward, device, 1, iters)
        peak = None
        if device == "cuda":
            torch.cuda.synchronize()
            torch.cuda.reset_peak_memory_stats()
            base = torch.cuda.memory_allocated()
            backward()
            torch.cuda.synchronize()
            peak = (torch.cuda.max_memory_allocated() - base) / 2**30
        rows.append({"shape": name, "impl": impl, "fwd_s": fwd, "bwd_s": max(fwd_bwd - fwd, 0.0),
                     "fwd_bwd_s": fwd_bwd, "peak_gib": peak})
    for r in rows:
        r["speedup_fwd"] = rows[0]["fwd_s"] / r["fwd_s"]
        r["speedup_fwd_bwd"] = rows[0]["fwd_bwd_s"] / r["fwd_bwd_s"]
    return rows


def fmt(s):
    return f"{s * 1e3:.3f} ms" if s < 1 else f"{s:.2f} s"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", choices=["cpu", "cuda", "all"], default="all")
    p.add_argument("--shapes", default=None, help=f"comma list of {','.join(SHAPES)} (default: all on cuda, "
                   "small and psmnet-train on cpu)")
    p.add_argument("--threads", type=int, default=2, help="CPU threads (CI machines have 2 cores)")
    p.add_argument("--iters", type=int, default=None, help="timed iterations (default: 20 cuda, 3 cpu)")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    if not ops.HAS_EXTENSION:
        p.error(f"pseudostereo._C is not built ({ops.EXTENSION_ERROR}); nothing to compare the reference with")
    devices = ["cpu", "cuda"] if args.device == "all" else [args.device]
    if "cuda" in devices and not (torch.cuda.is_available() and ops.extension_has_cuda()):
        if args.device == "cuda":
            p.error("--device cuda needs a GPU and the extension's CUDA kernel")
        devices.remove("cuda")
    torch.set_num_threads(args.threads)
    results = []
    for device in devices:
        names = args.shapes.split(",") if args.shapes else (list(SHAPES) if device == "cuda"
                                                            else ["small", "psmnet-train"])
        for n in names:
            if n not in SHAPES:
                p.error(f"--shapes: unknown shape {n!r} (use {', '.join(SHAPES)})")
        where = torch.cuda.get_device_name() if device == "cuda" else f"{platform.processor() or 'cpu'}, " \
            f"{args.threads} threads"
        print(f"\n## {device}: {where}; torch {torch.__version__}")
        print("| shape | cost -> volume | impl | forward | backward | speedup fwd | speedup fwd+bwd | peak GiB |")
        print("|---|---|---|---|---|---|---|---|")
        for n in names:
            shape, size = SHAPES[n]
            for r in bench(device, n, args.iters or (20 if device == "cuda" else 3)):
                r["device"] = device
                results.append(r)
                peak = "-" if r["peak_gib"] is None else f"{r['peak_gib']:.2f}"
                print(f"| {n} | {'x'.join(map(str, shape))} -> {'x'.join(map(str, size))} | {r['impl']} | "
                      f"{fmt(r['fwd_s'])} | {fmt(r['bwd_s'])} | {r['speedup_fwd']:.1f}x | "
                      f"{r['speedup_fwd_bwd']:.1f}x | {peak} |", flush=True)
    if args.json:
        args.json.write_text(json.dumps({"torch": torch.__version__, "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
