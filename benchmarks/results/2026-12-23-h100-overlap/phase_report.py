"""Summarises phase_timers.py's output: per phase, the median and the largest time over the bands of the last call
(clock64 cycles converted with the clock the bands' own globaltimer totals give), and each band's total. F (default:
the last number of the file's name) drops the passes beyond it, whose stamps the kernels never set.
    python phase_report.py call46/timers_8_3_256_512_4.txt [F]"""
import os
import statistics
import sys

FWD = ["splat", "grow", "list1", "pass1", "pass2", "pass3", "pass4"]
BWD = ["masks", "grow", "edge+list", "term4", "term3", "term2", "term1", "gather", "deferred"]


def phases(deltas, tag, F):
    """The deltas of the phases that ran: the forward's first 3 + F; the backward's first 3 + F, then the gather as
    the sum of the deltas up to its stamp (the unset stamps between cancel), then the deferred sources."""
    if tag == "PSF":
        return deltas[:3 + F]
    return deltas[:3 + F] + [sum(deltas[3 + F:8]), deltas[8]]


def report(lines, names, tag, F):
    rows = [[int(v) for v in ln.split()[1:]] for ln in lines if ln.startswith(tag)]
    if not rows:
        return
    # the last call: the bands whose globaltimer start is after the largest gap
    rows.sort(key=lambda r: r[2])
    starts = [r[2] for r in rows]
    gaps = [(starts[i + 1] - starts[i], i + 1) for i in range(len(starts) - 1)]
    big = sorted(gaps)[-2:] if len(gaps) > 2 else []
    cut = max(i for _, i in big) if big else 0
    rows = rows[cut:]
    n = len(names)
    ph = [phases(r[3:3 + n], tag, F) for r in rows]
    names = names[:3] + (names[3:3 + F] if tag == "PSF" else names[3 + 4 - F:7]) + names[7:]
    total_ns = [r[3 + n] for r in rows]
    cyc = [sum(p) for p in ph]
    ghz = statistics.median(c / t for c, t in zip(cyc, total_ns) if t > 0)
    t0 = min(r[2] for r in rows)
    span = max(r[2] + r[3 + n] for r in rows) - t0
    print(f"{tag}: {len(rows)} bands, clock {ghz:.2f} GHz, span of the call {span / 1e3:.1f} us, "
          f"block start skew {(max(r[2] for r in rows) - t0) / 1e3:.1f} us")
    for i, name in enumerate(names):
        v = [p[i] / ghz / 1e3 for p in ph]
        print(f"  {name:10s} median {statistics.median(v):6.2f} us  max {max(v):6.2f} us")
    tot = [t / 1e3 for t in total_ns]
    print(f"  {'total':10s} median {statistics.median(tot):6.2f} us  max {max(tot):6.2f} us")
    cnt = [r[3 + n + 1:] for r in rows]
    for j in range(len(cnt[0])):
        v = [c[j] for c in cnt]
        label = "n_deferred" if tag == "PSB" and j == 4 else f"count{j + 1}"  # counts[1..4]: the levels' pixels
        print(f"  {label:10s} median {statistics.median(v):6.0f}     max {max(v):6d}")


path = sys.argv[1]
fill = int(sys.argv[2]) if len(sys.argv) > 2 else int(os.path.basename(path).split(".")[0].split("_")[5])
lines = open(path).read().split("\n")
report(lines, FWD, "PSF", fill)
report(lines, BWD, "PSB", fill)
