"""Benchmark the backbone zoo: parameters, forward / forward+backward time and peak memory.

For each model and precision (fp32, bf16 autocast) it measures, at the paper's training batch by default
(8 x 3 x 256 x 512):

* ``fwd_ms``: eval-mode forward under ``torch.no_grad`` (median over ``--iters`` after ``--warmup``);
* ``fwd_bwd_ms``: train-mode forward + backward of the sum of the mean of every prediction (median);
* ``peak_mem_gib``: peak allocated memory during forward + backward. CUDA: ``torch.cuda.max_memory_allocated``
  over the timed steps, reset after the warm-up steps (``peak_warmup_gib``: the warm-up's own peak, which
  includes cuDNN's autotuning trials under ``cudnn.benchmark``). CPU (``--cpu-peak``, one extra pass): the
  bytes live before the pass (parameters, buffers, inputs) plus the peak of the running sum of the
  allocations and frees that ``torch.profiler`` records in the pass (CPU has no allocator counter);
  otherwise null;
* ``saved_gib``: bytes of the distinct tensors autograd saves for backward in one train-mode forward
  (``torch.autograd.graph.saved_tensors_hooks``), on any device: the activation memory of training, a
  lower bound of the peak (parameters, gradients, optimiser state and temporaries come on top).

GPU timings use CUDA events after synchronising; CPU timings ``time.perf_counter``.
``--nan-steps N`` then runs N Adam steps of PSMNet in bf16 autocast with a self-supervised photometric loss on
synthetic stereo pairs and reports every step whose loss or gradient is not finite.

Examples::

    python benchmarks/bench_models.py --device cuda --json bench_models.json --nan-steps 200
    python benchmarks/bench_models.py --device cpu --models tiny --batch 2 --threads 2
"""
from __future__ import annotations

import argparse
import gc
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pseudostereo.models import count_parameters, create_model, list_models, to_channels_last  # noqa: E402
from pseudostereo.models.layers import warp_right_to_left  # noqa: E402


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda", choices=["cuda", "cpu"])
    p.add_argument("--models", default="*", help="comma-separated names or shell patterns (default: all)")
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--height", type=int, default=256)
    p.add_argument("--width", type=int, default=512)
    p.add_argument("--precisions", default="fp32,bf16", help="comma-separated subset of fp32,bf16")
    p.add_argument("--channels-last", action="store_true", help="convert model and inputs to channels_last")
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--iters", type=int, default=8)
    p.add_argument("--threads", type=int, default=0, help="torch.set_num_threads (CPU), 0 = leave as is")
    p.add_argument("--model-kwargs", default="{}", help='JSON dict {"model": {kwarg: value}} of overrides')
    p.add_argument("--nan-steps", type=int, default=0, help="bf16 PSMNet training steps checked for NaN")
    p.add_argument("--nan-batch", type=int, default=0, help="batch of the NaN check (default: --batch)")
    p.add_argument("--json", default=None, help="write the results here")
    p.add_argument("--no-time", action="store_true", help="skip the timings (parameters and saved_gib only)")
    p.add_argument("--nan-only", action="store_true", help="run only the --nan-steps check")
    p.add_argument("--cpu-peak", action="store_true", help="CPU: measure peak_mem_gib with torch.profiler")
    p.add_argument("--no-tf32", action="store_true",
                   help="disable TF32 in cuDNN convolutions (on by default in PyTorch) and matmuls: true fp32")
    args = p.parse_args(argv)
    if args.device == "cuda" and not torch.cuda.is_available():
        p.error("--device cuda but torch.cuda.is_available() is False")
    for prec in args.precisions.split(","):
        if prec not in ("fp32", "bf16"):
            p.error(f"--precisions: unknown precision {prec!r} (use fp32, bf16)")
    if min(args.batch, args.height, args.width, args.iters) < 1:
        p.error("--batch, --height, --width and --iters must be >= 1")
    try:
        args.overrides = json.loads(args.model_kwargs)
    except json.JSONDecodeError as exc:
        p.error(f"--model-kwargs is not valid JSON: {exc}")
    if not isinstance(args.overrides, dict):
        p.error('--model-kwargs must be a JSON object {"model": {kwarg: value}}')
    return args


def select_models(spec: str) -> list[str]:
    names: list[str] = []
    for part in spec.split(","):
        found = list_models(part.strip())
        if not found:
            raise SystemExit(f"--models: no registered model matches {part!r}; known: {', '.join(list_models())}")
        names += [n for n in found if n not in names]
    return names


class Timer:
    def __init__(self, device: torch.device):
        self.cuda = device.type == "cuda"

    def __call__(self, fn, warmup: int, iters: int) -> list[float]:
        for _ in range(warmup):
            fn()
        times = []
        for _ in range(iters):
            if self.cuda:
                start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
                torch.cuda.synchronize()
                start.record()
                fn()
                end.record()
                torch.cuda.synchronize()
                times.append(start.elapsed_time(end))
            else:
                t0 = time.perf_counter()
                fn()
                times.append((time.perf_counter() - t0) * 1e3)
        return times


def autocast_ctx(device: torch.device, precision: str):
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bf16")


def saved_activation_bytes(model, left, right, device, precision) -> int:
    """Bytes of the distinct storages autograd saves in one train-mode forward (parameters excluded)."""
    params = {p.untyped_storage().data_ptr() for p in model.parameters()}
    seen: dict[int, int] = {}

    def pack(t):
        st = t.untyped_storage()
        if st.data_ptr() not in params:
            seen[st.data_ptr()] = st.nbytes()
        # not t itself: a saved output that holds its own grad_fn makes a cycle through C++ that the garbage
        # collector cannot see, and the whole graph (activations and weights) then outlives the model
        return t.detach()

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t), autocast_ctx(device, precision):
        preds = model(left, right)
    del preds
    return sum(seen.values())


def profiled_peak_bytes(fn) -> int | None:
    """Peak of the running sum of the allocations minus frees recorded by ``torch.profiler`` while ``fn`` runs
    (bytes above what was live before), or None where this torch's profiler does not expose them."""
    from torch.profiler import ProfilerActivity, profile

    try:
        from torch._C._profiler import _EventType
    except ImportError:
        return None
    with profile(activities=[ProfilerActivity.CPU], profile_memory=True) as prof:
        fn()
    events = []
    try:
        stack = list(prof.profiler.kineto_results.experimental_event_tree())
    except AttributeError:  # a private API: gone or renamed in this torch
        return None
    while stack:
        node = stack.pop()
        if node.tag == _EventType.Allocation:
            events.append((node.start_time_ns, node.extra_fields.alloc_size))
        stack.extend(node.children)
    live = peak = 0
    for _, size in sorted(events):
        live += size
        peak = max(peak, live)
    return peak


def bench_one(name, kwargs, args, device, precision):
    torch.manual_seed(0)
    model = create_model(name, **kwargs).to(device)
    mem_format = torch.channels_last if args.channels_last else torch.contiguous_format
    if args.channels_last:
        model = to_channels_last(model)
    left = torch.rand(args.batch, 3, args.height, args.width, device=device).contiguous(memory_format=mem_format)
    right = torch.roll(left, -8, dims=3).contiguous(memory_format=mem_format)
    timer = Timer(device)
    row = {"model": name, "precision": precision, "params": count_parameters(model),
           "max_disp": model.max_disp, "size_multiple": model.size_multiple}

    def fwd():
        with torch.no_grad(), autocast_ctx(device, precision):
            model(left, right)

    def fwd_bwd():
        with autocast_ctx(device, precision):
            preds = model(left, right)
            loss = sum(p.float().mean() for p in preds)
        loss.backward()
        model.zero_grad(set_to_none=True)

    try:
        if args.no_time:
            model.train()
            row["saved_gib"] = saved_activation_bytes(model, left, right, device, precision) / 2**30
            row["status"] = "ok (not timed)"
            return row
        model.eval()
        row["fwd_ms"] = statistics.median(timer(fwd, args.warmup, args.iters))
        model.train()
        if device.type == "cuda":
            # the warm-up steps apart: with cudnn.benchmark, the first backward tries algorithms with large
            # trial workspaces, which would set a peak that no later step reaches
            torch.cuda.synchronize()
            torch.cuda.reset_peak_memory_stats()
            for _ in range(max(1, args.warmup)):
                fwd_bwd()
            torch.cuda.synchronize()
            row["peak_warmup_gib"] = torch.cuda.max_memory_allocated() / 2**30
            torch.cuda.reset_peak_memory_stats()
        warmup = 0 if device.type == "cuda" else args.warmup  # CUDA: done above
        row["fwd_bwd_ms"] = statistics.median(timer(fwd_bwd, warmup, args.iters))
        if device.type == "cuda":
            row["peak_mem_gib"] = torch.cuda.max_memory_allocated() / 2**30
        elif args.cpu_peak:
            before = sum(t.numel() * t.element_size() for t in [*model.parameters(), *model.buffers(), left, right])
            traced = profiled_peak_bytes(fwd_bwd)
            row["peak_mem_gib"] = None if traced is None else (before + traced) / 2**30
        else:
            row["peak_mem_gib"] = None
        row["saved_gib"] = saved_activation_bytes(model, left, right, device, precision) / 2**30
        model.zero_grad(set_to_none=True)
        row["status"] = "ok"
    except torch.cuda.OutOfMemoryError as exc:
        row["status"] = f"OOM: {str(exc).splitlines()[0][:120]}"
    finally:
        del model, left, right
        # an OOM's traceback holds the failed pass's frames, and their activations, in reference cycles:
        # collect them before the next model is built
        gc.collect()
        if device.type == "cuda":
            torch.cuda.empty_cache()
    return row


# ------------------------------------------------------------------------------------------------
# NaN check: bf16 training steps with a self-supervised photometric loss on synthetic stereo pairs
# ------------------------------------------------------------------------------------------------
def synthetic_pair(b, h, w, device, gen):
    """Textured background at disparity 10-40 px plus one fronto-parallel box 20-60 px nearer.

    Returns left, right [B, 3, H, W] in [0, 1]. The right view is made by sampling a wide texture at x - d, so
    the pair is geometrically consistent (occlusions included) without needing the render op.
    """
    pad = 128
    tex = F.interpolate(torch.rand(b, 3, h // 8, (w + pad) // 8, generator=gen, device=device),
                        size=(h, w + pad), mode="bilinear", align_corners=False)
    tex = (0.7 * tex + 0.3 * torch.rand(b, 3, h, w + pad, generator=gen, device=device)).clamp(0, 1)
    fg = F.interpolate(torch.rand(b, 3, h // 4, (w + pad) // 4, generator=gen, device=device),
                       size=(h, w + pad), mode="nearest")
    d_bg = 10 + 30 * torch.rand(b, 1, 1, 1, generator=gen, device=device)
    d_fg = d_bg + 20 + 40 * torch.rand(b, 1, 1, 1, generator=gen, device=device)
    ys = torch.arange(h, device=device).view(1, 1, h, 1)
    xs = torch.arange(w, device=device).view(1, 1, 1, w)
    box = (ys > h // 4) & (ys < 3 * h // 4) & (xs > w // 3) & (xs < 2 * w // 3)
    # left view: texture columns offset by pad so x - d stays inside the wide texture
    left = torch.where(box, fg[..., pad: pad + w], tex[..., pad: pad + w])
    # right view pixel x sees the left-view point at x + d; render by sampling textures at x + d (fg wins)
    xr = xs.float()
    def sample(img, shift):
        grid_x = 2 * (xr + pad + shift) / (w + pad - 1) - 1
        grid_y = 2 * ys.float() / (h - 1) - 1
        grid = torch.stack(torch.broadcast_tensors(grid_x, grid_y), dim=-1)[:, 0].expand(b, h, w, 2)
        return F.grid_sample(img, grid, align_corners=True)
    box_r = (ys > h // 4) & (ys < 3 * h // 4) & (xr + d_fg > w // 3) & (xr + d_fg < 2 * w // 3)
    right = torch.where(box_r, sample(fg, d_fg), sample(tex, d_bg))
    return left, right


def photometric_loss(left, right, disp):
    warped = warp_right_to_left(right, disp)
    l1 = (warped - left).abs().mean()
    dx = (disp[..., 1:] - disp[..., :-1]).abs()
    wx = torch.exp(-(left[..., 1:] - left[..., :-1]).abs().mean(1, keepdim=True))
    smooth = (dx / (disp.mean() + 1e-3) * wx).mean()
    return l1 + 0.01 * smooth


def nan_check(args, device):
    b = args.nan_batch or args.batch
    torch.manual_seed(0)
    model = create_model("psmnet").to(device).train()
    if args.channels_last:
        model = to_channels_last(model)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4, betas=(0.9, 0.999))
    gen = torch.Generator(device=device).manual_seed(0)
    bad, losses = [], []
    t0 = time.perf_counter()
    for step in range(args.nan_steps):
        left, right = synthetic_pair(b, args.height, args.width, device, gen)
        with torch.autocast(device.type, dtype=torch.bfloat16):
            preds = model(left, right)
        loss = sum(photometric_loss(left, right, p.float()) for p in preds)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        grads_ok = bool(torch.stack([torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None]).all())
        if not torch.isfinite(loss) or not grads_ok:
            bad.append({"step": step, "loss": loss.item(), "grads_finite": bool(grads_ok)})
            continue  # skip the update so one bad step does not poison the rest
        opt.step()
        losses.append(loss.item())
    if device.type == "cuda":
        torch.cuda.synchronize()
    return {"model": "psmnet", "precision": "bf16", "steps": args.nan_steps, "batch": b,
            "non_finite_steps": bad, "loss_first": losses[0] if losses else None,
            "loss_last": losses[-1] if losses else None, "seconds": time.perf_counter() - t0}


def environment(device):
    env = {"torch": torch.__version__, "python": platform.python_version(), "platform": platform.platform(),
           "device": device.type, "threads": torch.get_num_threads()}
    if device.type == "cuda":
        env.update(gpu=torch.cuda.get_device_name(), cuda=torch.version.cuda, cudnn=torch.backends.cudnn.version(),
                   cudnn_tf32=torch.backends.cudnn.allow_tf32, matmul_tf32=torch.backends.cuda.matmul.allow_tf32)
    else:
        env.update(cpu=platform.processor() or platform.machine())
    return env


def main(argv=None):
    args = parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    if device.type == "cuda":
        torch.backends.cudnn.benchmark = True
        if args.no_tf32:
            torch.backends.cudnn.allow_tf32 = False
            torch.backends.cuda.matmul.allow_tf32 = False
    overrides = args.overrides
    names = [] if args.nan_only else select_models(args.models)
    if args.nan_only and not args.nan_steps:
        raise SystemExit("--nan-only needs --nan-steps N")
    env = environment(device)
    print("# " + ", ".join(f"{k}={v}" for k, v in env.items()))
    print(f"# input {args.batch}x3x{args.height}x{args.width}, channels_last={args.channels_last}, "
          f"warmup={args.warmup}, iters={args.iters} (median)")
    rows = []
    nan = None

    def save(result):  # written after every row, so a run cut short still leaves its numbers
        if args.json:
            Path(args.json).parent.mkdir(parents=True, exist_ok=True)
            Path(args.json).write_text(json.dumps(result, indent=2))

    if args.nan_steps:  # first: it is a pass / fail target, and a run cut short then still has it
        nan = nan_check(args, device)
        print(f"NaN check: psmnet bf16, {nan['steps']} steps at batch {nan['batch']}: "
              f"{len(nan['non_finite_steps'])} non-finite steps, loss {nan['loss_first']} -> {nan['loss_last']}, "
              f"{nan['seconds']:.1f} s", flush=True)
        save({"environment": env, "args": vars(args), "rows": rows, "nan_check": nan, "partial": True})
    header = (f"{'model':<28}{'prec':<6}{'params (M)':>11}{'fwd ms':>10}{'fwd+bwd ms':>12}{'peak GiB':>10}"
              f"{'saved GiB':>11}  status")
    print(header)
    print("-" * len(header))
    for name in names:
        for prec in args.precisions.split(","):
            row = bench_one(name, overrides.get(name, {}), args, device, prec)
            rows.append(row)
            fmt = lambda v, f: (f % v) if isinstance(v, (int, float)) else "-"  # noqa: E731
            print(f"{name:<28}{prec:<6}{row['params'] / 1e6:>11.3f}{fmt(row.get('fwd_ms'), '%.1f'):>10}"
                  f"{fmt(row.get('fwd_bwd_ms'), '%.1f'):>12}{fmt(row.get('peak_mem_gib'), '%.2f'):>10}"
                  f"{fmt(row.get('saved_gib'), '%.2f'):>11}  {row['status']}"
                  + (f" (warm-up peak {row['peak_warmup_gib']:.2f} GiB)" if row.get("peak_warmup_gib") else ""),
                  flush=True)
            save({"environment": env, "args": vars(args), "rows": rows, "nan_check": nan, "partial": True})
    speedups = {}
    for name in names:
        r = {row["precision"]: row for row in rows if row["model"] == name and row["status"] == "ok"}
        if "fp32" in r and "bf16" in r:
            speedups[name] = r["fp32"]["fwd_bwd_ms"] / r["bf16"]["fwd_bwd_ms"]
    if speedups:
        print("bf16 speed-up (fwd+bwd): " + ", ".join(f"{k} {v:.2f}x" for k, v in speedups.items()))
    result = {"environment": env, "args": vars(args), "rows": rows, "bf16_speedup_fwd_bwd": speedups}
    if nan is not None:
        result["nan_check"] = nan
    save(result)
    if args.json:
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
