"""``pseudostereo train`` and ``pseudostereo infer``.

``pseudostereo train`` with no arguments runs the embedded default (synthetic scenes, the tiny model, preset g,
on the CPU in a few minutes) and prints the evaluation of the trained model against the untrained one on
held-out synthetic scenes. Everything else: ``--config FILE``, ``--preset``, ``--model``, ``--data``,
``--data-root``, ``--steps``, ``--set key=value`` (docs/training.md).
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import time
from pathlib import Path

import numpy as np
import torch

from .cli import CLIError
from .config import PRESETS, ConfigError, embedded_default, load_config, resolve

__all__ = ["add_parser", "cmd_train", "cmd_infer"]


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "train",
        help="train a model with the pseudo-stereo framework (no arguments: the embedded CPU demo)",
        description="Self-supervised training. With no --config, the embedded default: synthetic scenes, "
        "the tiny model, preset g, a few minutes on a CPU; a GPU is used when present.",
    )
    p.add_argument("--config", help="YAML config (configs/*.yaml); default: the embedded default")
    p.add_argument("--preset", help=f"framework preset, one of {', '.join(PRESETS)} (paper Table 3)")
    p.add_argument("--model", help="backbone name (pseudostereo.models.list_models())")
    p.add_argument("--data", help="training dataset name (synthetic, kitti2015, kitti2012, sceneflow, spring, folder, ...)")
    p.add_argument("--data-root", help="root folder of the training dataset")
    p.add_argument("--steps", type=int, help="number of training steps")
    p.add_argument("--device", help="cpu, cuda, cuda:N or auto")
    p.add_argument("--out", help="run folder (default: runs/<date>-<model>-<preset> in the current folder)")
    p.add_argument("--resume", help="checkpoint to continue from exactly (its config is used)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config key, e.g. --set optim.lr=2e-4 (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)

    q = subparsers.add_parser("infer", help="predict the disparity of one stereo pair with a trained checkpoint",
                              description="Predict the left-view disparity of LEFT/RIGHT with CKPT.")
    q.add_argument("--checkpoint", required=True, help="checkpoint written by `pseudostereo train`")
    q.add_argument("left", help="left image file")
    q.add_argument("right", help="right image file")
    q.add_argument("-o", "--output", required=True, help="output PNG: 16-bit KITTI encoding (d * 256), or a colour map with --color")
    q.add_argument("--color", action="store_true", help="write a colour visualisation instead of 16-bit disparity")
    q.add_argument("--device", default="auto", help="cpu, cuda or auto")
    q.set_defaults(func=cmd_infer)


# ----------------------------------------------------------------------------------------------------------


def _build_config(args):
    from .models import list_models

    overrides = list(args.overrides)
    if args.preset is not None:
        if args.preset not in PRESETS:
            raise CLIError(f"unknown preset {args.preset!r} (choose one of {', '.join(PRESETS)})")
        overrides.append(f"framework.preset={args.preset}")
    if args.model is not None:
        if args.model not in list_models():
            raise CLIError(f"unknown model {args.model!r} (available: {', '.join(list_models())})")
        overrides.append(f"model.name={args.model}")
    if args.data is not None:
        # the base config's data.kwargs belong to its dataset (the embedded default's are synthetic-scene
        # options): start another dataset with none; a --set data.kwargs... still applies after this
        overrides.insert(0, "data.kwargs={}")
        overrides.insert(0, f"data.name={args.data}")
    if args.data_root is not None:
        if not Path(args.data_root).exists():
            raise CLIError(f"data root not found: {args.data_root}")
        overrides.append(f"data.root={args.data_root}")
    if args.steps is not None:
        overrides.append(f"train.steps={args.steps}")
    if args.device is not None:
        overrides.append(f"train.device={args.device}")
    try:
        base = None if args.config else embedded_default()
        cfg = resolve(load_config(args.config, overrides, base=base))
    except ConfigError as exc:
        raise CLIError(str(exc)) from None
    if cfg.model.name not in list_models():
        raise CLIError(f"unknown model {cfg.model.name!r} in model.name (available: {', '.join(list_models())})")
    if cfg.data.root is not None and not Path(cfg.data.root).exists():
        raise CLIError(f"data root not found: {cfg.data.root} (data.root)")
    return cfg


def _fmt(v) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.3f}"


def _eval_table(before: dict | None, after: dict | None) -> str:
    from .trainer import summarize_eval

    b, a = summarize_eval(before), summarize_eval(after)
    rows = [("EPE (px)", "EPE"), ("D1 (%)", "D1"), ("occluded EPE (px)", "EPE-occ"),
            ("flank ratio L/R (EPE)", "flank-ratio")]
    lines = [f"{'metric':<24}{'untrained':>12}{'trained':>12}"]
    for label, key in rows:
        lines.append(f"{label:<24}{_fmt(b.get(key)):>12}{_fmt(a.get(key)):>12}")
    return "\n".join(lines)


def cmd_train(args) -> int:
    from .trainer import TrainingError, train

    if args.resume:
        from .checkpoint import CheckpointError, load_checkpoint
        from .config import Config, apply_overrides, from_dict

        other = [n for n in ("config", "preset", "model", "data", "data_root") if getattr(args, n) is not None]
        if other or args.overrides:
            names = [f"--{n.replace('_', '-')}" for n in other] + (["--set"] if args.overrides else [])
            raise CLIError(f"--resume continues the job of the checkpoint; only --steps, --device and --out "
                           f"may change (got {', '.join(names)})")
        try:
            ckpt = load_checkpoint(args.resume)
        except CheckpointError as exc:
            raise CLIError(str(exc)) from None
        cfg = from_dict(Config, ckpt["config"])
        extra = []
        if args.steps is not None:  # train further (the cosine is then stretched to the new length)
            if args.steps < ckpt["step"]:
                raise CLIError(f"--steps {args.steps} is before the checkpoint's step {ckpt['step']}")
            extra.append(f"train.steps={args.steps}")
        if args.device is not None:
            extra.append(f"train.device={args.device}")
        cfg = resolve(apply_overrides(cfg, extra))
        out = Path(args.out) if args.out else Path(args.resume).resolve().parent
    else:
        cfg = _build_config(args)
        out = Path(args.out) if args.out else (
            Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{cfg.model.name}-{cfg.framework.preset}")
    rank = int(os.environ.get("RANK", "0"))
    if rank == 0:
        print(f"pseudostereo train: model {cfg.model.name}, preset {cfg.framework.preset}, data {cfg.data.name}, "
              f"{cfg.train.steps} steps, batch {cfg.train.batch_size}, crop {cfg.data.crop}, run folder {out}")
    try:
        res = train(cfg, out, resume=args.resume, progress=not args.no_progress)
    except TrainingError as exc:
        raise CLIError(str(exc)) from None
    if res.interrupted is not None:
        if rank == 0:
            print(f"{res.interrupted}: stopped at step {res.steps} of {cfg.train.steps}; checkpoint: {res.checkpoint}\n"
                  f"continue with: pseudostereo train --resume {res.checkpoint}")
        if torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()
        return 128 + int(getattr(signal, res.interrupted))  # the shell's code for "ended by this signal"
    if rank == 0:
        if res.losses:
            n = max(len(res.losses) // 10, 1)
            first = sum(v for _, v in res.losses[:n]) / n
            last = sum(v for _, v in res.losses[-n:]) / n
            print(f"loss: {first:.4f} (first {n} steps) -> {last:.4f} (last {n} steps); "
                  f"{len(res.skipped)} skipped steps; {res.seconds:.0f} s")
        if res.eval_after is not None:
            print(f"evaluation on held-out {cfg.eval.dataset} scenes ({res.eval_after.get('n_images')} images):")
            print(_eval_table(res.eval_before, res.eval_after))
            _picture(cfg, res, out)
        print(f"checkpoint: {res.checkpoint}")
    if torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()
    return 0


def _picture(cfg, res, out: Path) -> None:
    """left | prediction | error of the first held-out scene, from the final checkpoint."""
    from .checkpoint import load_model
    from .data import build_dataset

    model, _ = load_model(res.checkpoint, "cpu")
    ds = build_dataset(cfg.eval.dataset, root=cfg.eval.root, split=cfg.eval.split, **cfg.eval.kwargs)
    s = ds[0]
    with torch.no_grad():
        pred = model(s["left"][None], s["right"][None])[0]
    from .vis import save_panel

    save_panel(out / "prediction.png", s["left"], pred, s.get("disp"), s.get("valid"), s.get("noc"))
    print(f"picture: {out / 'prediction.png'} (left | prediction | ground truth | error, KITTI colours)")


# ----------------------------------------------------------------------------------------------------------


def cmd_infer(args) -> int:
    from .checkpoint import CheckpointError, load_model
    from .data.io import read_image, write_kitti_disparity
    from .trainer import resolve_device

    for name, p in (("left", args.left), ("right", args.right)):
        if not Path(p).is_file():
            raise CLIError(f"{name} image not found: {p}")
    try:
        left, right = read_image(args.left), read_image(args.right)
    except (OSError, ValueError) as exc:
        raise CLIError(f"cannot read the input images: {exc}") from None
    if left.shape != right.shape:
        raise CLIError(f"left and right images differ in size: {args.left} is {left.shape[2]}x{left.shape[1]}, "
                       f"{args.right} is {right.shape[2]}x{right.shape[1]} (W x H); a rectified pair has one size")
    try:
        device = resolve_device(args.device)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    try:
        model, cfg = load_model(args.checkpoint, device)
    except CheckpointError as exc:
        raise CLIError(str(exc)) from None
    with torch.no_grad():
        pred = model(torch.from_numpy(left)[None].to(device), torch.from_numpy(right)[None].to(device))
    d = pred[0, 0].float().cpu().numpy()
    out = Path(args.output)
    if args.color:
        from .vis import colorize, write_png

        write_png(out, colorize(d, max(float(d.max()), 1.0)))
    else:
        write_kitti_disparity(out, np.clip(d, 0, None))
    print(f"{out}: disparity {d.shape[1]}x{d.shape[0]}, range {d.min():.2f} .. {d.max():.2f} px "
          f"({'colour map' if args.color else '16-bit KITTI PNG, d = value / 256'})")
    return 0
