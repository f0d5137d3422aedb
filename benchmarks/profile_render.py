"""Where the CUDA render op spends its time: every kernel of one forward and one backward, from torch.profiler.

    python benchmarks/profile_render.py [--shape 8 3 256 512] [--fill-iters 4]
    ncu --section SpeedOfLight ... python benchmarks/profile_render.py --once   # one forward + one backward

Prints one table per direction with a row per kernel launch in launch order (so each fill pass shows its
own time): launch index, kernel name, mean device time over the calls. The total is the op's device time
without launch gaps, to read beside the CUDA-graph timings of bench_render.py.
"""
import argparse
import sys
from pathlib import Path

import torch
from torch.profiler import ProfilerActivity, profile

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import pseudostereo  # noqa: E402,F401
from pseudostereo.testing import random_render_inputs  # noqa: E402


def kernel_table(fn, calls):
    """Per launch, in launch order: kernel name and mean device time over ``calls`` calls (every call makes the
    same launches), so each fill pass shows its own time; then the total per call."""
    for _ in range(3):
        fn()
    torch.cuda.synchronize()
    with profile(activities=[ProfilerActivity.CUDA]) as prof:
        for _ in range(calls):
            fn()
        torch.cuda.synchronize()
    kernels = sorted((ev for ev in prof.events() if ev.device_type == torch.autograd.DeviceType.CUDA),
                     key=lambda ev: ev.time_range.start)
    per_call = len(kernels) // calls
    if per_call == 0 or per_call * calls != len(kernels):
        raise SystemExit(f"{len(kernels)} kernels for {calls} calls: not the same launches in every call")
    total = 0.0
    for j in range(per_call):
        launches = kernels[j::per_call]
        mean = sum(ev.device_time for ev in launches) / calls
        total += mean
        print(f"| {j:>3} | {launches[0].name[:90]:<90} | {mean:>9.1f} us |")
    print(f"| {'':>3} | {'total':<90} | {total:>9.1f} us |")


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--shape", type=int, nargs=4, default=(8, 3, 256, 512), metavar=("B", "C", "H", "W"))
    p.add_argument("--fill-iters", type=int, default=4)
    p.add_argument("--calls", type=int, default=20)
    p.add_argument("--once", action="store_true",
                   help="run one forward and one backward, nothing else (for Nsight Compute's counters)")
    args = p.parse_args()
    if not torch.cuda.is_available():
        raise SystemExit("profile_render.py needs a CUDA device")
    b, c, h, w = args.shape
    img, disp = random_render_inputs(b, c, h, w, seed=0, device="cuda")
    out = torch.ops.pseudostereo.render(img, disp, 1.0, args.fill_iters)
    g, gd = torch.rand_like(img), torch.rand_like(disp)
    if args.once:
        torch.ops.pseudostereo.render_backward(g, gd, disp, out[2], out[3], 1.0, args.fill_iters)
        torch.cuda.synchronize()
        return
    print(f"# {torch.cuda.get_device_name()} | torch {torch.__version__} | shape {b}x{c}x{h}x{w} | "
          f"fill_iters {args.fill_iters} | {args.calls} calls")
    print("\n## forward\n| launch | kernel | device time |\n|---|---|---|")
    kernel_table(lambda: torch.ops.pseudostereo.render(img, disp, 1.0, args.fill_iters), args.calls)
    print("\n## backward\n| launch | kernel | device time |\n|---|---|---|")
    kernel_table(lambda: torch.ops.pseudostereo.render_backward(g, gd, disp, out[2], out[3], 1.0, args.fill_iters),
                 args.calls)


if __name__ == "__main__":
    main()
