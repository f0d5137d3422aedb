"""Microbenchmark of the render op: kernel against the pure-PyTorch reference, forward and backward.

    python benchmarks/bench_render.py                       # CPU (2 threads) and CUDA if present
    python benchmarks/bench_render.py --device cuda --json out.json

Prints one table per device: shape, implementation, forward / backward median time, speedup over the
reference measured in the same run, and effective bandwidth (the op's bytes: inputs read once, outputs
written once) against a plain copy measured in the same run. On CUDA, kernel times are taken from CUDA-graph
replays (launch overhead excluded; "eager" is also shown) over several rotating input sets, so the inputs do
not sit in L2 between iterations.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pseudostereo  # noqa: E402
from pseudostereo import ops, reference  # noqa: E402
from pseudostereo.testing import random_render_inputs  # noqa: E402

SHAPES = {"train": (8, 3, 256, 512), "kitti": (2, 3, 375, 1242), "large": (16, 3, 1024, 2048)}


def op_bytes(b, c, h, w, itemsize=4):
    n = b * h * w
    fwd = (n * c + n) * itemsize + (n * c + n) * itemsize + 2 * n  # image+disp in, rendered+rdisp+masks out
    bwd = (n * c + 2 * n) * itemsize + 2 * n + (n * c + n) * itemsize  # grads+disp+masks in, grads out
    return fwd, bwd


def sync(device):
    if device == "cuda":
        torch.cuda.synchronize()


def time_host(fn, device, warmup, iters):
    for _ in range(warmup):
        fn()
    sync(device)
    times = []
    for _ in range(iters):
        t0 = time.perf_counter()
        fn()
        sync(device)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def time_cuda_events(fn, warmup, iters):
    for _ in range(warmup):
        fn()
    torch.cuda.synchronize()
    times = []
    for _ in range(iters):
        start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
        start.record()
        fn()
        end.record()
        end.synchronize()
        times.append(start.elapsed_time(end) / 1e3)
    return statistics.median(times)


def time_cuda_graph(fns, replays=20):
    """Capture one call of each fn (rotating input sets) in a CUDA graph; median time per call."""
    stream = torch.cuda.Stream()
    stream.wait_stream(torch.cuda.current_stream())
    with torch.cuda.stream(stream):
        for fn in fns:  # warm-up outside the capture
            fn()
    torch.cuda.current_stream().wait_stream(stream)
    graph = torch.cuda.CUDAGraph()
    with torch.cuda.graph(graph):
        for fn in fns:
            fn()
    graph.replay()
    torch.cuda.synchronize()
    times = []
    for _ in range(replays):
        start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
        start.record()
        graph.replay()
        end.record()
        end.synchronize()
        times.append(start.elapsed_time(end) / 1e3 / len(fns))
    return statistics.median(times)


def copy_bandwidth(device):
    n = (256 if device == "cuda" else 64) * 2**20 // 4
    src = torch.rand(n, device=device)
    dst = torch.empty_like(src)
    t = time_host(lambda: dst.copy_(src), device, 3, 10) if device == "cpu" else time_cuda_events(
        lambda: dst.copy_(src), 5, 20)
    return 2 * n * 4 / t / 1e9


def kernel_fns(inputs, fill_iters):
    """One forward and one backward call of the op per input set (the sets rotate in the CUDA-graph timing); the
    backward's masks come from a forward call made here."""
    outs = [torch.ops.pseudostereo.render(i, d, 1.0, fill_iters) for i, d in inputs]
    grads = [(torch.rand_like(i), torch.rand_like(d)) for i, d in inputs]
    fwd_fns = [lambda i=i, d=d: torch.ops.pseudostereo.render(i, d, 1.0, fill_iters) for i, d in inputs]
    bwd_fns = [
        lambda g=g, o=o, d=d: torch.ops.pseudostereo.render_backward(g[0], g[1], d, o[2], o[3], 1.0, fill_iters)
        for g, o, (_, d) in zip(grads, outs, inputs)
    ]
    return fwd_fns, bwd_fns


def bench_shape(device, shape, fill_iters, sets, iters):
    b, c, h, w = shape
    inputs = [random_render_inputs(b, c, h, w, seed=s, device=device) for s in range(sets)]
    fwd_bytes, bwd_bytes = op_bytes(b, c, h, w)
    rows = []

    # reference: forward, and backward through autograd
    img, disp = inputs[0]
    ref_f = lambda: reference.render(img, disp, 1.0, fill_iters)  # noqa: E731
    img_g, disp_g = img.clone().requires_grad_(), disp.clone().requires_grad_()
    grad = torch.rand_like(img)
    grad_d = torch.rand_like(disp)

    def ref_b():
        r, rd, _, _ = reference.render(img_g, disp_g, 1.0, fill_iters)
        torch.autograd.grad((r, rd), (img_g, disp_g), (grad, grad_d))

    ref_iters = max(3, iters // 5)
    if device == "cuda":
        t_ref_f = time_cuda_events(ref_f, 2, ref_iters)
        t_ref_b = time_cuda_events(ref_b, 2, ref_iters) - t_ref_f  # backward alone: total minus forward
    else:
        t_ref_f = time_host(ref_f, device, 1, ref_iters)
        t_ref_b = time_host(ref_b, device, 1, ref_iters) - t_ref_f
    rows.append(dict(shape=shape, impl="reference", fwd=t_ref_f, bwd=t_ref_b, fwd_eager=t_ref_f, bwd_eager=t_ref_b))

    # kernel
    fwd_fns, bwd_fns = kernel_fns(inputs, fill_iters)
    if device == "cuda":
        t_f_eager = time_cuda_events(fwd_fns[0], 5, iters)
        t_b_eager = time_cuda_events(bwd_fns[0], 5, iters)
        t_f = time_cuda_graph(fwd_fns)
        t_b = time_cuda_graph(bwd_fns)
    else:
        t_f = t_f_eager = time_host(fwd_fns[0], device, 2, iters)
        t_b = t_b_eager = time_host(bwd_fns[0], device, 2, iters)
    rows.append(dict(shape=shape, impl="kernel", fwd=t_f, bwd=t_b, fwd_eager=t_f_eager, bwd_eager=t_b_eager))
    for r in rows:
        r["fwd_speedup"] = t_ref_f / r["fwd"]
        r["bwd_speedup"] = t_ref_b / r["bwd"]
        r["fwd_gbs"] = fwd_bytes / r["fwd"] / 1e9
        r["bwd_gbs"] = bwd_bytes / r["bwd"] / 1e9
    return rows


def fmt_t(s):
    return f"{s * 1e6:9.1f} us" if s < 1e-3 else f"{s * 1e3:9.2f} ms"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", choices=["cpu", "cuda", "all"], default="all")
    p.add_argument("--shapes", default=None, help="comma list of train,kitti,large (default: all on cuda, train,kitti on cpu)")
    p.add_argument("--fill-iters", type=int, default=4)
    p.add_argument("--threads", type=int, default=2, help="CPU threads (CI machines have 2 cores)")
    p.add_argument("--iters", type=int, default=None)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    if not ops.HAS_EXTENSION:
        sys.exit(f"pseudostereo._C is not built ({ops.EXTENSION_ERROR}); see README")
    torch.set_num_threads(args.threads)
    devices = ["cpu", "cuda"] if args.device == "all" else [args.device]
    if "cuda" in devices and not torch.cuda.is_available():
        if args.device == "cuda":
            sys.exit("--device cuda but no CUDA device is visible")
        devices.remove("cuda")
    env = dict(torch=torch.__version__, cuda=torch.version.cuda, python=platform.python_version(),
               cpu=platform.processor() or platform.machine(), threads=args.threads, fill_iters=args.fill_iters,
               pseudostereo=pseudostereo.__version__,
               cuda_fill=os.environ.get("PSEUDOSTEREO_CUDA_FILL") or "auto",  # csrc/cuda/launch.cuh
               cuda_band_rows=os.environ.get("PSEUDOSTEREO_CUDA_BAND_ROWS") or "auto")
    results = {"env": env, "devices": {}}
    for device in devices:
        names = args.shapes.split(",") if args.shapes else (["train", "kitti", "large"] if device == "cuda" else ["train", "kitti"])
        card = torch.cuda.get_device_name(0) if device == "cuda" else f"{env['cpu']} x{args.threads} threads"
        bw = copy_bandwidth(device)
        iters = args.iters or (100 if device == "cuda" else 10)
        rows = []
        for name in names:
            rows += bench_shape(device, SHAPES[name], args.fill_iters, 4 if device == "cuda" else 1, iters)
        print(f"\n## {device}: {card} | torch {env['torch']} | CUDA {env['cuda']} | fill_iters={args.fill_iters} | "
              f"copy bandwidth {bw:.1f} GB/s (read+write)" + (f" | CUDA fill {env['cuda_fill']}" if device == "cuda" else "")
              + (f" (band rows {env['cuda_band_rows']})" if device == "cuda" and env["cuda_fill"] == "band" else ""))
        print(f"| {'shape':<16} | {'impl':<9} | {'forward':>12} | {'backward':>12} | {'fwd x ref':>9} | {'bwd x ref':>9} "
              f"| {'fwd GB/s':>8} | {'bwd GB/s':>8} | {'fwd eager':>12} | {'bwd eager':>12} |")
        print("|" + "|".join(["-" * 18, "-" * 11, "-" * 14, "-" * 14, "-" * 11, "-" * 11, "-" * 10, "-" * 10, "-" * 14, "-" * 14]) + "|")
        for r in rows:
            shape = "x".join(map(str, r["shape"]))
            print(f"| {shape:<16} | {r['impl']:<9} | {fmt_t(r['fwd']):>12} | {fmt_t(r['bwd']):>12} | {r['fwd_speedup']:9.1f} "
                  f"| {r['bwd_speedup']:9.1f} | {r['fwd_gbs']:8.1f} | {r['bwd_gbs']:8.1f} | {fmt_t(r['fwd_eager']):>12} "
                  f"| {fmt_t(r['bwd_eager']):>12} |")
        results["devices"][device] = dict(card=card, copy_gbs=bw, rows=rows)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2, default=list))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
