"""Time training steps of presets a and g on one batch and backbone, and the parts that make up g's extra cost.

The inherent extra cost of preset g over the standard step (a) is one no-grad forward pass on the wide crops
(the generation of D^L or D^R) plus rendering (the pseudo view and the occlusion mask). The check is

    t(g) <= 1.1 * (t(a) + t(gen))        and        t(render + mask) <= 2 % of t(g)

Each timing is the median over ``--iters`` repetitions after ``--warmup``, with the device synchronised
before and after (CUDA events would time the same span). A step = forward, backward, Adam update.
Preset g alternates the L and R branches (as its coin does on average); both are reported.

Usage (GPU machine, the issue's setting):
    python benchmarks/bench_train_step.py --device cuda --model psmnet --batch 8 --size 256 512 --json OUT.json
CPU smoke test:
    python benchmarks/bench_train_step.py --device cpu --model tiny --batch 2 --size 64 128 --iters 3 --warmup 1
"""
from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
import warnings
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pseudostereo  # noqa: E402
from pseudostereo.config import Config, resolve  # noqa: E402
from pseudostereo.framework import PseudoStereoFramework  # noqa: E402
from pseudostereo.models import create_model  # noqa: E402
from pseudostereo.occlusion import occlusion_mask  # noqa: E402


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _time(fn, device, iters: int, warmup: int) -> list[float]:
    for _ in range(warmup):
        fn()
    _sync(device)
    out = []
    for _ in range(iters):
        _sync(device)
        t0 = time.perf_counter()
        fn()
        _sync(device)
        out.append(time.perf_counter() - t0)
    return out


def _framework(model, preset: str, amp_dtype, branch: bool | None):
    cfg = Config()
    cfg.framework.preset = preset
    cfg.framework.real_pairs_steps = 0
    cfg = resolve(cfg)
    fw = PseudoStereoFramework(model, cfg.framework, cfg.loss, amp_dtype=amp_dtype)
    if branch is not None:  # fix the coin so that L and R are timed separately
        fw.choose_branches = lambda b, step: torch.full((b,), branch, dtype=torch.bool)
    return fw


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--model", default="psmnet")
    p.add_argument("--model-kwargs", default="{}", help='JSON, e.g. \'{"max_disp": 64}\'')
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--size", type=int, nargs=2, default=(256, 512), metavar=("H", "W"))
    p.add_argument("--margin", type=int, default=128)
    p.add_argument("--amp", choices=("auto", "bf16", "off"), default="auto", help="auto: bf16 on CUDA, off on CPU")
    p.add_argument("--iters", type=int, default=20)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: leave as is)")
    p.add_argument("--json", default=None, help="write the results here")
    a = p.parse_args(argv)

    warnings.filterwarnings("ignore", message=".*pure-PyTorch reference render.*")
    if a.threads:
        torch.set_num_threads(a.threads)
    device = torch.device(a.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        p.error("--device cuda but no CUDA device is available")
    amp_dtype = torch.bfloat16 if (a.amp == "bf16" or (a.amp == "auto" and device.type == "cuda")) else None
    torch.manual_seed(a.seed)
    model = create_model(a.model, **json.loads(a.model_kwargs)).to(device).train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    b, (h, w), m = a.batch, a.size, a.margin
    g = torch.Generator().manual_seed(a.seed)
    lw = torch.rand(b, 3, h, w + m, generator=g).to(device)
    rw = torch.rand(b, 3, h, w + m, generator=g).to(device)
    batch = {"left": lw[..., :w].contiguous(), "right": rw[..., :w].contiguous(), "left_wide": lw, "right_wide": rw}

    def step_fn(fw):
        def run():
            out = fw(batch, 1000)
            opt.zero_grad(set_to_none=True)
            out.loss.backward()
            opt.step()
        return run

    fw_a = _framework(model, "a", amp_dtype, None)
    fw_gl = _framework(model, "g", amp_dtype, False)
    fw_gr = _framework(model, "g", amp_dtype, True)
    right_all = torch.ones(b, dtype=torch.bool, device=device)
    left_all = torch.zeros(b, dtype=torch.bool, device=device)
    d_wide = torch.rand(b, 1, h, w + m, generator=g).to(device) * (w / 8)
    d_crop = d_wide[..., :w].contiguous()

    def gen_fn():  # the no-grad generation forward on the wide crops (the L branch's; R adds two flips)
        fw_gl.estimate(lw, rw, left_all)

    def render_mask_fn():  # pseudo view on the wide crop + occlusion mask on the training crop
        with torch.no_grad():
            pseudostereo.render(lw, d_wide, 1.0, 4)
            occlusion_mask(d_crop, 1.0, test="tolerant", tau=1.0, erode=True)

    times = {}
    times["a"] = _time(step_fn(fw_a), device, a.iters, a.warmup)
    times["g_L"] = _time(step_fn(fw_gl), device, a.iters, a.warmup)
    times["g_R"] = _time(step_fn(fw_gr), device, a.iters, a.warmup)
    times["gen"] = _time(gen_fn, device, a.iters, a.warmup)
    times["render_mask"] = _time(render_mask_fn, device, a.iters, a.warmup)
    med = {k: statistics.median(v) for k, v in times.items()}
    med["g"] = 0.5 * (med["g_L"] + med["g_R"])
    bound = 1.1 * (med["a"] + med["gen"])
    share = med["render_mask"] / med["g"]
    checks = {
        "t(g) <= 1.1 * (t(a) + t(gen))": med["g"] <= bound,
        "render+mask <= 2 % of t(g)": share <= 0.02,
    }

    dev_name = torch.cuda.get_device_name(device) if device.type == "cuda" else (platform.processor() or platform.machine())
    env = {
        "device": dev_name,
        "torch": torch.__version__,
        "cuda": torch.version.cuda,
        "render": "extension" if pseudostereo.HAS_EXTENSION else "reference (pure PyTorch)",
        "threads": torch.get_num_threads(),
        "python": platform.python_version(),
    }
    print(f"# bench_train_step: model {a.model}, batch {b}, crop {h}x{w}, wide {h}x{w + m}, "
          f"amp {'bf16' if amp_dtype else 'off'}, {a.iters} iters (median), warmup {a.warmup}")
    print("# " + ", ".join(f"{k} {v}" for k, v in env.items()))
    print(f"{'what':<42}{'median ms':>12}{'min ms':>10}")
    labels = {
        "a": "step, preset a (standard)",
        "g_L": "step, preset g, L branch",
        "g_R": "step, preset g, R branch",
        "g": "step, preset g (mean of L and R)",
        "gen": "no-grad generation forward (wide crops)",
        "render_mask": "render pseudo view + occlusion mask",
    }
    for k in ("a", "g_L", "g_R", "g", "gen", "render_mask"):
        mn = min(times[k]) if k in times else min(min(times["g_L"]), min(times["g_R"]))
        print(f"{labels[k]:<42}{1e3 * med[k]:12.2f}{1e3 * mn:10.2f}")
    print(f"{'1.1 * (t(a) + t(gen))':<42}{1e3 * bound:12.2f}")
    print(f"{'render+mask share of t(g)':<42}{100 * share:11.2f}%")
    for name, ok in checks.items():
        print(f"check {name}: {'PASS' if ok else 'FAIL'}")
    res = {"args": vars(a), "env": env, "median_s": med, "samples_s": times, "bound_s": bound,
           "render_mask_share": share, "checks": checks}
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(res, indent=2))
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
