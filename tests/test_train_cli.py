"""`pseudostereo train` / `pseudostereo infer` end to end with tiny settings, and every bad-input case."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from pseudostereo.cli import main
from pseudostereo.checkpoint import load_checkpoint, load_model

warnings.filterwarnings("ignore", message=".*pure-PyTorch reference render.*")

REPO = Path(__file__).resolve().parents[1]

TINY = [
    "--steps", "3",
    "--device", "cpu",
    "--set", "model.kwargs.max_disp=16",
    "--set", "data.kwargs={n: 8, seed: 0, size: [48, 96]}",
    "--set", "data.crop=[32, 64]",
    "--set", "data.margin=16",
    "--set", "data.workers=0",
    "--set", "framework.real_pairs_steps=1",
    "--set", "train.batch_size=2",
    "--set", "train.image_every=2",
    "--set", "eval.kwargs={n: 2, seed: 77, size: [48, 96]}",
    "--no-progress",
]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "run"
    rc = main(["train", "--out", str(out), *TINY])
    assert rc == 0
    return out


def test_train_end_to_end_writes_run_folder(trained, capsys):
    for name in ("config.yaml", "log.txt", "checkpoint.pt", "prediction.png", "eval.json"):
        assert (trained / name).is_file(), name
    # what the numbers depend on (docs/training.md): down to OpenCV's version and the CPU's vector ISA
    env = json.loads((trained / "eval.json").read_text())["versions"]
    assert env["torch"] == torch.__version__ and env["opencv"] == cv2.__version__
    assert env["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    ck = load_checkpoint(trained / "checkpoint.pt")
    assert ck["step"] == 3 and ck["config"]["framework"]["preset"] == "g"
    model, cfg = load_model(trained / "checkpoint.pt")
    assert not model.training and cfg.model.name == "tiny" and cfg.framework.pseudo_left is True


def test_train_prints_before_after_table(tmp_path, capsys):
    assert main(["train", "--out", str(tmp_path / "r"), "--preset", "a", *TINY]) == 0
    out = capsys.readouterr().out
    assert "untrained" in out and "trained" in out and "EPE (px)" in out and "flank ratio" in out
    assert "preset a" in out


def test_infer_writes_kitti_png_and_color(trained, tmp_path):
    from pseudostereo.data import build_dataset
    from pseudostereo.data.io import read_kitti_disparity, write_image

    s = build_dataset("synthetic", n=1, seed=3, size=(40, 72))[0]
    write_image(tmp_path / "l.png", s["left"])
    write_image(tmp_path / "r.png", s["right"])
    out = tmp_path / "d.png"
    assert main(["infer", "--checkpoint", str(trained / "checkpoint.pt"), str(tmp_path / "l.png"),
                 str(tmp_path / "r.png"), "-o", str(out), "--device", "cpu"]) == 0
    d, valid = read_kitti_disparity(out)
    assert d.shape == (40, 72) and valid.all() and np.isfinite(d).all()
    col = tmp_path / "c.png"
    assert main(["infer", "--checkpoint", str(trained / "checkpoint.pt"), str(tmp_path / "l.png"),
                 str(tmp_path / "r.png"), "-o", str(col), "--color", "--device", "cpu"]) == 0
    import cv2

    assert cv2.imread(str(col)).shape == (40, 72, 3)


def _err(capsys, argv) -> str:
    assert main(argv) == 2
    return capsys.readouterr().err


def test_bad_inputs_give_one_line_errors(trained, tmp_path, capsys):
    assert "unknown preset 'z'" in _err(capsys, ["train", "--preset", "z"])
    assert "unknown model 'nonet'" in _err(capsys, ["train", "--model", "nonet"])
    assert "data root not found: /no/such" in _err(capsys, ["train", "--data", "kitti2015", "--data-root", "/no/such"])
    assert "unknown config key 'train.stpes'" in _err(capsys, ["train", "--set", "train.stpes=3"])
    assert "config file not found" in _err(capsys, ["train", "--config", str(tmp_path / "none.yaml")])
    # images of different sizes
    from pseudostereo.data.io import write_image

    write_image(tmp_path / "a.png", torch.rand(3, 32, 64))
    write_image(tmp_path / "b.png", torch.rand(3, 32, 60))
    ck = str(trained / "checkpoint.pt")
    e = _err(capsys, ["infer", "--checkpoint", ck, str(tmp_path / "a.png"), str(tmp_path / "b.png"), "-o", str(tmp_path / "o.png")])
    assert "differ in size" in e and "64x32" in e and "60x32" in e
    assert "right image not found" in _err(capsys, ["infer", "--checkpoint", ck, str(tmp_path / "a.png"), str(tmp_path / "x.png"), "-o", "o.png"])
    # a corrupt checkpoint and a checkpoint from another model
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x00garbage")
    assert "corrupt" in _err(capsys, ["infer", "--checkpoint", str(bad), str(tmp_path / "a.png"), str(tmp_path / "a.png"), "-o", "o.png"])
    other = torch.load(trained / "checkpoint.pt", weights_only=False)
    other["config"]["model"]["kwargs"] = {"max_disp": 16, "refine_ch": 0}  # claims a different network
    torch.save(other, tmp_path / "other.pt")
    e = _err(capsys, ["infer", "--checkpoint", str(tmp_path / "other.pt"), str(tmp_path / "a.png"), str(tmp_path / "a.png"), "-o", "o.png"])
    assert "does not match model 'tiny'" in e
    assert "checkpoint not found" in _err(capsys, ["train", "--resume", str(tmp_path / "nothing.pt")])


def _run_until_logged_then(cmd, env, cwd, log: Path, sig, timeout=240):
    """Start ``cmd`` in a session of its own, wait until ``log`` shows a training step, then send ``sig`` to
    the whole process group (a terminal's Ctrl-C, a scheduler's SIGTERM); returns the finished process."""
    p = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    t0 = time.monotonic()
    try:
        while not (log.is_file() and '"step"' in log.read_text()):
            assert p.poll() is None, p.communicate()[1][-3000:]
            assert time.monotonic() - t0 < timeout, "no training step logged"
            time.sleep(0.2)
        os.killpg(p.pid, sig)
        out, err = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    return p.returncode, out, err


def test_sigterm_to_the_process_group_stops_with_a_checkpoint(tmp_path):
    """A scheduler's SIGTERM to the job (main process and data worker): the step finishes, a checkpoint is
    saved, the exit code is 128 + 15, and the run continues from it with --resume."""
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "pseudostereo", "train", "--out", str(out), *TINY, "--steps", "100000",
           "--set", "data.workers=1", "--set", "train.log_every=1", "--set", "eval.dataset=null"]
    rc, stdout, stderr = _run_until_logged_then(cmd, env, tmp_path, out / "log.txt", signal.SIGTERM)
    assert rc == 128 + signal.SIGTERM, stderr[-3000:]
    assert "exited unexpectedly" not in stderr  # the worker left the stop to the main process
    step = load_checkpoint(out / "checkpoint.pt")["step"]
    assert 1 <= step < 100000
    assert f"SIGTERM: stopped at step {step} of 100000" in stdout
    assert f"continue with: pseudostereo train --resume {out / 'checkpoint.pt'}" in stdout
    assert main(["train", "--resume", str(out / "checkpoint.pt"), "--steps", str(step + 1), "--no-progress"]) == 0
    assert load_checkpoint(out / "checkpoint.pt")["step"] == step + 1


@pytest.mark.slow
def test_torchrun_gloo_two_processes(tmp_path):
    """`torchrun --nproc_per_node 2 -m pseudostereo train ...` on CPU (gloo): the command issue 7 runs on GPUs."""
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1", PSEUDOSTEREO_DIST_BACKEND="gloo",
               TMPDIR=str(tmp_path))  # torchrun leaves a torchelastic_* folder in the temp dir
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "pseudostereo", "train", "--out", str(out), *TINY, "--set", "eval.dataset=null"]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    ck = load_checkpoint(out / "checkpoint.pt")
    assert ck["step"] == 3 and ck["extra"]["world"] == 2
    assert p.stdout.count("pseudostereo train: model tiny") == 1  # rank-0 logging only


@pytest.mark.slow
def test_torchrun_sigterm_stops_every_rank_at_the_same_step(tmp_path):
    """SIGTERM to a 2-process gloo job: the ranks agree on the step to stop after (no rank waits in a collective
    for another that left), rank 0 saves it, and the job ends without hanging."""
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1", PSEUDOSTEREO_DIST_BACKEND="gloo",
               TMPDIR=str(tmp_path))  # torchrun leaves a torchelastic_* folder in the temp dir
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "pseudostereo", "train", "--out", str(out), *TINY, "--steps", "100000",
           "--set", "train.log_every=1", "--set", "eval.dataset=null"]
    rc, stdout, stderr = _run_until_logged_then(cmd, env, tmp_path, out / "log.txt", signal.SIGTERM)
    assert rc != 0  # torchrun reports the signal it got
    ck = load_checkpoint(out / "checkpoint.pt")
    assert 1 <= ck["step"] < 100000 and ck["extra"]["world"] == 2
    assert f"SIGTERM: stopped at step {ck['step']} of 100000" in stdout, stderr[-3000:]
    assert stdout.count("SIGTERM: stopped") == 1  # rank 0 reports


def test_resume_from_cli_trains_further_and_rejects_other_options(trained, tmp_path, capsys):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(trained, run)
    assert main(["train", "--resume", str(run / "checkpoint.pt"), "--steps", "4", "--no-progress"]) == 0
    assert load_checkpoint(run / "checkpoint.pt")["step"] == 4
    e = _err(capsys, ["train", "--resume", str(run / "checkpoint.pt"), "--preset", "a"])
    assert "only --steps, --device and --out" in e and "--preset" in e
    assert "before the checkpoint's step" in _err(capsys, ["train", "--resume", str(run / "checkpoint.pt"), "--steps", "2"])


def test_train_on_real_kitti_files(shared_data, tmp_path):
    """`--data kitti2015 --data-root` on the real KITTI files of ../shared/data (skips when absent)."""
    root = shared_data / "kitti2015"
    out = tmp_path / "kitti"
    assert main(["train", "--data", "kitti2015", "--data-root", str(root), "--out", str(out), "--steps", "1",
                 "--device", "cpu", "--set", "data.crop=[64,128]", "--set", "data.workers=0",
                 "--set", "train.batch_size=2", "--set", "eval.dataset=null", "--no-progress"]) == 0
    ck = load_checkpoint(out / "checkpoint.pt")
    assert ck["step"] == 1 and ck["config"]["data"]["name"] == "kitti2015" and ck["config"]["data"]["kwargs"] == {}
