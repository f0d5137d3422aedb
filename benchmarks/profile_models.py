"""Where a model's training step spends its GPU time: forward + backward under torch.profiler, by kernel group.

For each setting (precision fp32 / bf16 autocast, TF32 on / off, channels_last on / off) it times the
train-mode forward + backward of ``bench_models.py`` (sum of the predictions' means; CUDA events, median of
``--iters`` after ``--warmup``, ``cudnn.benchmark`` on), then profiles one more step and prints the device time
of each kernel group (convolutions, batch norm, elementwise, upsampling, softmax and reductions, copies, other)
and the ``--top`` kernels by device time. The groups come from the kernel names, so they are a guide, not exact.

Example::

    python benchmarks/profile_models.py --model psmnet --settings bf16-cl,fp32-cl,fp32-notf32
"""
from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from collections import defaultdict
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_models import Timer, autocast_ctx  # noqa: E402
from pseudostereo.models import create_model, to_channels_last  # noqa: E402

#: setting name -> (precision, tf32, channels_last)
SETTINGS = {
    "fp32": ("fp32", True, False),
    "fp32-cl": ("fp32", True, True),
    "fp32-notf32": ("fp32", False, False),
    "fp32-notf32-cl": ("fp32", False, True),
    "bf16": ("bf16", True, False),
    "bf16-cl": ("bf16", True, True),
}

#: (group, regex on the lower-cased kernel name); first match wins
GROUPS = [
    ("conv", r"conv|cudnn|xmma|gemm|implicit|winograd|fprop|dgrad|wgrad|sm90_|cutlass|nhwc|nchw"),
    ("batch_norm", r"batch_norm|batchnorm|bn_"),
    ("upsample", r"upsample|interp"),
    ("softmax_reduce", r"softmax|reduce"),
    ("copy_cat", r"copy|cat|fill|memset|memcpy"),
    ("elementwise", r"elementwise|vectorized|unrolled|pointwise"),
]


def group_of(name: str) -> str:
    low = name.lower()
    for group, pattern in GROUPS:
        if re.search(pattern, low):
            return group
    return "other"


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default="psmnet")
    p.add_argument("--settings", default="fp32,fp32-cl,fp32-notf32,bf16,bf16-cl",
                   help=f"comma-separated subset of {', '.join(SETTINGS)}")
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--height", type=int, default=256)
    p.add_argument("--width", type=int, default=512)
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--iters", type=int, default=5)
    p.add_argument("--top", type=int, default=15, help="kernels listed per setting")
    p.add_argument("--model-kwargs", default="{}", help="JSON dict of create_model keyword arguments")
    p.add_argument("--json", default=None, help="write the results here")
    args = p.parse_args(argv)
    if not torch.cuda.is_available():
        p.error("needs a CUDA device (torch.cuda.is_available() is False)")
    for s in args.settings.split(","):
        if s not in SETTINGS:
            p.error(f"--settings: unknown setting {s!r} (use {', '.join(SETTINGS)})")
    if min(args.batch, args.height, args.width, args.iters) < 1:
        p.error("--batch, --height, --width and --iters must be >= 1")
    try:
        args.kwargs = json.loads(args.model_kwargs)
    except json.JSONDecodeError as exc:
        p.error(f"--model-kwargs is not valid JSON: {exc}")
    return args


def profile_setting(args, setting: str) -> dict:
    from torch.profiler import ProfilerActivity, profile

    precision, tf32, channels_last = SETTINGS[setting]
    torch.backends.cudnn.benchmark = True
    torch.backends.cudnn.allow_tf32 = tf32
    torch.backends.cuda.matmul.allow_tf32 = tf32
    device = torch.device("cuda")
    torch.manual_seed(0)
    model = create_model(args.model, **args.kwargs).to(device).train()
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    if channels_last:
        model = to_channels_last(model)
    left = torch.rand(args.batch, 3, args.height, args.width, device=device).contiguous(memory_format=fmt)
    right = torch.roll(left, -8, dims=3).contiguous(memory_format=fmt)

    def step():
        model.zero_grad(set_to_none=True)
        with autocast_ctx(device, precision):
            preds = model(left, right)
            loss = sum(p.float().mean() for p in preds)
        loss.backward()

    times = Timer(device)(step, args.warmup, args.iters)
    with profile(activities=[ProfilerActivity.CUDA]) as prof:
        step()
        torch.cuda.synchronize()
    per_kernel: dict[str, list[float]] = defaultdict(lambda: [0.0, 0])
    for evt in prof.key_averages():
        us = getattr(evt, "self_device_time_total", None)
        if us is None:
            us = evt.self_cuda_time_total
        if us > 0:
            per_kernel[evt.key][0] += us
            per_kernel[evt.key][1] += evt.count
    groups: dict[str, float] = defaultdict(float)
    for name, (us, _) in per_kernel.items():
        groups[group_of(name)] += us
    top = sorted(per_kernel.items(), key=lambda kv: -kv[1][0])[: args.top]
    del model, left, right
    torch.cuda.empty_cache()
    return {"setting": setting, "median_ms": statistics.median(times), "min_ms": min(times),
            "device_ms": sum(groups.values()) / 1e3, "groups_ms": {k: v / 1e3 for k, v in groups.items()},
            "top": [{"kernel": k, "ms": us / 1e3, "calls": n} for k, (us, n) in top]}


def main(argv=None) -> int:
    args = parse_args(argv)
    print(f"# {args.model}, {args.batch}x3x{args.height}x{args.width}, train-mode forward + backward; "
          f"{torch.cuda.get_device_name()}, torch {torch.__version__}, CUDA {torch.version.cuda}, "
          f"cuDNN {torch.backends.cudnn.version()}")
    results = []
    for setting in args.settings.split(","):
        r = profile_setting(args, setting)
        results.append(r)
        print(f"\n## {setting}: step {r['median_ms']:.1f} ms median (min {r['min_ms']:.1f}), "
              f"profiled device time {r['device_ms']:.1f} ms")
        print("| group | ms | share |\n|---|---|---|")
        for g, ms in sorted(r["groups_ms"].items(), key=lambda kv: -kv[1]):
            print(f"| {g} | {ms:.2f} | {100 * ms / r['device_ms']:.1f} % |")
        print("| kernel | ms | calls |\n|---|---|---|")
        for t in r["top"]:
            print(f"| {t['kernel'][:110]} | {t['ms']:.2f} | {t['calls']} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"model": args.model, "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
