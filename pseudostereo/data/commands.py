"""``pseudostereo make-synthetic``: write a synthetic set to disk in the KITTI 2015 layout.

``OUT/training/image_2/NNNNNN_10.png`` (left), ``image_3/`` (right), ``disp_occ_0/`` (left-view disparity,
every pixel), ``disp_noc_0/`` (only pixels visible in the right view), ``obj_map/`` (uint8, 0 = background),
as 16-bit KITTI disparity PNGs, so every KITTI tool (and ``build_dataset("kitti2015", OUT)``) reads it.
``OUT/synthetic.json`` records the seed, count and generator configuration. Disparities are quantised to
1/256 px by the PNG encoding.
"""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import cv2
import numpy as np

__all__ = ["add_parser", "make_synthetic"]


def make_synthetic(out, n: int, seed: int = 0, size=(256, 512), overwrite: bool = False, verbose: bool = False,
                   **config) -> Path:
    """Write ``n`` scenes of the set ``seed`` under ``out/training`` (KITTI 2015 layout); returns that folder.

    Raises:
        FileExistsError: ``out/training/image_2`` already holds PNGs and ``overwrite`` is False.
    """
    from . import io
    from .synthetic import SyntheticConfig, generate_sample

    if n < 1:
        raise ValueError(f"--n must be >= 1, got {n}")
    cfg = SyntheticConfig(size=tuple(size), **config)
    base = Path(out) / "training"
    if not overwrite and (base / "image_2").is_dir() and any((base / "image_2").glob("*.png")):
        raise FileExistsError(f"{base / 'image_2'} already holds images; pass --overwrite to replace them")
    dirs = {k: base / k for k in ("image_2", "image_3", "disp_occ_0", "disp_noc_0", "obj_map")}
    for d in dirs.values():
        d.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for i in range(n):
        s = generate_sample(seed, i, cfg)
        name = f"{i:06d}_10.png"
        io.write_image(dirs["image_2"] / name, s["left"])
        io.write_image(dirs["image_3"] / name, s["right"])
        disp = s["disp"][0].numpy()
        io.write_kitti_disparity(dirs["disp_occ_0"] / name, disp, s["valid"][0].numpy())
        io.write_kitti_disparity(dirs["disp_noc_0"] / name, disp, s["noc"][0].numpy())
        obj = s["obj_map"][0].numpy()
        if obj.max() > 255:
            raise ValueError(f"scene {i}: {obj.max()} objects do not fit an 8-bit obj_map")
        cv2.imwrite(str(dirs["obj_map"] / name), obj.astype(np.uint8))
        if verbose and (i + 1) % 50 == 0:
            print(f"  {i + 1}/{n} scenes ({(i + 1) / (time.perf_counter() - t0):.1f}/s)")
    record = {"generator": "pseudostereo.data.synthetic", "seed": seed, "n": n,
              "config": dataclasses.asdict(cfg), "layout": "KITTI 2015 (training/image_2, image_3, disp_occ_0, "
              "disp_noc_0, obj_map)"}
    (Path(out) / "synthetic.json").write_text(json.dumps(record, indent=2) + "\n")
    return base


def _cmd(args) -> int:
    from ..cli import CLIError

    h, w = args.size
    config = {}
    if args.max_disp is not None:
        config["max_disp"] = args.max_disp
    if args.no_camera:
        config["camera"] = False
    try:
        base = make_synthetic(args.out, args.n, seed=args.seed, size=(h, w), overwrite=args.overwrite,
                              verbose=True, **config)
    except FileExistsError as exc:
        raise CLIError(str(exc)) from None
    print(f"wrote {args.n} synthetic scenes ({h}x{w}, seed {args.seed}) to {base} in the KITTI 2015 layout")
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "make-synthetic", help="write synthetic stereo scenes with exact GT in the KITTI 2015 layout",
        description=__doc__.strip().splitlines()[0],
    )
    p.add_argument("out", help="output folder (gets training/image_2, image_3, disp_occ_0, disp_noc_0, obj_map)")
    p.add_argument("--n", type=int, required=True, help="number of scenes")
    p.add_argument("--seed", type=int, default=0, help="seed of the set (same seed, same scenes; default 0)")
    p.add_argument("--size", type=int, nargs=2, metavar=("H", "W"), default=(256, 512),
                   help="image size in pixels (default 256 512)")
    p.add_argument("--max-disp", type=float, default=None, help="largest disparity in px (default W/4)")
    p.add_argument("--no-camera", action="store_true", help="identical ideal cameras (no gain/bias/blur/noise)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing set in OUT")
    p.set_defaults(func=_cmd)
