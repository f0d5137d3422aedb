"""The CUDA fill variants against each other over a sweep of shapes, in one process: which one to choose where.

    python benchmarks/sweep_fill.py                                   # pixel, term, auto on the default shapes
    python benchmarks/sweep_fill.py --modes pixel term band --shapes 8x3x256x512 2x3x375x1242 --json out.json
    python benchmarks/sweep_fill.py --modes fused fused:4 fused:6 fused:8    # fused's own bands, then 4, 6, 8 rows
    python benchmarks/sweep_fill.py --modes fused split split::2 split::4    # the split forward, its fill's bands
    python benchmarks/sweep_fill.py --modes split split:::128 split::8:128   # its fill's blocks of 128 threads
    python benchmarks/sweep_fill.py --modes split::::band split::::rows      # its splat: a warp or a block a row
    python benchmarks/sweep_fill.py --modes split:::::band split:::::warp    # its fill: a block a band, a warp a tile

For each shape, each PSEUDOSTEREO_CUDA_FILL variant (csrc/cuda/launch.cuh) is timed on the same inputs, the
variants interleaved over --rounds rounds so that a change of the machine's speed shows in all of them alike:
forward and backward medians of CUDA-graph replays (bench_render.py's timing), then the median over the rounds.
Prints a line per shape as soon as it is timed, then a table per direction with the rows (B * H) that auto's
thresholds read, each variant's time and its ratio to the first variant (the baseline, pixel by default), and
the fastest. A variant MODE:ROWS also sets PSEUDOSTEREO_CUDA_BAND_ROWS=ROWS (the own rows of a band of the band,
fused and split variants; MODE alone leaves it unset, the kernels' own choice), MODE:ROWS:FILL_ROWS also
PSEUDOSTEREO_CUDA_FILL_ROWS=FILL_ROWS (the split forward's fill bands; ROWS may be empty: split::4),
MODE:ROWS:FILL_ROWS:THREADS also PSEUDOSTEREO_CUDA_FILL_THREADS=THREADS (the split fill's block: split:::128),
MODE:ROWS:FILL_ROWS:THREADS:SPLAT also PSEUDOSTEREO_CUDA_SPLIT_SPLAT=SPLAT (the split forward's splat, band or
rows: split::::rows), and MODE:ROWS:FILL_ROWS:THREADS:SPLAT:FILL also PSEUDOSTEREO_CUDA_SPLIT_FILL=FILL (the split
forward's fill, band or warp: split:::::warp).
bench_render.py stays the benchmark against the reference; this is the tool that sets auto's thresholds.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_render import fmt_t, kernel_fns, time_cuda_graph  # noqa: E402

import pseudostereo  # noqa: E402,F401
from pseudostereo.testing import random_render_inputs  # noqa: E402

DEFAULT_SHAPES = ["8x3x256x512", "2x3x375x1242", "16x3x1024x2048",  # bench_render.py's, first
                  "4x3x256x512", "6x3x256x512", "16x3x256x512", "4x3x375x1242", "8x3x375x1242", "2x3x1024x2048",
                  "4x3x1024x2048", "1x3x256x512", "32x3x256x512"]


def parse_shape(text):
    try:
        shape = tuple(int(v) for v in text.lower().split("x"))
    except ValueError:
        shape = ()
    if len(shape) != 4 or min(shape) < 1:
        raise argparse.ArgumentTypeError(f"expected BxCxHxW with positive sizes, got '{text}'")
    return shape


def parse_mode(text):
    """MODE[:ROWS[:FILL_ROWS[:THREADS[:SPLAT[:FILL]]]]] -> (MODE, ROWS, FILL_ROWS, THREADS, SPLAT, FILL, each None
    where not given): ROWS a band's own rows (PSEUDOSTEREO_CUDA_BAND_ROWS), FILL_ROWS those of the split forward's
    fill (PSEUDOSTEREO_CUDA_FILL_ROWS), each from 1 to 256 or empty for the kernels' own choice (launch.cuh); THREADS
    the split fill's block, 128 or 256 (PSEUDOSTEREO_CUDA_FILL_THREADS), or empty; SPLAT the split forward's
    splat, band or rows (PSEUDOSTEREO_CUDA_SPLIT_SPLAT), or empty; FILL the split forward's fill, band or warp
    (PSEUDOSTEREO_CUDA_SPLIT_FILL), or empty."""
    mode, *settings = text.split(":")
    rows_ok = all(r == "" or (r.isdigit() and 1 <= int(r) <= 256) for r in settings[:2])
    threads_ok = len(settings) < 3 or settings[2] in ("", "128", "256")
    splat_ok = len(settings) < 4 or settings[3] in ("", "band", "rows")
    fill_ok = len(settings) < 5 or settings[4] in ("", "band", "warp")
    if len(settings) > 5 or (settings and not any(settings)) or not (rows_ok and threads_ok and splat_ok and fill_ok):
        raise argparse.ArgumentTypeError("expected MODE[:ROWS[:FILL_ROWS[:THREADS[:SPLAT[:FILL]]]]] with ROWS and "
                                         "FILL_ROWS from 1 to 256, THREADS 128 or 256, SPLAT band or rows and FILL "
                                         f"band or warp (any of them empty), got '{text}'")
    rows, fill_rows, threads = (int(r) if r else None for r in (settings + ["", "", ""])[:3])
    splat = settings[3] if len(settings) > 3 and settings[3] else None
    split_fill = settings[4] if len(settings) > 4 and settings[4] else None
    return mode, rows, fill_rows, threads, splat, split_fill


def mode_arg(text):
    parse_mode(text)  # raises on a bad ROWS
    return text


def time_mode(mode, fwd_fns, bwd_fns):
    # read by the op at every call, so also at graph capture
    fill, rows, fill_rows, threads, splat, split_fill = parse_mode(mode)
    os.environ["PSEUDOSTEREO_CUDA_FILL"] = fill
    for name, value in (("PSEUDOSTEREO_CUDA_BAND_ROWS", rows), ("PSEUDOSTEREO_CUDA_FILL_ROWS", fill_rows),
                        ("PSEUDOSTEREO_CUDA_FILL_THREADS", threads), ("PSEUDOSTEREO_CUDA_SPLIT_SPLAT", splat),
                        ("PSEUDOSTEREO_CUDA_SPLIT_FILL", split_fill)):
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = str(value)
    return time_cuda_graph(fwd_fns), time_cuda_graph(bwd_fns)


def sweep_shape(shape, modes, fill_iters, rounds, sets=4):
    b, c, h, w = shape
    inputs = [random_render_inputs(b, c, h, w, seed=s, device="cuda") for s in range(sets)]
    fwd_fns, bwd_fns = kernel_fns(inputs, fill_iters)  # the backward's masks: any variant's, all the same bits
    times = {m: ([], []) for m in modes}
    for _ in range(rounds):
        for m in modes:
            f, bw = time_mode(m, fwd_fns, bwd_fns)
            times[m][0].append(f)
            times[m][1].append(bw)
    return {m: (statistics.median(f), statistics.median(bw)) for m, (f, bw) in times.items()}


def print_table(direction, results, modes):
    col = 22
    print(f"\n### {direction}")
    print(f"| {'shape':<16} | {'rows':>6} | " + " | ".join(f"{m:>{col}}" for m in modes) + f" | {'fastest':>8} |")
    print("|" + "|".join(["-" * 18, "-" * 8] + ["-" * (col + 2)] * len(modes) + ["-" * 10]) + "|")
    k = 0 if direction == "forward" else 1
    for r in results:
        t = {m: r["times"][m][k] for m in modes}
        base = t[modes[0]]
        cells = [f"{fmt_t(t[m]).strip()} ({t[m] / base:4.2f}x)" for m in modes]
        print(f"| {r['shape']:<16} | {r['rows']:>6} | " + " | ".join(f"{c:>{col}}" for c in cells)
              + f" | {min(modes, key=t.get):>8} |")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--modes", nargs="+", default=["pixel", "term", "auto"], type=mode_arg,
                   help="PSEUDOSTEREO_CUDA_FILL variants, each MODE[:ROWS[:FILL_ROWS[:THREADS[:SPLAT]]]] (see above); "
                   "the first is the baseline of the ratios")
    p.add_argument("--shapes", nargs="+", type=parse_shape, default=[parse_shape(s) for s in DEFAULT_SHAPES])
    p.add_argument("--fill-iters", type=int, default=4)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    if not torch.cuda.is_available():
        sys.exit("sweep_fill.py needs a CUDA device")
    if not pseudostereo.ops.extension_has_cuda():
        sys.exit("pseudostereo._C has no CUDA kernels; see README")
    if args.rounds < 1:
        sys.exit(f"--rounds must be at least 1, got {args.rounds}")
    card = torch.cuda.get_device_name(0)
    print(f"## {card} | torch {torch.__version__} | CUDA {torch.version.cuda} | fill_iters={args.fill_iters} | "
          f"median of {args.rounds} interleaved rounds of CUDA-graph replays")
    results = []
    for shape in args.shapes:  # each shape's line and the JSON as soon as it is timed: a run cut short keeps them
        times = sweep_shape(shape, args.modes, args.fill_iters, args.rounds)
        results.append(dict(shape="x".join(map(str, shape)), rows=shape[0] * shape[2], times=times))
        print(f"{results[-1]['shape']} rows {results[-1]['rows']}: "
              + ", ".join(f"{m} {fmt_t(f).strip()} / {fmt_t(b).strip()}" for m, (f, b) in times.items()), flush=True)
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(dict(card=card, torch=torch.__version__, cuda=torch.version.cuda,
                                                 fill_iters=args.fill_iters, rounds=args.rounds, results=results),
                                            indent=2))
    for direction in ("forward", "backward"):
        print_table(direction, results, args.modes)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
