"""Data throughput on this machine: KITTI training crops and synthetic scenes with 0, 1, 2 DataLoader workers,
and the disagreement between the render-based occlusion estimate and the exact synthetic occlusion.

Throughput = samples per second through a ``torch.utils.data.DataLoader`` (batch ``--batch``, default
collate, ``pseudostereo.data.pipeline.worker_init_fn``), measured after the first batch (worker start-up is
reported separately as ``first_batch_s``). Rows:

* ``kitti_crops``: KITTI 2015 frames (images only, as self-supervised training reads them) through
  ``TrainPipeline(crop=(256, 512), margin=128)`` (read 2 PNGs, flip, crop, colour factors); with
  ``cache=True`` the decoded images stay in memory (the set in ``--kitti-root`` is small, so nearly every read
  hits the cache: the steady state of later epochs);
* ``synthetic``: ``SyntheticStereo`` scenes generated at ``--size`` (default 256 x 512), every GT map;
* ``synthetic_train``: scenes at 256 x 640 through ``TrainPipeline`` (the wide crop needs 640 columns).

Also the single-core cost of one synthetic scene (``--scene-timing`` scenes generated in this process with one
thread; median and quartiles of CPU time and wall time per scene), the number that decides how many workers
generation needs and that depends least on other jobs of a shared machine. The machine is shared; the load
average at the start (and around the per-scene timing) is printed beside the tables.

Usage:
    python benchmarks/bench_data.py --kitti-root ../shared/data/kitti2015 --json bench_data.json
    python benchmarks/bench_data.py --quick        # CI-sized smoke run
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
import warnings
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pseudostereo.data import build_dataset  # noqa: E402
from pseudostereo.data.occlusion import occlusion_disagreement  # noqa: E402
from pseudostereo.data.pipeline import TrainPipeline, worker_init_fn  # noqa: E402
from pseudostereo.data.synthetic import SyntheticConfig, SyntheticStereo, generate_sample  # noqa: E402


class _Cycle(Dataset):
    """``n`` items cycling over a (small) dataset, through a transform."""

    def __init__(self, base, n, transform=None):
        self.base, self.n, self.transform = base, n, transform

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        s = self.base[i % len(self.base)]
        return self.transform(s) if self.transform else s


def _throughput(ds, workers: int, batch: int) -> dict:
    dl = DataLoader(ds, batch_size=batch, num_workers=workers, worker_init_fn=worker_init_fn if workers else None)
    t0 = time.perf_counter()
    it = iter(dl)
    next(it)
    t1 = time.perf_counter()
    n = 0
    for b in it:
        n += b["left"].shape[0]
    t2 = time.perf_counter()
    return {"workers": workers, "samples": n, "first_batch_s": round(t1 - t0, 3),
            "samples_per_s": round(n / (t2 - t1), 2) if n else float("nan")}


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = Path(__file__).resolve().parents[1]
    p.add_argument("--kitti-root", default=os.environ.get("PSEUDOSTEREO_KITTI2015_ROOT",
                                                          str(here.parent / "shared" / "data" / "kitti2015")))
    p.add_argument("--samples", type=int, default=96, help="samples per measurement (after the first batch)")
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--workers", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--size", type=int, nargs=2, default=(256, 512), metavar=("H", "W"))
    p.add_argument("--occ-scenes", type=int, default=60, help="synthetic scenes for the occlusion comparison")
    p.add_argument("--scene-timing", type=int, default=100, help="synthetic scenes for the single-core timing")
    p.add_argument("--quick", action="store_true", help="small sizes and counts (smoke test)")
    p.add_argument("--json", default=None, help="write the results here")
    args = p.parse_args(argv)
    if args.quick:
        args.samples, args.batch, args.workers, args.occ_scenes, args.scene_timing = 8, 4, [0, 1], 4, 4
    warnings.filterwarnings("ignore", message=".*reference.*")  # the render fallback warning, if any
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    env = {
        "cpu": _cpu_name(), "cores": os.cpu_count(), "load_avg_at_start": [round(x, 2) for x in os.getloadavg()],
        "python": platform.python_version(), "torch": torch.__version__, "numpy": np.__version__,
        "opencv": cv2.__version__,
    }
    h, w = args.size
    n = args.samples + args.batch  # the first batch is excluded from the rate
    rows = []
    kroot = Path(args.kitti_root)
    if kroot.is_dir():
        kitti = build_dataset("kitti2015", root=kroot, gt=None)
        crop = (min(256, h), min(512, w)) if args.quick else (256, 512)
        for nw in args.workers:
            r = _throughput(_Cycle(kitti, n, TrainPipeline(crop=crop, margin=128)), nw, args.batch)
            rows.append({"data": f"kitti_crops {crop[0]}x{crop[1]}+128", **r})
        # cache=True: decoded images kept in memory; with this small set every later read hits the cache
        # (the steady state of epochs after the first with persistent workers)
        cached = build_dataset("kitti2015", root=kroot, gt=None, cache=True)
        for nw in args.workers:
            r = _throughput(_Cycle(cached, n, TrainPipeline(crop=crop, margin=128)), nw, args.batch)
            rows.append({"data": f"kitti_crops {crop[0]}x{crop[1]}+128 cache=True", **r})
    else:
        print(f"(no KITTI 2015 root at {kroot}: kitti_crops rows skipped)")
    size = (64, 128) if args.quick else (h, w)
    for nw in args.workers:
        r = _throughput(SyntheticStereo(n=n, seed=0, size=size), nw, args.batch)
        rows.append({"data": f"synthetic {size[0]}x{size[1]}", **r})
    tsize = (64, 160) if args.quick else (256, 640)
    tcrop = (64, 128) if args.quick else (256, 512)
    for nw in args.workers:
        ds = SyntheticStereo(n=n, seed=0, size=tsize, transform=TrainPipeline(crop=tcrop, margin=tsize[1] - tcrop[1]))
        r = _throughput(ds, nw, args.batch)
        rows.append({"data": f"synthetic_train {tsize[0]}x{tsize[1]} -> {tcrop[0]}x{tcrop[1]}+{tsize[1] - tcrop[1]}", **r})

    print(f"# data throughput ({env['cpu']}, {env['cores']} cores, load avg {env['load_avg_at_start']}, "
          f"torch {env['torch']}, opencv {env['opencv']})")
    print(f"| {'data':48s} | workers | samples/s | first batch s |")
    print(f"|{'-' * 50}|---------|-----------|---------------|")
    for r in rows:
        print(f"| {r['data']:48s} | {r['workers']:7d} | {r['samples_per_s']:9.1f} | {r['first_batch_s']:13.2f} |")

    # single-core cost of one scene (this process runs with one torch / OpenCV thread)
    cfg_t = SyntheticConfig(size=size)
    generate_sample(0, 0, cfg_t)  # warm-up
    load0 = os.getloadavg()
    cpu, wall = [], []
    for i in range(args.scene_timing):
        c, t = time.process_time(), time.perf_counter()
        generate_sample(0, i, cfg_t)
        cpu.append(1000 * (time.process_time() - c))
        wall.append(1000 * (time.perf_counter() - t))
    load1 = os.getloadavg()
    q = lambda v: [round(float(x), 2) for x in np.percentile(v, [25, 50, 75])]  # noqa: E731
    scene_timing = {"size": list(size), "scenes": args.scene_timing, "cpu_ms_q25_median_q75": q(cpu),
                    "wall_ms_q25_median_q75": q(wall), "load_avg_before": [round(x, 2) for x in load0],
                    "load_avg_after": [round(x, 2) for x in load1]}
    print(f"\n# one synthetic scene {size[0]}x{size[1]} (both views, all GT, camera effects), one thread, "
          f"{args.scene_timing} scenes: CPU ms per scene median {scene_timing['cpu_ms_q25_median_q75'][1]} "
          f"(quartiles {scene_timing['cpu_ms_q25_median_q75'][0]}-{scene_timing['cpu_ms_q25_median_q75'][2]}), "
          f"wall ms median {scene_timing['wall_ms_q25_median_q75'][1]}; load avg {scene_timing['load_avg_before']} "
          f"-> {scene_timing['load_avg_after']}")

    # render-based occlusion estimate vs exact occlusion (ideal cameras: the estimate uses GT disparity only)
    cfg = SyntheticConfig(size=size, camera=False)
    occ = [occlusion_disagreement(generate_sample(0, i, cfg)) for i in range(args.occ_scenes)]
    keys = list(occ[0])
    summary = {k: {"median": float(np.median([o[k] for o in occ])), "mean": float(np.mean([o[k] for o in occ])),
                   "min": float(np.min([o[k] for o in occ])), "max": float(np.max([o[k] for o in occ]))}
               for k in keys}
    print(f"\n# render(left, disp, +1).valid vs exact noc, {args.occ_scenes} synthetic scenes {size[0]}x{size[1]} "
          f"(seed 0); fractions of image pixels, IoUs")
    print(f"| {'quantity':16s} | median | mean   | min    | max    |")
    print(f"|{'-' * 18}|--------|--------|--------|--------|")
    for k in keys:
        s = summary[k]
        print(f"| {k:16s} | {s['median']:.4f} | {s['mean']:.4f} | {s['min']:.4f} | {s['max']:.4f} |")
    med_false = statistics.median(o["false_collision"] / max(o["occ_render"], 1e-9) for o in occ)
    med_miss = statistics.median(o["missed_outside"] / max(o["occ_exact"], 1e-9) for o in occ)
    print(f"collisions: median {100 * med_false:.1f} % of the render-occluded pixels; occluders outside the left "
          f"image: median {100 * med_miss:.1f} % of the exactly occluded pixels")
    if args.json:
        Path(args.json).write_text(json.dumps({"env": env, "throughput": rows, "scene_timing": scene_timing, "occlusion": summary,
                                               "occlusion_per_scene": occ}, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
