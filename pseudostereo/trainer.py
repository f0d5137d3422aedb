"""The training loop: a thin, top-to-bottom loop over the framework's loss.

``train(cfg, out_dir)`` runs one job and returns a :class:`TrainResult`. It works the same on one CPU, one
GPU and under ``torchrun --nproc_per_node N -m pseudostereo train ...`` (DistributedDataParallel: each rank
takes ``batch_size / N`` samples of every step, rank 0 logs and writes checkpoints).

Exact resume: every random draw of a step is a pure function of (seed, step, rank, slot): the data sampler
(:class:`StepSampler`) and the per-sample augmentation seed, and the framework's branch coin. The global RNG
states are saved as well (for models with dropout). A deterministic CPU run of 2N steps therefore equals a run
of N steps, a kill, and a resume for N more (tests/test_trainer.py).
"""
from __future__ import annotations

import importlib.util
import json
import math
import os
import random
import signal
import sys
import threading
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, Dataset, Sampler

from .checkpoint import load_checkpoint, rng_state, save_checkpoint, set_rng_state
from .config import Config, from_dict, resolve, save_yaml, to_dict
from .evaluate import versions
from .framework import PseudoStereoFramework

__all__ = ["train", "TrainResult", "TrainingError", "StepSampler", "evaluate", "build_train_dataset", "lr_factor",
           "resolve_device"]


class TrainingError(RuntimeError):
    """Training cannot go on (e.g. repeated non-finite losses); the message says why."""


@dataclass
class TrainResult:
    out_dir: Path
    steps: int
    checkpoint: Path | None
    losses: list = field(default_factory=list)  # (step, loss) every step on rank 0
    skipped: list = field(default_factory=list)  # steps skipped by the non-finite guard
    eval_before: dict | None = None
    eval_after: dict | None = None
    seconds: float = 0.0
    interrupted: str | None = None  # "SIGINT" / "SIGTERM": stopped early by that signal, checkpoint at `steps`


# ----------------------------------------------------------------------------------------------------------
# Data: a deterministic, resumable, rank-aware stream of training samples


class StepSampler(Sampler):
    """Yields ``(dataset_index, sample_seed)`` for this rank's slots of steps ``start .. steps-1``.

    Global slot ``s = step * batch_total + rank * batch_per_rank + j`` takes the ``s % n``-th entry of a
    permutation of the dataset drawn for epoch ``s // n`` (so every rank sees disjoint samples within an
    epoch: distributed sampling), and its augmentation seed is a hash of (seed, s).
    """

    def __init__(self, n: int, batch_per_rank: int, seed: int, rank: int = 0, world: int = 1, start: int = 0,
                 steps: int = 0) -> None:
        if n <= 0:
            raise ValueError("the training dataset is empty")
        self.n, self.bpr, self.seed, self.rank, self.world = n, batch_per_rank, seed, rank, world
        self.start, self.steps = start, steps
        self._perm: tuple[int, np.ndarray] | None = None

    def _perm_of(self, epoch: int) -> np.ndarray:
        if self._perm is None or self._perm[0] != epoch:
            self._perm = (epoch, np.random.default_rng([self.seed, epoch]).permutation(self.n))
        return self._perm[1]

    def __len__(self) -> int:
        return max(self.steps - self.start, 0) * self.bpr

    def __iter__(self):
        total = self.bpr * self.world
        for step in range(self.start, self.steps):
            for j in range(self.bpr):
                s = step * total + self.rank * self.bpr + j
                idx = int(self._perm_of(s // self.n)[s % self.n])
                yield idx, int(np.random.default_rng([self.seed, 1, s]).integers(0, 2**62))


def _worker_init(worker_id: int) -> None:
    from .data.pipeline import worker_init_fn

    worker_init_fn(worker_id)
    # Ctrl-C in a terminal and a scheduler's SIGTERM reach the whole process group: the workers leave the stop
    # to the main process (StopSignals), which finishes its step, saves and then shuts them down.
    for sig in StopSignals.SIGNALS:
        signal.signal(sig, signal.SIG_IGN)


class StopSignals:
    """While active (main thread only), SIGINT and SIGTERM ask the training loop to stop after the current step
    with a checkpoint, instead of killing the process mid-step; a second SIGINT aborts at once
    (KeyboardInterrupt). A signal the process ignores (e.g. SIGINT of a background job) stays ignored."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.received: str | None = None
        self._previous: dict = {}

    def _handler(self, signum, frame) -> None:
        name = signal.Signals(signum).name
        if self.received is not None:
            if signum == signal.SIGINT:
                raise KeyboardInterrupt
            return  # e.g. torchrun forwarding the SIGTERM its process group already got
        self.received = name
        print(f"\n{name}: stopping after this step with a checkpoint (Ctrl-C again aborts at once)",
              file=sys.stderr, flush=True)

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                if signal.getsignal(sig) is not signal.SIG_IGN:
                    self._previous[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc) -> None:
        for sig, old in self._previous.items():
            signal.signal(sig, old)
        self._previous.clear()


class SeededSamples(Dataset):
    """Applies ``pipeline(sample)`` to ``dataset[index]`` under the RNG seed the sampler gives, so a sample's
    augmentation is a function of its slot only (independent of workers, ranks and resumption). The global
    RNG states of the calling process are restored afterwards."""

    def __init__(self, dataset, pipeline) -> None:
        self.dataset, self.pipeline = dataset, pipeline

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, item):
        idx, seed = item
        py, npst = random.getstate(), np.random.get_state()
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            np.random.seed(seed % 2**32)
            random.seed(seed)
            out = self.pipeline(self.dataset[idx])
        random.setstate(py)
        np.random.set_state(npst)
        return out


def build_train_dataset(cfg: Config):
    """(dataset, pipeline) of the training data described by ``cfg.data``."""
    from .data import build_dataset
    from .data.pipeline import TrainPipeline

    d = cfg.data
    dataset = build_dataset(d.name, root=d.root, split=d.split, **d.kwargs)
    pipeline = TrainPipeline(crop=tuple(d.crop), margin=d.margin, flip_p=d.flip_p, color=d.color_aug)
    return dataset, pipeline


# ----------------------------------------------------------------------------------------------------------
# Small helpers


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    if name == "auto":
        return torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    dev = torch.device(name)
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"train.device is {name!r} but no CUDA device is available")
        if dev.index is None:
            dev = torch.device(f"cuda:{local_rank}")
    return dev


def lr_factor(step: int, cfg, total_steps: int) -> float:
    """Learning-rate multiplier at ``step`` for :class:`OptimConfig` ``cfg`` (LambdaLR convention).

    cosine: half a cosine from lr to min_lr over the run; cyclic: the authors' CosineAnnealingLR(T_max =
    cycle_steps) stepped per iteration, which keeps going up and down with period 2 * cycle_steps.
    """
    lo = cfg.min_lr / cfg.lr
    if cfg.schedule == "constant":
        return 1.0
    if cfg.schedule == "cosine":
        t = min(step / max(total_steps, 1), 1.0)
    else:
        t = step / max(cfg.cycle_steps, 1)
    return lo + (1 - lo) * 0.5 * (1 + math.cos(math.pi * t))


def _amp_dtype(amp: str, device: torch.device):
    if amp == "auto":
        return torch.bfloat16 if device.type == "cuda" else None
    return {"bf16": torch.bfloat16, "fp16": torch.float16, "off": None}[amp]


def _to_device(batch: dict, device: torch.device) -> dict:
    return {k: (v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}


_BATCH_KEYS = ("left", "right", "left_wide", "right_wide", "color")


def _collate(items: list[dict]) -> dict:
    """Stack the keys the loss uses; GT crops and ``meta`` stay behind (the loss never sees GT)."""
    return {k: torch.stack([it[k] for it in items]) for k in _BATCH_KEYS if k in items[0]}


class _Progress:
    """One-line progress: step/total, loss, it/s, ETA. Redraws in place on a terminal, prints lines otherwise."""

    def __init__(self, total: int, start: int, enabled: bool, every: int) -> None:
        self.total, self.start, self.enabled, self.every = total, start, enabled, max(every, 1)
        self.t0 = time.perf_counter()
        self.tty = sys.stderr.isatty()

    def update(self, step: int, loss: float, extra: str = "") -> None:
        if not self.enabled:
            return
        done = step + 1 - self.start
        if not (self.tty or done % self.every == 0 or step + 1 == self.total):
            return
        el = time.perf_counter() - self.t0
        ips = done / el if el > 0 else 0.0
        eta = (self.total - step - 1) / ips if ips > 0 else float("inf")
        n = 24
        fill = int(n * (step + 1) / max(self.total, 1))
        line = (f"[{'#' * fill}{'.' * (n - fill)}] {step + 1}/{self.total} loss {loss:.4f} "
                f"{ips:.2f} it/s ETA {eta:5.0f}s {extra}")
        if self.tty:
            sys.stderr.write("\r" + line + ("\n" if step + 1 == self.total else ""))
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()


class _Logger:
    """Plain-text log (always) plus TensorBoard scalars and images when tensorboard is installed."""

    def __init__(self, out_dir: Path, enabled: bool) -> None:
        self.enabled = enabled
        self.tb = None
        self.text = None
        if not enabled:
            return
        self.text = open(out_dir / "log.txt", "a")
        if importlib.util.find_spec("tensorboard") is not None:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(out_dir / "tb"))

    def line(self, msg: str) -> None:
        if self.text:
            self.text.write(msg + "\n")
            self.text.flush()

    def scalars(self, step: int, values: dict) -> None:
        if not self.enabled:
            return
        self.line(json.dumps({"step": step, **{k: round(v, 6) for k, v in values.items()}}))
        if self.tb:
            for k, v in values.items():
                self.tb.add_scalar(f"train/{k}", v, step)

    def images(self, step: int, visuals: dict) -> None:
        if not (self.enabled and self.tb):
            return
        d = visuals["disparity"].float()
        self.tb.add_image("train/reference", visuals["reference"].float().clamp(0, 1), step)
        self.tb.add_image("train/second_input", visuals["second_input"].float().clamp(0, 1), step)
        self.tb.add_image("train/keep_mask", visuals["keep"].float(), step)
        self.tb.add_image("train/disparity", (d / d.max().clamp_min(1e-6)).clamp(0, 1), step)

    def close(self) -> None:
        if self.text:
            self.text.close()
        if self.tb:
            self.tb.close()


# ----------------------------------------------------------------------------------------------------------
# Evaluation (reported only: it never selects a checkpoint)


@torch.no_grad()
def evaluate(model: torch.nn.Module, cfg: Config, device: torch.device) -> dict | None:
    """Evaluate ``model`` (eval mode) on ``cfg.eval``'s dataset with the metrics protocol of that dataset.

    Returns the protocol's result dict (``groups`` -> All/Noc/Occ/Flanks rows), or None without a dataset.
    """
    e = cfg.eval
    if not e.dataset:
        return None
    from .data import build_dataset
    from .metrics import build_protocol

    ds = build_dataset(e.dataset, root=e.root, split=e.split, **e.kwargs)
    proto = build_protocol(e.dataset)
    was = model.training
    model.eval()
    n = len(ds) if not e.max_images else min(e.max_images, len(ds))
    for i in range(n):
        s = ds[i]
        if "disp" not in s:
            raise ValueError(f"evaluation dataset {e.dataset!r} has no ground truth ('disp') at index {i}")
        pred = model(s["left"][None].to(device), s["right"][None].to(device)).float()[0].cpu()
        proto.add(pred, s)
    model.train(was)
    res = proto.result()
    res.pop("per_image", None)
    return res


def summarize_eval(res: dict | None) -> dict:
    """Flat {EPE, D1, EPE-occ, flank-ratio} of an evaluation result (NaN where absent).

    Protocols name their metrics the way their benchmark does: KITTI 2015 reports ``D1-all``, KITTI 2012
    ``Avg-All`` for the EPE and no D1 at all (its outlier rate is absolute, ``Out-All@3px``), so those are
    read under their own names and a metric the protocol does not define stays NaN.
    """
    if not res:
        return {}
    g = res["groups"]
    nan = float("nan")
    everything = g.get("All", {})
    return {
        "EPE": everything.get("EPE", everything.get("Avg-All", nan)),
        "D1": everything.get("D1", everything.get("D1-all", nan)),
        "EPE-occ": g.get("Occ", {}).get("EPE", nan),
        "flank-ratio": g.get("Flanks", {}).get("EPE-ratio", nan),
    }


# ----------------------------------------------------------------------------------------------------------
# Distributed


def _init_distributed() -> tuple[int, int, int]:
    """(rank, world, local_rank); initialises the process group under torchrun (WORLD_SIZE > 1)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1, 0
    if not dist.is_initialized():
        backend = "nccl" if torch.cuda.is_available() and os.environ.get("PSEUDOSTEREO_DIST_BACKEND") != "gloo" else "gloo"
        dist.init_process_group(backend)
    return dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0"))


def _any_rank(flags: list[bool], device: torch.device, world: int) -> list[bool]:
    """Each flag, true if it is true on any rank (one all-reduce for all of them)."""
    if world <= 1:
        return list(flags)
    t = torch.tensor([1.0 if f else 0.0 for f in flags], device=device)
    dist.all_reduce(t)
    return [v > 0.0 for v in t.tolist()]


# ----------------------------------------------------------------------------------------------------------
# The loop


def train(cfg: Config | None, out_dir: str | Path, resume: str | Path | None = None, progress: bool = True,
          stop_after: int | None = None, data=None) -> TrainResult:
    """Run (or resume) a training job.

    Args:
        cfg: configuration (resolved here). With ``resume``, None means the checkpoint's own config (the job
            that was started, continued exactly); a config given with ``resume`` is used as is (the CLI
            passes the checkpoint's config with ``--steps``/``--device`` changed).
        out_dir: run folder: ``config.yaml``, ``log.txt``, ``tb/``, ``checkpoint.pt`` (latest),
            ``checkpoint_<step>.pt`` (periodic), ``eval.json``.
        resume: checkpoint to continue from exactly.
        progress: draw the progress bar on stderr (rank 0).
        stop_after: stop (with a checkpoint) once this global step is reached (tests: simulate a kill).
        data: optional ``(dataset, pipeline)`` instead of :func:`build_train_dataset` (tests).

    SIGINT / SIGTERM during the loop stop it after the current step with a checkpoint (:class:`StopSignals`);
    the result then says which signal (``interrupted``) and the step reached.
    """
    t_start = time.perf_counter()
    rank, world, local_rank = _init_distributed()
    out_dir = Path(out_dir)
    ckpt = None
    if resume is not None:
        ckpt = load_checkpoint(resume)
        if cfg is None:
            cfg = from_dict(Config, ckpt["config"])
    cfg = resolve(cfg)
    tc = cfg.train
    if tc.batch_size % world:
        raise ValueError(f"train.batch_size {tc.batch_size} is not divisible by the {world} processes")
    bpr = tc.batch_size // world
    device = resolve_device(tc.device, local_rank)
    if device.type == "cuda":
        torch.cuda.set_device(device)
    if tc.threads and device.type == "cpu":
        torch.set_num_threads(tc.threads)
    if tc.deterministic:
        torch.use_deterministic_algorithms(True)
    torch.manual_seed(tc.seed + rank)  # per-rank seeds; model init below is broadcast by DDP from rank 0
    np.random.seed((tc.seed + rank) % 2**32)
    random.seed(tc.seed + rank)
    is_main = rank == 0
    if is_main:
        out_dir.mkdir(parents=True, exist_ok=True)
        save_yaml(cfg, out_dir / "config.yaml")

    # Model, framework, optimiser, schedule.
    from .models import create_model, to_channels_last

    torch.manual_seed(tc.seed)  # same initial weights on every rank
    model = create_model(cfg.model.name, **cfg.model.kwargs).to(device)
    if tc.channels_last:
        to_channels_last(model)
    if world > 1 and tc.sync_bn:
        model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
    amp_dtype = _amp_dtype(tc.amp, device)
    framework = PseudoStereoFramework(model, cfg.framework, cfg.loss, seed=tc.seed, rank=rank, amp_dtype=amp_dtype)
    net = framework
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(framework, device_ids=[device.index] if device.type == "cuda" else None)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.optim.lr, betas=tuple(cfg.optim.betas),
                           weight_decay=cfg.optim.weight_decay)
    # the cosine's length is the run's length
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: lr_factor(s, cfg.optim, tc.steps))
    scaler = torch.amp.GradScaler(device.type) if amp_dtype == torch.float16 else None

    start, bad_streak = 0, 0
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["scheduler"])
        if scaler is not None and ckpt.get("scaler"):
            scaler.load_state_dict(ckpt["scaler"])
        start = int(ckpt["step"])
        bad_streak = int(ckpt.get("extra", {}).get("bad_streak", 0))
        rngs = ckpt.get("rng", {}).get(f"rank{rank}")
        if rngs is not None:
            set_rng_state(rngs)

    dataset, pipeline = data if data is not None else build_train_dataset(cfg)
    sampler = StepSampler(len(dataset), bpr, tc.seed, rank, world, start, tc.steps)
    loader = DataLoader(SeededSamples(dataset, pipeline), batch_size=bpr, sampler=sampler,
                        num_workers=cfg.data.workers, collate_fn=_collate, pin_memory=device.type == "cuda",
                        worker_init_fn=_worker_init if cfg.data.workers else None,
                        # spawn, not fork: a forked worker can deadlock on thread pools (OpenCV's, OpenMP's)
                        # that the parent already used, e.g. while generating the evaluation scenes
                        multiprocessing_context="spawn" if cfg.data.workers else None,
                        persistent_workers=False, prefetch_factor=4 if cfg.data.workers else None)

    log = _Logger(out_dir, is_main)
    bar = _Progress(tc.steps, start, progress and is_main, tc.log_every)
    result = TrainResult(out_dir=out_dir, steps=start, checkpoint=None)
    if is_main:
        log.line(f"# start step {start} of {tc.steps}, world {world}, device {device}, preset {cfg.framework.preset}, "
                 f"model {cfg.model.name}")
    if cfg.eval.before_after and start == 0 and is_main:
        result.eval_before = evaluate(model, cfg, device)

    def checkpoint(step_done: int) -> Path | None:
        if not is_main:
            return None
        state = {
            "config": to_dict(cfg),
            "model": model.state_dict(),
            "optimizer": opt.state_dict(),
            "scheduler": sched.state_dict(),
            "scaler": scaler.state_dict() if scaler is not None else None,
            "step": step_done,
            "rng": {"rank0": rng_state()},
            "extra": {"bad_streak": bad_streak, "world": world},
        }
        p = save_checkpoint(out_dir / "checkpoint.pt", state)
        if tc.ckpt_every and step_done % tc.ckpt_every == 0 and step_done != tc.steps:
            save_checkpoint(out_dir / f"checkpoint_{step_done:07d}.pt", state)
        return p

    model.train()
    params = [p for p in model.parameters() if p.requires_grad]
    done = start
    with StopSignals() as stop:
        for step, batch in zip(range(start, tc.steps), loader):
            batch = _to_device(batch, device)
            out = net(batch, step)
            loss = out.loss

            opt.zero_grad(set_to_none=True)
            (scaler.scale(loss) if scaler is not None else loss).backward()  # DDP all-reduces gradients here
            if scaler is not None:
                scaler.unscale_(opt)
            max_norm = cfg.optim.grad_clip if cfg.optim.grad_clip else float("inf")
            grad_norm = torch.nn.utils.clip_grad_norm_(params, max_norm)
            finite = bool(torch.isfinite(loss).item()) and bool(torch.isfinite(grad_norm).item())
            # every rank takes the same decisions: skip the update if any rank is non-finite, stop after this step
            # if any rank got a stop signal
            bad, stop_now = _any_rank([not finite, stop.received is not None], device, world)
            if not bad:
                if scaler is not None:
                    scaler.step(opt)
                    scaler.update()
                else:
                    opt.step()
                bad_streak = 0
            else:  # NaN/inf guard: skip the update, keep going unless it keeps happening
                opt.zero_grad(set_to_none=True)
                if scaler is not None:
                    scaler.update()
                bad_streak += 1
                result.skipped.append(step)
                if is_main:
                    log.line(f"# step {step}: non-finite loss or gradient (loss {loss.item()}, grad norm {grad_norm.item()}); "
                             f"update skipped ({bad_streak} in a row)")
                if bad_streak >= tc.max_bad_steps:
                    if is_main:
                        checkpoint(step + 1)
                    raise TrainingError(
                        f"stopped at step {step}: {bad_streak} consecutive non-finite steps (train.max_bad_steps = "
                        f"{tc.max_bad_steps}); lower optim.lr, set optim.grad_clip, or try train.amp=off"
                    )
            sched.step()

            loss_v = float(out.stats["loss"])  # one host sync per step (needed for the progress bar anyway)
            if is_main:
                result.losses.append((step, loss_v))
                bar.update(step, loss_v, f"lr {sched.get_last_lr()[0]:.2e}")
                if (step + 1) % tc.log_every == 0 or step + 1 == tc.steps:
                    vals = {k: float(v) for k, v in out.stats.items()}
                    vals["lr"] = sched.get_last_lr()[0]
                    vals["grad_norm"] = float(grad_norm)
                    log.scalars(step + 1, vals)
                if tc.image_every and (step + 1) % tc.image_every == 0:
                    log.images(step + 1, out.visuals)
            if cfg.eval.every and (step + 1) % cfg.eval.every == 0 and is_main:
                res = evaluate(model, cfg, device)
                log.line(json.dumps({"step": step + 1, "eval": summarize_eval(res)}))
                if log.tb:
                    for k, v in summarize_eval(res).items():
                        log.tb.add_scalar(f"eval/{k}", v, step + 1)
            done = step + 1
            if tc.ckpt_every and done % tc.ckpt_every == 0:
                result.checkpoint = checkpoint(done)
            result.steps = done
            if stop_now or (stop_after is not None and done >= stop_after):
                break

    if done < tc.steps and (stop.received is not None or stop_after is not None):
        # stopped early (a signal, or stop_after in the tests): a checkpoint to resume from exactly
        result.checkpoint = checkpoint(done)
        result.interrupted = stop.received
        if is_main and stop.received is not None:
            log.line(f"# {stop.received} at step {done} of {tc.steps}: stopped with a checkpoint")
    else:
        if result.steps == tc.steps and is_main:
            result.checkpoint = checkpoint(tc.steps)
        if world > 1:
            dist.barrier()
        if cfg.eval.dataset and is_main and (cfg.eval.before_after or cfg.eval.every):
            result.eval_after = evaluate(model, cfg, device)
            with open(out_dir / "eval.json", "w") as f:
                json.dump({"before": result.eval_before, "after": result.eval_after, "versions": versions()}, f,
                          indent=2, default=float)
    log.close()
    result.seconds = time.perf_counter() - t_start
    return result
