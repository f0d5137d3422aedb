"""How much work the fused and split kernels' fill passes have: per band of R own rows, the pixels of each fill
level that the forward's passes fill (level k at most F - k rows outside the band) and that the backward's term
passes compute terms for (level k at most k rows outside it), from the hole mask the op gives on the benchmark's
inputs (bench_render.py's random_render_inputs, seeds 0 ..).

    python benchmarks/hole_levels.py [--shape 8 3 256 512] [--fill-iters 4] [--rows 8] [--sets 2]

A pixel's level (pseudostereo.reference.fill_levels) is its distance in the 8-neighbour grid (Chebyshev distance)
to the nearest landed pixel: 0 for a landed pixel, k for the pixel that pass k fills, beyond fill_iters for the
fallback. Prints the share of the pixels
at each level and, per level and direction, the median and the largest count over the bands. A band's list much
shorter than a block's threads (kFusedThreads, 256) is a chain of dependent steps a pass, not a stream of work.
Runs on the CPU in seconds.
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import pseudostereo  # noqa: E402,F401
from pseudostereo.reference import fill_levels  # noqa: E402
from pseudostereo.testing import random_render_inputs  # noqa: E402


def band_counts(level: torch.Tensor, fill_iters: int, rows: int, backward: bool) -> list[list[int]]:
    """Per level k = 1 .. fill_iters, the count of level-k pixels of each band of `rows` own rows that its list
    holds: those at most fill_iters - k rows outside the band (forward) or at most k rows outside (backward)."""
    B, H, _ = level.shape
    counts = [[] for _ in range(fill_iters)]
    for b in range(B):
        for y0 in range(0, H, rows):
            for k in range(1, fill_iters + 1):
                reach = k if backward else fill_iters - k
                lo, hi = max(0, y0 - reach), min(H, y0 + rows + reach)
                counts[k - 1].append(int((level[b, lo:hi] == k).sum()))
    return counts


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--shape", type=int, nargs=4, default=[8, 3, 256, 512], metavar=("B", "C", "H", "W"))
    p.add_argument("--fill-iters", type=int, default=4)
    p.add_argument("--rows", type=int, default=8, help="a band's own rows (the fused kernels' choice at 8x3x256x512)")
    p.add_argument("--sets", type=int, default=2, help="input sets (seeds 0 ..)")
    args = p.parse_args(argv)
    if args.fill_iters < 1 or args.rows < 1 or args.sets < 1 or min(args.shape) < 1:
        p.error("--shape sizes, --fill-iters, --rows and --sets must be positive")
    b, c, h, w = args.shape
    F = args.fill_iters
    print(f"# hole levels | shape {b}x{c}x{h}x{w} | fill_iters {F} | bands of {args.rows} own rows | "
          f"{args.sets} input sets")
    print("| set | " + " | ".join(f"level {k}" for k in range(F + 1)) + f" | beyond {F} |")
    print("|---" * (F + 3) + "|")
    per_set = []
    for s in range(args.sets):
        image, disp = random_render_inputs(b, c, h, w, seed=s)
        hole = torch.ops.pseudostereo.render(image, disp, 1.0, F)[2]
        level = fill_levels(hole, F)[:, 0]
        shares = [(level == k).double().mean().item() for k in range(F + 2)]
        print(f"| {s} | " + " | ".join(f"{100 * v:.2f} %" for v in shares) + " |")
        per_set.append(level)
    for backward in (False, True):
        name = "backward (term rows: level k at most k rows out)" if backward else \
            "forward (level k at most F - k rows out)"
        counts = [sum(lists, []) for lists in zip(*(band_counts(lv, F, args.rows, backward) for lv in per_set))]
        totals = [sum(x) for x in zip(*counts)]
        print(f"\n## {name}: pixels a band's list holds, median / largest over {len(totals)} bands")
        print("| level | median | largest |\n|---|---|---|")
        for k, cs in enumerate(counts, start=1):
            print(f"| {k} | {statistics.median(cs):g} | {max(cs)} |")
        print(f"| all | {statistics.median(totals):g} | {max(totals)} |")


if __name__ == "__main__":
    main()
