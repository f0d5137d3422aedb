"""Runs the split forward built with fill-timers.patch (render_split_fill_kernel printfs one line a band: clock64
deltas between its phases, its globaltimer start and total, its level counts) and summarises the last call:
per phase the median and largest time over the bands, the spread of the bands' starts, and the call's span.
    PSEUDOSTEREO_CUDA_FILL=split python fill_timers.py B C H W  > log; python fill_timers.py --report log"""
import os
import statistics
import sys

NAMES = ["masks", "grow", "list1", "pass1", "pass2", "pass3", "pass4"]


def report(path):
    rows = [[int(v) for v in ln.split()[1:]] for ln in open(path) if ln.startswith("PSS")]
    rows.sort(key=lambda r: r[2])
    starts = [r[2] for r in rows]
    gaps = [(starts[i + 1] - starts[i], i + 1) for i in range(len(starts) - 1)]
    cut = max(gaps)[1] if gaps else 0  # the last call's bands: after the largest gap in start times
    rows = rows[cut:]
    cyc = [sum(r[3:10]) for r in rows]
    ns = [r[10] for r in rows]
    ghz = statistics.median(c / t for c, t in zip(cyc, ns) if t > 0)
    t0 = min(r[2] for r in rows)
    print(f"{len(rows)} bands, clock {ghz:.2f} GHz, span {(max(r[2] + r[10] for r in rows) - t0) / 1e3:.1f} us, "
          f"start skew {(max(r[2] for r in rows) - t0) / 1e3:.1f} us")
    for i, name in enumerate(NAMES):
        v = [r[3 + i] / ghz / 1e3 for r in rows]
        print(f"  {name:6s} median {statistics.median(v):6.2f} us  max {max(v):6.2f} us")
    tot = [t / 1e3 for t in ns]
    print(f"  total  median {statistics.median(tot):6.2f} us  max {max(tot):6.2f} us")
    for j in range(4):
        v = [r[11 + j] for r in rows]
        print(f"  count{j + 1} median {statistics.median(v)} max {max(v)}")
    # the slowest bands
    for r in sorted(rows, key=lambda r: -r[10])[:5]:
        print("  slow band", r[1], "start +%.1f us" % ((r[2] - t0) / 1e3), "total %.1f us" % (r[10] / 1e3),
              "phases", [round(v / ghz / 1e3, 2) for v in r[3:10]], "counts", r[11:15])


if __name__ == "__main__":
    if sys.argv[1] == "--report":
        report(sys.argv[2])
        sys.exit()
    import torch
    sys.path.insert(0, os.getcwd())
    import pseudostereo  # noqa: F401
    from pseudostereo.testing import random_render_inputs
    B, C, H, W = (int(v) for v in sys.argv[1:5])
    img, disp = random_render_inputs(B, C, H, W, seed=0, device="cuda")
    for it in range(3):
        torch.ops.pseudostereo.render(img, disp, 1.0, 4)
        torch.cuda.synchronize()
