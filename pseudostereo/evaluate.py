"""``pseudostereo eval`` and ``pseudostereo export-kitti``: score disparity maps by a benchmark's protocol,
and write a KITTI test-set submission.

``eval`` scores either predictions already on disk (``--pred-dir``: one file per sample, named after the
sample's ``meta["name"]``: ``NAME.png`` in the KITTI 16-bit encoding, ``NAME.pfm`` or ``NAME.npy``, also
looked up under ``DIR/disp_0/``) or a trained model (``--checkpoint``), against the GT of a dataset built
with ``pseudostereo.data.build_dataset``. The protocol follows the dataset (``pseudostereo.metrics``:
KITTI 2015 / 2012 as their devkits, dense datasets pixel-weighted, Middlebury per image); the table names the
metrics as the benchmark does, and ``--json`` writes every number, the rule used and the versions.

``export-kitti`` runs a checkpoint on the KITTI test split and writes ``OUT/disp_0/NNNNNN_10.png`` (uint16,
input size, ``d * 256``, 0 = invalid, an exact 0 stored as 1) and ``OUT/submission.zip`` holding
``disp_0/`` as the benchmark expects.
"""
from __future__ import annotations

import importlib
import json
import math
import platform
import re
import time
import zipfile
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import torch

from . import metrics as M

__all__ = [
    "DATASETS",
    "build_eval_dataset",
    "find_prediction",
    "read_prediction",
    "pred_dir_predictor",
    "model_predictor",
    "sgbm_predictor",
    "evaluate",
    "format_table",
    "to_json_ready",
    "write_json",
    "export_kitti",
    "add_parser",
]

DATASETS = ("kitti2012", "kitti2015", "sceneflow", "spring", "middlebury", "synthetic")
PRED_EXTS = (".png", ".pfm", ".npy")
KITTI_NAME = re.compile(r"^\d{6}_10$")
KITTI_TEST_SIZE = {"2012": 195, "2015": 200}


def _cli_error(msg: str) -> Exception:
    from .cli import CLIError

    return CLIError(msg)


# ----------------------------------------------------------------------------------------------------------
# data
# ----------------------------------------------------------------------------------------------------------
def build_eval_dataset(name: str, root=None, split: str = "training", **kwargs):
    """The dataset to evaluate on, via ``pseudostereo.data.build_dataset`` (docs/conventions.md).

    ``root`` may be ``None`` for a real dataset when ``PSEUDOSTEREO_<NAME>_ROOT`` or ``PSEUDOSTEREO_DATA``
    is set (the data package resolves it). A loader module missing from this checkout is reported as a
    user error naming the dataset.
    """
    if name not in DATASETS:
        raise _cli_error(f"--dataset must be one of {', '.join(DATASETS)}, got {name!r}")
    from . import data

    if name == "synthetic" and root is not None:
        raise _cli_error("--root does not apply to --dataset synthetic (scenes are generated)")
    module = data.DATASETS[name][0]
    try:
        importlib.import_module(f"{data.__name__}.{module}")
    except ModuleNotFoundError as exc:
        if exc.name != f"{data.__name__}.{module}":
            raise
        raise _cli_error(
            f"the {name} loader (pseudostereo.data.{module}) is not available in this checkout") from None
    return data.build_dataset(name, root=None if root is None else str(root), split=split, **kwargs)


def _name_of(sample: dict, index: int) -> str:
    meta = sample.get("meta") or {}
    return str(meta.get("name", f"{index:06d}"))


def find_prediction(pred_dir, name: str) -> Path:
    """The prediction file of sample ``name`` in ``pred_dir`` (``NAME.png|.pfm|.npy``, also under
    ``disp_0/``). Raises ``FileNotFoundError`` naming what was looked for."""
    base = Path(pred_dir)
    for folder in (base, base / "disp_0"):
        for ext in PRED_EXTS:
            p = folder / f"{name}{ext}"
            if p.is_file():
                return p
    raise FileNotFoundError(
        f"no prediction for sample {name!r} in --pred-dir {base} (looked for {name}.png|.pfm|.npy, "
        f"also under disp_0/)"
    )


def pred_dir_predictor(pred_dir) -> Callable[[dict], tuple]:
    """A function ``sample -> (disp, valid)`` reading the sample's prediction file from ``pred_dir``
    (:func:`find_prediction`, :func:`read_prediction`); the sample must carry ``meta["name"]``."""

    def predict(sample: dict):
        name = (sample.get("meta") or {}).get("name")
        if name is None:
            raise ValueError("a sample without meta['name'] cannot be matched to a file in --pred-dir")
        return read_prediction(find_prediction(pred_dir, str(name)))

    return predict


def read_prediction(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a prediction file: ``(disp float32 [H, W] px, valid bool [H, W])``. PNG = KITTI encoding
    (0 = no estimate), PFM / NPY = float (non-finite or negative = no estimate)."""
    from .data import io

    p = Path(path)
    if p.suffix.lower() == ".npy":
        try:
            d = np.load(p, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise ValueError(f"{p}: not a readable .npy array ({exc})") from None
        d = np.asarray(d, dtype=np.float32)
        while d.ndim > 2 and d.shape[0] == 1:  # [1, H, W] or [1, 1, H, W]
            d = d[0]
        if d.ndim != 2:
            raise ValueError(f"{p}: a prediction must be one [H, W] map, got shape {d.shape}")
    else:
        d, valid = io.read_disparity(p)
        if p.suffix.lower() == ".png":
            return d, valid
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(d) & (d >= 0)
    return np.where(valid, d, 0).astype(np.float32), valid


def sgbm_predictor(num_disp: int = 192, block: int = 5, lr_check: bool = False) -> Callable[[dict], tuple]:
    """A classical reference method: OpenCV semi-global block matching on the 8-bit grey views.

    A function ``sample -> (disp float32 [H, W] px, valid bool [H, W])``, left view. ``num_disp`` is
    rounded up to a multiple of 16 and capped by the image width; ``valid`` is False where SGBM gives no
    estimate (the left border strip, and with ``lr_check`` the pixels failing the left-right check); the
    protocols complete those by the KITTI rule. P1 / P2 = 8 / 32 * 3 * block^2 (the OpenCV sample values),
    uniqueness check off, no speckle filter: a plain, dense SGBM.
    """
    import cv2

    if num_disp < 1 or block < 1 or block % 2 == 0:
        raise ValueError(f"sgbm needs num_disp >= 1 and an odd block >= 1, got {num_disp}, {block}")

    def grey(img) -> np.ndarray:
        a = torch.as_tensor(img).detach().cpu().float().clamp(0, 1).numpy()
        return np.round((0.299 * a[0] + 0.587 * a[1] + 0.114 * a[2]) * 255).astype(np.uint8)

    def predict(sample: dict):
        left, right = grey(sample["left"]), grey(sample["right"])
        w = left.shape[1]
        nd = min(int(math.ceil(num_disp / 16.0)) * 16, max(16, (w // 16) * 16))
        matcher = cv2.StereoSGBM_create(
            minDisparity=0, numDisparities=nd, blockSize=block, P1=8 * 3 * block * block,
            P2=32 * 3 * block * block, disp12MaxDiff=1 if lr_check else -1, uniquenessRatio=0,
            speckleWindowSize=0, speckleRange=0, mode=cv2.STEREO_SGBM_MODE_SGBM)
        raw = matcher.compute(left, right)  # int16, 16 * disparity, (minDisparity - 1) * 16 = invalid
        valid = raw >= 0
        return np.where(valid, raw.astype(np.float32) / 16.0, 0.0).astype(np.float32), valid

    return predict


def model_predictor(model: torch.nn.Module, device) -> Callable[[dict], np.ndarray]:
    """A function ``sample -> left-view disparity float32 [H, W]`` running ``model`` (eval mode) on
    ``sample["left"], sample["right"]`` ([3, H, W] in [0, 1]) on ``device``."""
    model.eval()

    @torch.inference_mode()
    def predict(sample: dict) -> np.ndarray:
        left = torch.as_tensor(sample["left"]).to(device)[None]
        right = torch.as_tensor(sample["right"]).to(device)[None]
        out = model(left, right)
        if isinstance(out, (list, tuple)):
            out = out[-1]
        if out.shape[-2:] != left.shape[-2:]:
            raise ValueError(f"the model returned {tuple(out.shape)} for an input of {tuple(left.shape)}")
        return out.reshape(out.shape[-2:]).float().cpu().numpy()

    return predict


# ----------------------------------------------------------------------------------------------------------
# evaluation
# ----------------------------------------------------------------------------------------------------------
def _vis_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name)


def evaluate(samples: Iterable[dict], predict: Callable[[dict], object], protocol, save_vis=None,
             limit: int | None = None, progress: Callable[[str], None] | None = None) -> dict:
    """Score ``predict(sample)`` on every sample with ``protocol`` (a ``pseudostereo.metrics`` protocol).

    ``predict`` returns a disparity [H, W] (numpy or torch) or a tuple ``(disp, valid)`` where ``valid``
    marks pixels that hold an estimate. ``save_vis``: folder for one panel PNG per sample (left image,
    prediction (pixels without an estimate black), GT, KITTI error map of the completed prediction that
    was scored). Returns ``protocol.result()`` plus timing.
    """
    t0 = time.perf_counter()
    n = 0
    for i, sample in enumerate(samples):
        if limit is not None and i >= limit:
            break
        name = _name_of(sample, i)
        out = predict(sample)
        pred, pvalid = out if isinstance(out, tuple) else (out, None)
        try:
            rec = protocol.add(pred, sample, pred_valid=pvalid)
        except ValueError as exc:
            raise ValueError(f"sample {name}: {exc}") from None
        if save_vis is not None:
            from . import vis

            shown = pred if pvalid is None else M.kitti_complete(pred, pvalid)  # the values scored
            vis.save_panel(Path(save_vis) / f"{_vis_name(name)}.png", sample["left"], shown, sample.get("disp"),
                           sample.get("valid"), sample.get("noc"), pred_valid=pvalid)
        if progress is not None:
            progress(f"{name}: " + ", ".join(f"{k}={v:.4g}" for k, v in rec.items()
                                             if isinstance(v, float) and k != "name"))
        n += 1
    if n == 0:
        raise ValueError("the dataset has no samples to evaluate")
    res = protocol.result()
    res["seconds"] = time.perf_counter() - t0
    return res


def _fmt(value, unit: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if unit == "count":
        return str(int(value))
    if unit == "%":
        return f"{value:.2f}"
    if unit == "ratio":
        return f"{value:.2f}"
    return f"{value:.3f}"


def format_table(result: dict) -> str:
    """A readable table of a protocol result: one row per group (All / Noc / ...), benchmark names as
    columns (for KITTI 2012 the group part of "Out-Noc@3px" is the row, so the column reads "Out@3px")."""
    units = result.get("units", {})
    lines = [f"{result['protocol']}: {result['n_images']} images", f"rule: {result['rule']}"]
    groups = result["groups"]
    flank = groups.get("Flanks")
    plain = {g: r for g, r in groups.items() if g != "Flanks"}

    def short(grp, key):
        return key.replace(f"-{grp}", "")

    cols: list[str] = []
    for grp, row in plain.items():
        for k in row:
            if short(grp, k) not in cols:
                cols.append(short(grp, k))
    unit_of = {short(g, k): units.get(k, "") for g, r in plain.items() for k in r}
    head = ["group"] + [c + (f" [{unit_of[c]}]" if unit_of[c] in ("%", "px") else "") for c in cols]
    rows = [head]
    for grp, row in plain.items():
        vals = {short(grp, k): v for k, v in row.items()}
        rows.append([grp] + [_fmt(vals.get(c), unit_of[c]) if c in vals else "" for c in cols])
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    for j, r in enumerate(rows):
        lines.append("  ".join(s.rjust(w) if i else s.ljust(w) for i, (s, w) in enumerate(zip(r, widths))))
        if j == 0:
            lines.append("  ".join("-" * w for w in widths))
    if flank:
        lines.append("occlusion flanks (left = background hidden from the right camera, right = seen by both):")
        lines.append("  " + "  ".join(f"{k}={_fmt(v, units.get(k, ''))}" for k, v in flank.items()))
    for note in result.get("notes", []):
        lines.append(f"note: {note}")
    return "\n".join(lines)


def to_json_ready(obj):
    """Recursively convert numpy scalars / tuples and replace NaN / inf by ``None`` (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): to_json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_json_ready(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(obj, path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(to_json_ready(obj), indent=2, allow_nan=False) + "\n")
    return p


def versions() -> dict:
    """The versions a result depends on, down to the CPU's vector ISA (docs/training.md: torch and OpenCV sum and
    interpolate differently across them, so the last digits of a trained model's numbers do too)."""
    import cv2

    from . import __version__

    return {"pseudostereo": __version__, "torch": torch.__version__, "numpy": np.__version__,
            "opencv": cv2.__version__, "python": platform.python_version(),
            "cpu_capability": torch.backends.cpu.get_cpu_capability()}


def _parse_size(text: str | None):
    if text is None:
        return None
    m = re.fullmatch(r"(\d+)[xX,](\d+)", text.strip())
    if not m:
        raise _cli_error(f"--size must be HxW (e.g. 256x512), got {text!r}")
    return int(m.group(1)), int(m.group(2))


def _dataset_kwargs(args) -> dict:
    if args.dataset == "synthetic":
        kw = {"n": args.num, "seed": args.seed}
        size = _parse_size(args.size)
        if size is not None:
            kw["size"] = size
        return kw
    if args.num is not None or args.size is not None:
        raise _cli_error("--num and --size apply to --dataset synthetic only")
    kw = {}
    if args.gt is not None:
        if not args.dataset.startswith("kitti"):
            raise _cli_error("--gt applies to --dataset kitti2012 / kitti2015 only")
        kw["gt"] = args.gt
    if args.half:
        if args.dataset != "spring":
            raise _cli_error("--half applies to --dataset spring only")
        kw["half"] = True
    return kw


def _load_model(path, device):
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"--checkpoint {p}: no such file")
    from .checkpoint import load_model

    model, _cfg = load_model(p, device)
    return model


def _device(text: str) -> torch.device:
    try:
        dev = torch.device(text)
    except RuntimeError:
        raise _cli_error(f"--device must be a torch device (cpu, cuda, cuda:1), got {text!r}") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise _cli_error("--device cuda requested but CUDA is not available")
    return dev


def run_eval(args) -> int:
    if args.limit is not None and args.limit < 1:
        raise _cli_error(f"--limit must be >= 1, got {args.limit}")
    if args.num is not None and args.num < 1:
        raise _cli_error(f"--num must be >= 1, got {args.num}")
    if args.dataset == "synthetic" and args.num is None:
        args.num = 8
    ds = build_eval_dataset(args.dataset, args.root, args.split, **_dataset_kwargs(args))
    protocol = M.build_protocol(args.dataset, max_disp=args.max_disp)
    source: dict = {}
    if args.pred_dir is not None:
        pred_dir = Path(args.pred_dir)
        if not pred_dir.is_dir():
            raise FileNotFoundError(f"--pred-dir {pred_dir}: no such folder")
        source = {"pred_dir": str(pred_dir)}
        predict = pred_dir_predictor(pred_dir)
    elif args.baseline is not None:
        source = {"baseline": "opencv-sgbm", "num_disp": args.sgbm_disp, "block": 5,
                  "opencv": __import__("cv2").__version__}
        predict = sgbm_predictor(args.sgbm_disp)
    else:
        device = _device(args.device)
        model = _load_model(args.checkpoint, device)
        source = {"checkpoint": str(args.checkpoint), "device": str(device),
                  "model": type(model).__name__}
        predict = model_predictor(model, device)
    progress = (lambda s: print(s, flush=True)) if args.verbose else None
    res = evaluate(ds, predict, protocol, save_vis=args.save_vis, limit=args.limit, progress=progress)
    print(format_table(res))
    if args.json:
        out = {"command": "eval", "dataset": args.dataset, "root": args.root, "split": args.split,
               "dataset_options": _dataset_kwargs(args), "source": source, "result": res, "versions": versions()}
        print(f"wrote {write_json(out, args.json)}")
    if args.save_vis:
        print(f"pictures in {args.save_vis}")
    return 0


# ----------------------------------------------------------------------------------------------------------
# KITTI submission
# ----------------------------------------------------------------------------------------------------------
def export_kitti(samples: Iterable[dict], predict: Callable[[dict], np.ndarray], out_dir, make_zip: bool = True,
                 progress: Callable[[str], None] | None = None) -> dict:
    """Write ``out_dir/disp_0/NNNNNN_10.png`` for every sample (KITTI encoding, input size) and, with
    ``make_zip``, ``out_dir/submission.zip`` containing ``disp_0/``. Returns ``{"n", "files", "zip"}``."""
    from .data import io

    out = Path(out_dir)
    disp_dir = out / "disp_0"
    disp_dir.mkdir(parents=True, exist_ok=True)
    files = []
    for i, sample in enumerate(samples):
        name = _name_of(sample, i)
        if not KITTI_NAME.match(name):
            raise ValueError(f"sample {i} is named {name!r}; a KITTI submission needs NNNNNN_10 names")
        d = np.asarray(predict(sample), dtype=np.float32)
        h, w = sample["left"].shape[-2:]
        if d.shape != (h, w):
            raise ValueError(f"sample {name}: prediction {d.shape} is not the input size {(h, w)}")
        d = np.where(np.isfinite(d), np.maximum(d, 0.0), 0.0)  # every pixel an estimate (>= 0)
        path = disp_dir / f"{name}.png"
        io.write_kitti_disparity(path, d, np.ones_like(d, bool))
        files.append(path)
        if progress is not None:
            progress(f"wrote {path}")
    if not files:
        raise ValueError("the test split has no samples to export")
    zpath = None
    if make_zip:
        zpath = out / "submission.zip"
        with zipfile.ZipFile(zpath, "w", compression=zipfile.ZIP_DEFLATED) as z:
            for f in sorted(files):
                z.write(f, arcname=f"disp_0/{f.name}")
    return {"n": len(files), "files": [str(f) for f in files], "zip": None if zpath is None else str(zpath)}


def run_export(args) -> int:
    device = _device(args.device)
    ds = build_eval_dataset(f"kitti{args.benchmark}", args.root, args.split)
    model = _load_model(args.checkpoint, device)
    res = export_kitti(ds, model_predictor(model, device), args.out, make_zip=not args.no_zip,
                       progress=(lambda s: print(s, flush=True)) if args.verbose else None)
    expected = KITTI_TEST_SIZE[args.benchmark]
    print(f"wrote {res['n']} disparity maps to {Path(args.out) / 'disp_0'}"
          + (f" and {res['zip']}" if res["zip"] else ""))
    if args.split == "testing" and res["n"] != expected:
        print(f"warning: KITTI {args.benchmark} has {expected} test pairs, this root gave {res['n']}: "
              "the benchmark will reject an incomplete submission")
    return 0


# ----------------------------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------------------------
def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "eval", help="score predictions on disk or a checkpoint by a benchmark's protocol",
        description="Score disparity predictions (--pred-dir) or a trained model (--checkpoint) against a "
        "dataset's ground truth, with the benchmark's own protocol; prints a table, writes JSON.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--pred-dir", help="folder of predictions NAME.png (KITTI 16-bit) | NAME.pfm | NAME.npy")
    src.add_argument("--checkpoint", help="a checkpoint written by the trainer; runs its model")
    src.add_argument("--baseline", choices=("sgbm",),
                     help="score a classical reference method instead (OpenCV SGBM, CPU)")
    p.add_argument("--dataset", required=True, choices=DATASETS)
    p.add_argument("--root", help="dataset root folder (not needed for synthetic)")
    p.add_argument("--split", default="training", help="dataset split (default: training)")
    p.add_argument("--json", help="write every number, the protocol and the versions to this file")
    p.add_argument("--save-vis", metavar="DIR", help="write one panel PNG per sample here")
    p.add_argument("--gt", choices=("occ", "noc"), default=None,
                   help="KITTI: which GT the frames must have: occ (default; All and, where present, Noc) "
                   "or noc (Noc only, for frames with a noc map but no occ map)")
    p.add_argument("--half", action="store_true",
                   help="Spring: the paper's half resolution (960 x 540 images, GT subsampled and halved)")
    p.add_argument("--max-disp", type=float, default=None,
                   help="dense datasets: score only d_gt < MAX_DISP (SceneFlow default 192)")
    p.add_argument("--device", default="cpu", help="device for --checkpoint (default: cpu)")
    p.add_argument("--sgbm-disp", type=int, default=192, help="--baseline sgbm: disparity range (default 192)")
    p.add_argument("--limit", type=int, default=None, help="evaluate only the first N samples")
    p.add_argument("--num", type=int, default=None, help="synthetic: number of scenes (default 8)")
    p.add_argument("--seed", type=int, default=0, help="synthetic: seed of the scene set (default 0)")
    p.add_argument("--size", default=None, help="synthetic: HxW (default: the generator's)")
    p.add_argument("-v", "--verbose", action="store_true", help="print one line per sample")
    p.set_defaults(func=run_eval)

    q = subparsers.add_parser(
        "export-kitti", help="write a KITTI 2012/2015 test-set submission (disp_0/*.png + zip)",
        description="Run a checkpoint on the KITTI test split and write disp_0/NNNNNN_10.png (uint16, input "
        "size, d*256, 0 = invalid) and submission.zip.")
    q.add_argument("--checkpoint", required=True)
    q.add_argument("--root", required=True, help="KITTI root (the folder holding testing/)")
    q.add_argument("--benchmark", required=True, choices=("2012", "2015"))
    q.add_argument("--out", required=True, help="output folder")
    q.add_argument("--split", default="testing", help="split to export (default: testing)")
    q.add_argument("--device", default="cpu")
    q.add_argument("--no-zip", action="store_true", help="write the PNGs only")
    q.add_argument("-v", "--verbose", action="store_true")
    q.set_defaults(func=run_export)
