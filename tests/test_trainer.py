"""The trainer: config handling, schedules, checkpoints (atomic, exact resume), NaN guard, DDP on gloo."""
from __future__ import annotations

import os
import signal
import socket
import warnings
from pathlib import Path

import pytest
import torch
import torch.nn as nn
import yaml

from pseudostereo import checkpoint as ckmod
from pseudostereo.config import (Config, ConfigError, apply_overrides, embedded_default, from_dict, load_config,
                                 resolve, to_dict)
from pseudostereo.trainer import StepSampler, TrainingError, lr_factor, train

warnings.filterwarnings("ignore", message=".*pure-PyTorch reference render.*")

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def crop_pipeline(sample, h=32, w=64, m=16):
    """Hand-built training batch per docs/conventions.md (random crop + wide crop, no flip, no colour)."""
    H, W = sample["left"].shape[1:]
    y = int(torch.randint(0, H - h + 1, (1,)))
    x = int(torch.randint(0, W - w - m + 1, (1,)))
    lw = sample["left"][:, y : y + h, x : x + w + m].contiguous()
    rw = sample["right"][:, y : y + h, x : x + w + m].contiguous()
    return {"left": lw[..., :w].contiguous(), "right": rw[..., :w].contiguous(), "left_wide": lw, "right_wide": rw}


def tiny_cfg(steps=4, **over) -> Config:
    cfg = embedded_default()
    cfg.model.kwargs = {"max_disp": 16}
    cfg.data.crop, cfg.data.margin, cfg.data.workers = [32, 64], 16, 0
    cfg.framework.real_pairs_steps = 1
    cfg.train.steps, cfg.train.batch_size, cfg.train.ckpt_every, cfg.train.image_every = steps, 2, 0, 0
    cfg.train.device = "cpu"
    cfg.train.threads = 0  # leave the test session's thread count alone
    cfg.eval.dataset = None
    cfg.eval.before_after = False
    return apply_overrides(cfg, [f"{k}={v}" for k, v in over.items()])


@pytest.fixture
def one_thread():
    """Train with one thread (tiny tensors: a second OpenMP thread only waits on a busy machine), then
    restore the session's thread count."""
    n = torch.get_num_threads()
    yield 1
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def small_data():
    from pseudostereo.data import build_dataset

    return build_dataset("synthetic", n=16, seed=5, size=(48, 96)), crop_pipeline


# ------------------------------------------------------------------------------------------ config


def test_config_yaml_overrides_and_unknown_keys(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump({"train": {"steps": 7}, "model": {"name": "tiny", "kwargs": {"max_disp": 32}}}))
    cfg = load_config(p, ["optim.lr=2e-4", "framework.preset=d", "loss.output_weights=[0.5, 1]", "eval.dataset=null"])
    assert cfg.train.steps == 7 and cfg.model.kwargs == {"max_disp": 32}
    assert cfg.optim.lr == 2e-4 and cfg.framework.preset == "d" and cfg.loss.output_weights == [0.5, 1]
    assert cfg.eval.dataset is None
    assert cfg.train.batch_size == 8  # untouched default
    with pytest.raises(ConfigError, match="train.stpes"):
        apply_overrides(Config(), ["train.stpes=3"])
    p.write_text("train:\n  bogus: 1\n")
    with pytest.raises(ConfigError, match="train.bogus"):
        load_config(p)
    with pytest.raises(ConfigError, match="optim.lr"):
        apply_overrides(Config(), ["optim.lr=fast"])
    with pytest.raises(ConfigError, match="framework.preset"):
        apply_overrides(Config(), ["framework.preset=z"])
    with pytest.raises(ConfigError, match="occlusion_test"):
        apply_overrides(Config(), ["framework.occlusion_test=loose"])
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "missing.yaml")
    assert apply_overrides(Config(), ["model.kwargs.max_disp=96"]).model.kwargs == {"max_disp": 96}


def test_config_round_trip_and_shipped_configs():
    cfg = resolve(embedded_default())
    assert from_dict(Config, to_dict(cfg)) == cfg
    files = sorted(CONFIGS.glob("*.yaml"))
    names = {f.stem for f in files}
    assert {"kitti2015", "kitti2012", "sceneflow", "spring", "synthetic_demo"} <= names
    for f in files:
        c = resolve(load_config(f))  # every shipped config parses with no unknown key
        if f.stem in ("kitti2015", "kitti2012", "sceneflow", "spring"):
            assert (c.model.name, c.train.batch_size, c.data.crop, c.framework.preset) == ("psmnet", 8, [256, 512], "g")
            assert (c.optim.lr, c.loss.smooth_ramp_steps) == (1e-4, 10_000)
    # the shipped demo config is the embedded default
    assert to_dict(resolve(load_config(CONFIGS / "synthetic_demo.yaml", base=embedded_default()))) == to_dict(cfg)
    assert to_dict(resolve(load_config(CONFIGS / "synthetic_demo.yaml"))) == to_dict(cfg)


def test_lr_schedules():
    o = Config().optim
    assert lr_factor(0, o, 1000) == pytest.approx(1.0)
    assert lr_factor(1000, o, 1000) == pytest.approx(0.5)  # min_lr / lr
    assert lr_factor(500, o, 1000) == pytest.approx(0.75)
    o.schedule = "cyclic"
    assert lr_factor(2000, o, 10**6) == pytest.approx(0.5)
    assert lr_factor(4000, o, 10**6) == pytest.approx(1.0)  # it cycles back up, as the authors' scheduler
    o.schedule = "constant"
    assert lr_factor(123, o, 1000) == 1.0


def test_step_sampler_is_deterministic_resumable_and_rank_disjoint():
    full = list(StepSampler(10, 2, seed=3, start=0, steps=6))
    tail = list(StepSampler(10, 2, seed=3, start=3, steps=6))
    assert tail == full[6:]
    r0 = [i for i, _ in StepSampler(8, 2, seed=1, rank=0, world=2, steps=2)]
    r1 = [i for i, _ in StepSampler(8, 2, seed=1, rank=1, world=2, steps=2)]
    assert sorted(r0 + r1) == list(range(8))  # one epoch split between the ranks


# ------------------------------------------------------------------------------------- checkpoints


def test_checkpoint_atomic_write_keeps_previous_on_crash(tmp_path, monkeypatch):
    path = tmp_path / "checkpoint.pt"
    ckmod.save_checkpoint(path, {"config": {}, "model": {"w": torch.ones(3)}, "step": 1})
    real_save = torch.save

    def crash(obj, f, *a, **k):
        f.write(b"partial garbage")
        raise KeyboardInterrupt("killed mid-write")

    monkeypatch.setattr(torch, "save", crash)
    with pytest.raises(KeyboardInterrupt):
        ckmod.save_checkpoint(path, {"config": {}, "model": {"w": torch.zeros(3)}, "step": 2})
    monkeypatch.setattr(torch, "save", real_save)
    ck = ckmod.load_checkpoint(path)
    assert ck["step"] == 1 and torch.equal(ck["model"]["w"], torch.ones(3))


def test_load_model_errors_name_the_path(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ckmod.CheckpointError, match="bad.pt"):
        ckmod.load_model(bad)
    with pytest.raises(ckmod.CheckpointError, match="not found"):
        ckmod.load_model(tmp_path / "none.pt")
    other = tmp_path / "other.pt"
    torch.save({"w": 1}, other)
    with pytest.raises(ckmod.CheckpointError, match="not a pseudostereo checkpoint"):
        ckmod.load_model(other)
    from pseudostereo.models import create_model

    cfg = tiny_cfg()
    wrong = tmp_path / "wrong.pt"  # claims to be tiny(max_disp=16) but holds another network's weights
    ckmod.save_checkpoint(wrong, {"config": to_dict(cfg), "model": create_model("tiny", refine_ch=0).state_dict(), "step": 0})
    with pytest.raises(ckmod.CheckpointError, match="does not match model 'tiny'"):
        ckmod.load_model(wrong)


# ---------------------------------------------------------------------------------------- training


def test_resume_is_exact(tmp_path, small_data, one_thread):
    """2N steps in one go == N steps, a kill, and a resume for N more (deterministic CPU run)."""
    n = 2
    cfg = tiny_cfg(steps=2 * n, **{"train.deterministic": "true", "framework.branch_per": "sample",
                                   "train.threads": one_thread})
    full = train(cfg, tmp_path / "full", progress=False, data=small_data)
    part = train(cfg, tmp_path / "part", progress=False, data=small_data, stop_after=n)
    assert part.steps == n
    ck = ckmod.load_checkpoint(tmp_path / "part" / "checkpoint.pt")
    assert ck["step"] == n and {"optimizer", "scheduler", "scaler", "rng", "config"} <= set(ck)
    rest = train(cfg, tmp_path / "part", resume=tmp_path / "part" / "checkpoint.pt", progress=False, data=small_data)
    assert rest.steps == 2 * n
    a = torch.load(tmp_path / "full" / "checkpoint.pt", weights_only=False)
    b = torch.load(tmp_path / "part" / "checkpoint.pt", weights_only=False)
    assert a["step"] == b["step"] == 2 * n
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    assert [l for _, l in full.losses[n:]] == [l for _, l in rest.losses]
    assert (tmp_path / "full" / "config.yaml").is_file() and (tmp_path / "full" / "log.txt").is_file()
    torch.use_deterministic_algorithms(False)


def test_channels_last_trains_the_same_and_resumes(tmp_path, small_data, one_thread):
    """train.channels_last: the model's convolution weights in channels_last; the run's losses are the NCHW run's
    (within float32 rounding: other convolution kernels), its checkpoint holds the same keys and a resume with
    the option goes on from it."""
    over = {"train.deterministic": "true", "framework.branch_per": "sample", "train.threads": one_thread}
    nchw = train(tiny_cfg(steps=3, **over), tmp_path / "nchw", progress=False, data=small_data)
    cfg = tiny_cfg(steps=3, **over, **{"train.channels_last": "true"})
    cl = train(cfg, tmp_path / "cl", progress=False, data=small_data, stop_after=2)
    rest = train(cfg, tmp_path / "cl", resume=tmp_path / "cl" / "checkpoint.pt", progress=False, data=small_data)
    assert rest.steps == 3
    losses = [v for _, v in cl.losses] + [v for _, v in rest.losses]
    torch.testing.assert_close(torch.tensor(losses), torch.tensor([v for _, v in nchw.losses]), rtol=2e-3, atol=1e-6)
    a = torch.load(tmp_path / "nchw" / "checkpoint.pt", weights_only=False)["model"]
    b = torch.load(tmp_path / "cl" / "checkpoint.pt", weights_only=False)["model"]
    assert a.keys() == b.keys()
    convs = [k for k, v in b.items() if v.dim() == 4 and v.shape[-1] > 1]
    assert convs and all(b[k].is_contiguous(memory_format=torch.channels_last) for k in convs)
    for k in a:
        # (Adam moves a weight by up to about lr a step whatever the gradient's size, so where a gradient is near
        # zero the two runs may move it apart by up to 2 lr a step)
        assert (b[k] - a[k]).abs().max() <= 2 * 3 * cfg.optim.lr, k
    torch.use_deterministic_algorithms(False)


class SignalAt(torch.utils.data.Dataset):
    """``dataset``, which sends this process ``signals`` when sample number ``at`` (0-based, counted over all
    fetches) is fetched: a Ctrl-C or a scheduler's SIGTERM arriving in the middle of a step."""

    def __init__(self, dataset, at: int, *signals) -> None:
        self.dataset, self.at, self.signals, self.calls = dataset, at, signals, 0

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i):
        if self.calls == self.at:
            for sig in self.signals:
                os.kill(os.getpid(), sig)
        self.calls += 1
        return self.dataset[i]


@pytest.fixture
def python_sigint():
    """Python's own SIGINT handler for the test (a background CI job may have inherited SIGINT ignored,
    which StopSignals leaves alone), and the handlers as they were afterwards."""
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    for s, h in before.items():
        signal.signal(s, h)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_stop_signal_saves_and_resumes_exactly(tmp_path, small_data, one_thread, python_sigint, sig):
    """A signal in step 2 (batch 2): the step finishes, a checkpoint at step 3 is written and the handlers are put
    back; resuming from it gives the weights of an uninterrupted run."""
    cfg = tiny_cfg(steps=5, **{"train.deterministic": "true", "framework.branch_per": "sample",
                               "train.threads": one_thread})
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    dataset, pipeline = small_data
    bpr = cfg.train.batch_size
    part = train(cfg, tmp_path / "part", progress=False, data=(SignalAt(dataset, 2 * bpr + 1, sig), pipeline))
    assert part.interrupted == signal.Signals(sig).name and part.steps == 3
    assert {s: signal.getsignal(s) for s in handlers} == handlers
    assert ckmod.load_checkpoint(part.checkpoint)["step"] == 3
    assert f"# {signal.Signals(sig).name} at step 3 of 5" in (tmp_path / "part" / "log.txt").read_text()
    rest = train(cfg, tmp_path / "part", resume=part.checkpoint, progress=False, data=small_data)
    full = train(cfg, tmp_path / "full", progress=False, data=small_data)
    assert rest.steps == full.steps == 5 and rest.interrupted is None
    a = torch.load(tmp_path / "full" / "checkpoint.pt", weights_only=False)["model"]
    b = torch.load(tmp_path / "part" / "checkpoint.pt", weights_only=False)["model"]
    for k in a:
        assert torch.equal(a[k], b[k]), k
    torch.use_deterministic_algorithms(False)


def test_second_sigint_aborts_at_once(tmp_path, small_data, python_sigint):
    dataset, pipeline = small_data
    with pytest.raises(KeyboardInterrupt):
        train(tiny_cfg(steps=5), tmp_path / "r", progress=False,
              data=(SignalAt(dataset, 1, signal.SIGINT, signal.SIGINT), pipeline))
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


class NaNModel(nn.Module):
    max_disp, size_multiple = 16, 1

    def __init__(self):
        super().__init__()
        self.w = nn.Parameter(torch.ones(()))

    def forward(self, left, right):
        d = self.w * torch.full_like(left[:, :1], float("nan"))
        return [d] if self.training else d


@pytest.mark.filterwarnings(r"ignore:Detected call of `lr_scheduler.step\(\)`")
def test_nan_guard_skips_then_stops(tmp_path, small_data, monkeypatch):
    import pseudostereo.models as models

    monkeypatch.setattr(models, "create_model", lambda name, **kw: NaNModel())
    cfg = tiny_cfg(steps=10, **{"train.max_bad_steps": 3})
    with pytest.raises(TrainingError, match="3 consecutive non-finite"):
        train(cfg, tmp_path / "nan", progress=False, data=small_data)
    log = (tmp_path / "nan" / "log.txt").read_text()
    assert "update skipped (1 in a row)" in log and "update skipped (3 in a row)" in log


@pytest.mark.slow
def test_short_training_run_learns(tmp_path, one_thread):
    """Loss falls and EPE improves against the untrained model (tiny, synthetic, preset g).

    A fit test: 4 small scenes (disparities up to 12 px) trained on and evaluated on (the tiny model needs
    hundreds of steps to generalise; docs/training.md has the held-out numbers of the embedded default)."""
    from pseudostereo.data import build_dataset

    scenes = {"n": 4, "seed": 11, "size": [48, 96], "max_disp": 12.0}
    cfg = tiny_cfg(steps=80, **{"framework.real_pairs_steps": 20, "loss.smooth_ramp": "constant",
                                "loss.smooth_end": 0.01, "optim.lr": 2e-3, "optim.min_lr": 5e-4,
                                "train.batch_size": 4, "train.threads": one_thread})
    cfg.model.kwargs = {"max_disp": 16}
    cfg.eval = apply_overrides(Config(), ["eval.dataset=synthetic", "eval.before_after=true"]).eval
    cfg.eval.kwargs = dict(scenes)
    ds = build_dataset("synthetic", **scenes)
    res = train(cfg, tmp_path / "learn", progress=False, data=(ds, lambda s: crop_pipeline(s, 32, 64, 16)))
    losses = [v for _, v in res.losses]
    assert sum(losses[-10:]) / 10 < 0.8 * sum(losses[:10]) / 10, (losses[:10], losses[-10:])
    before, after = res.eval_before["groups"]["All"]["EPE"], res.eval_after["groups"]["All"]["EPE"]
    assert after < 0.8 * before, (before, after)


# ------------------------------------------------------------------------------------------------ DDP


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_ddp_gloo_two_processes(tmp_path):
    import torch.multiprocessing as mp

    cfg = tiny_cfg(steps=3, **{"train.batch_size": 4})
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    port = _free_port()
    procs = [ctx.Process(target=_ddp_ranks_entry, args=(r, 2, port, str(tmp_path / "ddp"), to_dict(cfg), q)) for r in range(2)]
    for p in procs:
        p.start()
    got = [q.get(timeout=240) for _ in procs]
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    got = dict((g[0], g) for g in got)
    assert got[0][1] == got[1][1] == 3
    assert got[0][4] and not got[1][4]  # only rank 0 writes checkpoints
    assert got[0][3] == pytest.approx(got[1][3], rel=0, abs=0)  # identical weights on both ranks
    ck = ckmod.load_checkpoint(tmp_path / "ddp" / "checkpoint.pt")
    assert ck["step"] == 3 and ck["extra"]["world"] == 2
    assert not any(k.startswith("module.") for k in ck["model"])  # the backbone's own keys


def _ddp_ranks_entry(rank, world, port, out, cfg_dict, q):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_RANK=str(rank), PSEUDOSTEREO_DIST_BACKEND="gloo")
    torch.set_num_threads(1)
    warnings.filterwarnings("ignore")
    import torch.distributed as dist

    from pseudostereo.data import build_dataset
    from pseudostereo import trainer as trmod

    captured = {}
    real_fw = trmod.PseudoStereoFramework

    def capture(model, *a, **k):
        captured["model"] = model
        return real_fw(model, *a, **k)

    trmod.PseudoStereoFramework = capture
    cfg = from_dict(Config, cfg_dict)
    res = trmod.train(cfg, out, progress=False,
                      data=(build_dataset("synthetic", n=16, seed=5, size=(48, 96)), crop_pipeline))
    flat = torch.cat([p.detach().flatten() for p in captured["model"].parameters()])
    q.put((rank, res.steps, [l for _, l in res.losses], float(flat.double().sum()), res.checkpoint is not None))
    dist.destroy_process_group()


def test_bench_train_step_runs_on_cpu(tmp_path):
    import importlib.util
    import json

    spec = importlib.util.spec_from_file_location("bench_train_step", Path(__file__).resolve().parents[1] / "benchmarks" / "bench_train_step.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "b.json"
    assert bench.main(["--device", "cpu", "--model", "tiny", "--model-kwargs", '{"max_disp": 16}', "--batch", "1",
                       "--size", "32", "64", "--margin", "16", "--iters", "1", "--warmup", "0", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert set(res["median_s"]) >= {"a", "g", "g_L", "g_R", "gen", "render_mask"}
    assert set(res["checks"]) == {"t(g) <= 1.1 * (t(a) + t(gen))", "render+mask <= 2 % of t(g)"}
    assert res["env"]["torch"] == torch.__version__


def test_summarize_eval_reads_each_protocols_names():
    from pseudostereo.trainer import summarize_eval

    kitti15 = summarize_eval({"groups": {"All": {"D1-all": 3.5, "EPE": 1.25}, "Noc": {"D1-all": 3.0}}})
    assert kitti15["D1"] == 3.5 and kitti15["EPE"] == 1.25
    kitti12 = summarize_eval({"groups": {"All": {"Avg-All": 0.9, "Out-All@3px": 4.1}}})
    assert kitti12["EPE"] == 0.9 and kitti12["D1"] != kitti12["D1"]  # KITTI 2012 defines no D1: NaN
    synthetic = summarize_eval({"groups": {"All": {"EPE": 2.0, "D1": 10.0}, "Occ": {"EPE": 4.0},
                                           "Flanks": {"EPE-ratio": 1.5}}})
    assert synthetic == {"EPE": 2.0, "D1": 10.0, "EPE-occ": 4.0, "flank-ratio": 1.5}
