"""Tests of the backbone zoo, parametrised over the registry: a model is tested by being registered."""
from __future__ import annotations

import fnmatch

import pytest
import torch

from pseudostereo import ops
from pseudostereo.models import count_parameters, create_model, list_models, load_weights

# Per-variant keyword arguments that keep CPU tests fast (fewer recurrent iterations); patterns match names.
FAST_KWARGS = {
    "monster*": dict(iters=2, mutual_iters=1, max_disp=64),
    "gmstereo*regrefine*": dict(num_refine=1),
    "psmnet": dict(max_disp=64),
    "tiny": dict(max_disp=64),
}
MODELS = list_models()


def _build(name: str, **kw) -> torch.nn.Module:
    kwargs = {}
    for pattern, extra in FAST_KWARGS.items():
        if fnmatch.fnmatchcase(name, pattern):
            kwargs.update(extra)
    kwargs.update(kw)
    torch.manual_seed(0)
    return create_model(name, **kwargs)


H, W = 32, 64  # small enough for the 3-D and recurrent models on 2 CPU cores


def _pair(b=1, h=H, w=W, seed=0):
    g = torch.Generator().manual_seed(seed)
    left = torch.rand(b, 3, h, w, generator=g)
    # a right view shifted by 4 px, so the pair is a plausible stereo pair
    right = torch.roll(left, shifts=-4, dims=3)
    return left, right


def test_registry_lists_every_family():
    for family in ("tiny", "psmnet", "gmstereo*", "monster*"):
        assert list_models(family), f"no model registered for {family}"
    assert list_models("tiny") == ["tiny"]
    assert list_models("no_such_model*") == []


def test_unknown_model_and_kwarg_raise_clear_errors():
    with pytest.raises(ValueError, match="unknown model 'nope'"):
        create_model("nope")
    with pytest.raises(TypeError, match="not_a_field"):
        create_model("tiny", not_a_field=1)
    with pytest.raises(ValueError, match="max_disp"):
        create_model("tiny", max_disp=30)


@pytest.mark.parametrize("name", MODELS)
def test_eval_forward_shape_finite_nonnegative(name):
    model = _build(name).eval()
    assert isinstance(model.max_disp, int) and model.max_disp > 0
    assert isinstance(model.size_multiple, int) and model.size_multiple > 0
    left, right = _pair(b=2)
    with torch.no_grad():
        disp = model(left, right)
    assert disp.shape == (2, 1, H, W)
    assert disp.dtype == torch.float32
    assert torch.isfinite(disp).all()
    assert (disp >= 0).all()


@pytest.mark.parametrize("name", MODELS)
def test_train_mode_returns_full_res_list_and_every_parameter_gets_gradient(name):
    model = _build(name).train()
    left, right = _pair()
    preds = model(left, right)
    assert isinstance(preds, list) and len(preds) >= 1
    for p in preds:
        assert p.shape == (1, 1, H, W)
        assert torch.isfinite(p).all()
    loss = sum(p.mean() for p in preds)
    loss.backward()
    no_grad = [n for n, p in model.named_parameters() if p.requires_grad and p.grad is None]
    assert not no_grad, f"parameters without gradient: {no_grad[:10]}"
    zero = [n for n, p in model.named_parameters() if p.grad is not None and not torch.isfinite(p.grad).all()]
    assert not zero, f"non-finite gradients: {zero[:10]}"


@pytest.mark.parametrize("name", MODELS)
def test_eval_returns_final_train_prediction(name):
    """Eval output = the last train prediction (same weights; BatchNorm in eval for both)."""
    model = _build(name).eval()
    left, right = _pair()
    with torch.no_grad():
        final = model(left, right)
        # train-mode list with BatchNorm statistics frozen: switch only the flag the models read
        model.train()
        for m in model.modules():
            if isinstance(m, torch.nn.modules.batchnorm._BatchNorm) or isinstance(m, torch.nn.Dropout):
                m.eval()
        preds = model(left, right)
    torch.testing.assert_close(final, preds[-1].clamp(min=0), rtol=1e-4, atol=1e-3)


@pytest.mark.parametrize("name", MODELS)
def test_state_dict_round_trip(name, tmp_path):
    model = _build(name).eval()
    path = tmp_path / "w.pt"
    torch.save({"state_dict": {"module." + k: v for k, v in model.state_dict().items()}}, path)
    torch.manual_seed(123)
    other = create_model(name, **{k: v for p, kw in FAST_KWARGS.items() if fnmatch.fnmatchcase(name, p) for k, v in kw.items()})
    report = load_weights(other, path)
    assert report == {"missing": [], "unexpected": []}
    other.eval()
    left, right = _pair()
    with torch.no_grad():
        torch.testing.assert_close(other(left, right), model(left, right))


@pytest.mark.parametrize("name", MODELS)
def test_odd_input_size_is_padded_and_cropped(name):
    model = _build(name).eval()
    left, right = _pair(h=29, w=51)
    with torch.no_grad():
        disp = model(left, right)
    assert disp.shape == (1, 1, 29, 51)
    assert torch.isfinite(disp).all()


@pytest.mark.parametrize("name", MODELS)
def test_bad_inputs_raise_clear_errors(name):
    model = _build(name).eval()
    left, right = _pair()
    with pytest.raises(ValueError, match=r"left must have shape \[B, 3, H, W\]"):
        model(left[:, :1], right)
    with pytest.raises(ValueError, match=r"right must have shape \[B, 3, H, W\]"):
        model(left, right[0])
    with pytest.raises(ValueError, match="same shape"):
        model(left, right[..., :-8])
    with pytest.raises(ValueError, match="floating-point"):
        model((left * 255).to(torch.uint8), right)


def test_tiny_budget():
    assert count_parameters(create_model("tiny")) <= 500_000


def test_load_weights_errors_name_the_file(tmp_path):
    model = create_model("tiny")
    missing = tmp_path / "absent.pt"
    with pytest.raises(FileNotFoundError, match="absent.pt"):
        load_weights(model, missing)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="corrupt.pt"):
        load_weights(model, corrupt)
    partial = tmp_path / "partial.pt"
    sd = model.state_dict()
    sd.pop(next(iter(sd)))
    torch.save(sd, partial)
    with pytest.raises(ValueError, match="partial.pt.*1 missing"):
        load_weights(model, partial)
    report = load_weights(model, partial, strict=False)
    assert len(report["missing"]) == 1


def test_psmnet_parameter_count_matches_paper():
    n = count_parameters(create_model("psmnet"))
    assert abs(n - 5.2e6) / 5.2e6 < 0.02, n


def test_psmnet_concat_volume_matches_its_definition():
    """PSMNet.concat_volume against plane-by-plane slicing, as the paper defines the volume: values exact,
    gradients equal up to summation order (more planes than columns included)."""
    from pseudostereo.models.psmnet import PSMNet

    def by_planes(fl, fr, num_disp):
        b, c, h, w = fl.shape
        vol = fl.new_zeros((b, 2 * c, num_disp, h, w))
        for d in range(min(num_disp, w)):
            vol[:, :c, d, :, d:] = fl[..., d:]
            vol[:, c:, d, :, d:] = fr[..., : w - d]
        return vol

    g = torch.Generator().manual_seed(0)
    for b, c, h, w, num_disp in ((2, 8, 5, 20, 12), (1, 3, 2, 5, 9), (1, 2, 3, 7, 1)):
        fl, fr = torch.randn(b, c, h, w, generator=g), torch.randn(b, c, h, w, generator=g)
        grad = torch.randn(b, 2 * c, num_disp, h, w, generator=g)
        results = []
        for fn in (by_planes, PSMNet.concat_volume):
            a, r = fl.clone().requires_grad_(), fr.clone().requires_grad_()
            vol = fn(a, r, num_disp)
            (vol * grad).sum().backward()
            results.append((vol.detach(), a.grad, r.grad))
        (v0, a0, r0), (v1, a1, r1) = results
        assert torch.equal(v1, v0)
        torch.testing.assert_close(a1, a0, rtol=1e-6, atol=1e-5)
        torch.testing.assert_close(r1, r0, rtol=1e-6, atol=1e-5)


def test_psmnet_uses_official_key_layout():
    keys = set(create_model("psmnet").state_dict())
    for k in (
        "feature_extraction.firstconv.0.0.weight",
        "feature_extraction.layer2.0.downsample.0.weight",
        "feature_extraction.branch1.1.0.weight",
        "feature_extraction.lastconv.2.weight",
        "dres2.conv5.0.weight",
        "classif3.2.weight",
    ):
        assert k in keys, k


def _bench_models():
    """benchmarks/bench_models.py as a module (benchmarks/ is not a package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_models.py"
    spec = importlib.util.spec_from_file_location("bench_models", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def test_bench_models_runs_on_cpu(tmp_path):
    import json

    bench = _bench_models()
    out = tmp_path / "b.json"
    rc = bench.main(["--device", "cpu", "--models", "tiny", "--batch", "1", "--height", "32", "--width", "64",
                     "--warmup", "0", "--iters", "1", "--json", str(out)])
    assert rc == 0
    result = json.loads(out.read_text())
    assert [(r["model"], r["precision"], r["status"]) for r in result["rows"]] == [("tiny", "fp32", "ok"), ("tiny", "bf16", "ok")]
    assert result["rows"][0]["params"] == count_parameters(create_model("tiny"))
    assert result["rows"][0]["fwd_bwd_ms"] > 0


def test_bench_models_profiled_peak_counts_live_bytes():
    """The CPU peak of bench_models (torch.profiler's allocation trace) on a known pattern: 4 MB and 8 MB live
    together, freed, then 2 MB: the peak is 12 MB, not the 14 MB of all allocations."""
    bench = _bench_models()

    def pattern():
        a = torch.empty(2**20, dtype=torch.float32)
        b = torch.empty(2**21, dtype=torch.float32)
        del a, b
        c = torch.empty(2**19, dtype=torch.float32)
        del c

    peak = bench.profiled_peak_bytes(pattern)
    if peak is None:
        pytest.skip("this torch's profiler does not expose its allocation events")
    assert 12 * 2**20 <= peak < 12 * 2**20 + 2**16, peak


def test_bench_models_leaves_no_tensor_alive():
    """A benchmark row frees its model and graph: a leaked graph inflates the peak memory of every later row."""
    import gc

    bench = _bench_models()
    args = bench.parse_args(["--device", "cpu", "--batch", "1", "--height", "32", "--width", "64", "--warmup", "0",
                             "--iters", "1"])

    def live_tensor_bytes():
        gc.collect()
        return sum(o.untyped_storage().nbytes() for o in gc.get_objects() if issubclass(type(o), torch.Tensor))

    before = live_tensor_bytes()
    for _ in range(2):
        row = bench.bench_one("tiny", {}, args, torch.device("cpu"), "fp32")
        assert row["status"] == "ok" and row["saved_gib"] > 0
    assert live_tensor_bytes() - before < 2**20


def test_bench_synthetic_pair_is_consistent():
    """The NaN check's synthetic right view, warped with the true disparity, reproduces the left view."""
    from pseudostereo.models.layers import warp_right_to_left

    bench = _bench_models()
    gen = torch.Generator().manual_seed(0)
    left, right = bench.synthetic_pair(1, 64, 256, torch.device("cpu"), gen)
    assert left.shape == right.shape == (1, 3, 64, 256)
    # background-only rows (outside the box): disparity is constant; find it by brute force
    errs = [(warp_right_to_left(right, torch.full((1, 1, 64, 256), float(d)))[..., :8, 60:] - left[..., :8, 60:]).abs().mean() for d in range(0, 60)]
    assert min(errs) < 0.05


def _to_depth_anything_format(model) -> dict:
    """The mono branch of ``model`` written with Depth-Anything-V2's key names, as its release files are."""
    out = {}
    for k, v in model.state_dict().items():
        if k.startswith("mono.encoder."):
            out["pretrained." + k[len("mono.encoder."):]] = v.clone()
        elif k.startswith("mono.head."):
            out["depth_head." + k[len("mono.head."):]] = v.clone()
    dim = model.mono.encoder.dim
    out["pretrained.mask_token"] = torch.zeros(1, dim)  # present in the release, unused at inference
    feat = model.mono.head.scratch.output_conv1.in_channels
    for conv in ("conv1", "conv2"):  # the release's never-used first unit of refinenet4
        out[f"depth_head.scratch.refinenet4.resConfUnit1.{conv}.weight"] = torch.zeros(feat, feat, 3, 3)
        out[f"depth_head.scratch.refinenet4.resConfUnit1.{conv}.bias"] = torch.zeros(feat)
    return out


def test_monster_loads_depth_anything_v2_file_with_remapping(tmp_path):
    torch.manual_seed(1)
    src = create_model("monster", iters=1, mutual_iters=1)
    ckpt = _to_depth_anything_format(src)
    # the release stores position embeddings for a 37 x 37 grid; write a 20 x 20 one to exercise resampling
    pos = ckpt["pretrained.pos_embed"]
    grid = torch.nn.functional.interpolate(pos[:, 1:].reshape(1, 37, 37, -1).permute(0, 3, 1, 2), size=(20, 20))
    ckpt_resampled = dict(ckpt, **{"pretrained.pos_embed": torch.cat((pos[:, :1], grid.flatten(2).transpose(1, 2)), 1)})
    path = tmp_path / "depth_anything_v2_small.pth"
    torch.save(ckpt, path)
    torch.manual_seed(2)
    dst = create_model("monster", iters=1, mutual_iters=1)
    stereo_before = {k: v.clone() for k, v in dst.state_dict().items() if not k.startswith("mono.")}
    dst.load_depth_anything(path)
    for k, v in dst.state_dict().items():
        if k.startswith("mono."):
            torch.testing.assert_close(v, src.state_dict()[k], msg=k)
        else:
            torch.testing.assert_close(v, stereo_before[k], msg=k)
    src.eval(), dst.eval()
    x = torch.rand(1, 3, 56, 112)
    with torch.no_grad():
        torch.testing.assert_close(dst.run_mono(x)[0], src.run_mono(x)[0])
    # resampled grid loads (shape adapted), a wrong layout is rejected naming the file
    path2 = tmp_path / "resampled.pth"
    torch.save(ckpt_resampled, path2)
    dst.load_depth_anything(path2)
    assert dst.mono.encoder.pos_embed.shape == src.mono.encoder.pos_embed.shape
    vits = create_model("monster_vits", iters=1, mutual_iters=0)
    with pytest.raises(ValueError, match="depth_anything_v2_small.pth"):
        vits.load_depth_anything(path)


def test_published_parameter_counts():
    n1 = count_parameters(create_model("gmstereo_scale1"))
    n2 = count_parameters(create_model("gmstereo_scale2_regrefine3"))
    assert abs(n1 - 4.7e6) / 4.7e6 < 0.02, n1
    assert abs(n2 - 7.4e6) / 7.4e6 < 0.02, n2
    # Depth-Anything-V2-Small is published as 24.8 M parameters; our mono branch omits two unused tensors
    mono = count_parameters(create_model("monster_vits", iters=1).mono)
    assert abs(mono - 24.8e6) / 24.8e6 < 0.01, mono


# ---- known answers of the shared building blocks ------------------------------------------------
def test_correlation_and_warp_follow_the_disparity_convention():
    from pseudostereo.models.layers import correlation_2d, warp_right_to_left

    g = torch.Generator().manual_seed(0)
    fl = torch.randn(1, 16, 4, 40, generator=g)
    fr = torch.roll(fl, shifts=-3, dims=3)  # left x matches right x - 3
    corr = correlation_2d(fl, fr, 8)
    assert corr.shape == (1, 8, 4, 40)
    assert (corr[..., 8:-8].argmax(1) == 3).all()
    warped = warp_right_to_left(fr, torch.full((1, 1, 4, 40), 3.0))
    torch.testing.assert_close(warped[..., 3:], fl[..., 3:])


def test_soft_argmin_and_convex_upsample_known_values():
    from pseudostereo.models.layers import convex_upsample, soft_argmin

    logits = torch.full((1, 5, 2, 2), -1e4)
    logits[:, 3] = 0
    torch.testing.assert_close(soft_argmin(logits), torch.full((1, 1, 2, 2), 3.0))
    disp = torch.full((1, 1, 3, 4), 2.0)
    up = convex_upsample(disp, torch.randn(1, 9 * 16, 3, 4), 4)
    assert up.shape == (1, 1, 12, 16)
    torch.testing.assert_close(up[..., 4:8, 4:12], torch.full((1, 1, 4, 8), 8.0))  # interior: 4 x 2 px


def test_gmstereo_global_matching_recovers_shift_and_respects_max_disp():
    from pseudostereo.models.gmstereo import global_matching, local_matching

    g = torch.Generator().manual_seed(0)
    f0 = 10 * torch.randn(1, 32, 3, 30, generator=g)
    f1 = torch.roll(f0, shifts=-4, dims=3)
    d = global_matching(f0, f1, max_disp=10)
    torch.testing.assert_close(d[..., 6:], torch.full_like(d[..., 6:], 4.0), atol=1e-3, rtol=0)
    assert (global_matching(f0, f1, max_disp=2) <= 2 + 1e-5).all()
    # local matching: right features already warped by disparity 3, residual +1 to reach 4
    # f1_warped[x] = f0[x + 1]: left x matches warped x - 1, i.e. one pixel more disparity than the estimate
    f1_warped = torch.roll(f0, shifts=-1, dims=3)
    res = local_matching(f0, f1_warped, radius=2)
    torch.testing.assert_close(res[..., 3:-3], torch.full_like(res[..., 3:-3], 1.0), atol=1e-3, rtol=0)


def test_monster_lookup_interpolates_along_disparity():
    from pseudostereo.models.monster import _lookup, align_scale_shift

    vol = torch.arange(6.0).view(1, 1, 6, 1, 1).expand(1, 1, 6, 2, 2).contiguous()  # value = candidate index
    out = _lookup(vol, torch.full((1, 1, 2, 2), 2.25), radius=1)
    torch.testing.assert_close(out[0, :, 0, 0], torch.tensor([1.25, 2.25, 3.25]))
    out = _lookup(vol, torch.full((1, 1, 2, 2), 0.0), radius=1)
    assert out[0, 0, 0, 0] == 0  # candidate -1 is outside the volume
    mono = torch.rand(2, 1, 4, 5)
    torch.testing.assert_close(align_scale_shift(mono, 3 * mono + 2), 3 * mono + 2, atol=1e-4, rtol=0)


@pytest.mark.parametrize("name", ["psmnet", "gmstereo_scale1"])
def test_grad_checkpoint_gives_the_same_gradients(name):
    left, right = _pair()
    grads = []
    for flag in (False, True):
        torch.manual_seed(0)
        model = create_model(name, grad_checkpoint=flag, **({"max_disp": 64} if name == "psmnet" else {})).train()
        for m in model.modules():  # BatchNorm statistics would move twice under recomputation
            if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
                m.eval()
        sum(p.mean() for p in model(left, right)).backward()
        grads.append({n: p.grad.clone() for n, p in model.named_parameters()})
    for n in grads[0]:
        torch.testing.assert_close(grads[1][n], grads[0][n], rtol=1e-4, atol=1e-6, msg=n)


def test_models_command_lists_registry(capsys):
    from pseudostereo.cli import main

    assert main(["models", "gmstereo*", "--json"]) == 0
    import json

    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == list_models("gmstereo*")
    assert rows[0]["params"] == count_parameters(create_model(rows[0]["name"]))
    assert main(["models", "nothing_like_this"]) == 2
    assert "no registered model matches" in capsys.readouterr().err


def _saved_bytes(model, left, right) -> int:
    seen = {}

    def pack(t):
        seen[t.untyped_storage().data_ptr()] = t.untyped_storage().nbytes()
        return t.detach()

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        preds = model(left, right)
    del preds
    return sum(seen.values())


def _psmnet_step(left, right, **config):
    """One train-mode forward + backward of a seeded 64-disparity PSMNet: (predictions, parameter gradients,
    bytes saved for backward)."""
    torch.manual_seed(0)
    model = create_model("psmnet", max_disp=64, **config).train()
    preds = model(left, right)
    sum(p.mean() for p in preds).backward()
    grads = {n: p.grad.clone() for n, p in model.named_parameters()}
    return [p.detach() for p in preds], grads, _saved_bytes(model, left, right)


def test_psmnet_lean_regression_is_exact_and_keeps_no_full_resolution_volume():
    left, right = _pair()
    b, _, h, w = left.shape
    (p0, g0, s0), (p1, g1, s1) = (_psmnet_step(left, right, lean_regression=lean, fused_regression=False)
                                  for lean in (False, True))
    for a, c in zip(p0, p1):
        torch.testing.assert_close(c, a, rtol=0, atol=0)
    for n in g0:
        torch.testing.assert_close(g1[n], g0[n], rtol=0, atol=0, msg=n)
    # the dense path keeps three [B, D, H, W] float32 probability volumes for backward; the lean one keeps
    # none, only the three 1/4-resolution costs they come from (1/64 of a volume each)
    volume = b * 64 * h * w * 4
    assert s0 - s1 >= 3 * volume * (1 - 1 / 64), (s0, s1, volume)


@pytest.mark.skipif(not ops.HAS_EXTENSION, reason="the fused regression needs the compiled extension")
def test_psmnet_fused_regression_matches_dense_and_keeps_no_volume():
    """The default fused op (pseudostereo.soft_argmin_upsample) against the dense F.interpolate + softmax path:
    the same predictions and parameter gradients up to float32 rounding, and no full-resolution volume saved."""
    left, right = _pair()
    (p0, g0, s0), (p1, g1, s1) = (_psmnet_step(left, right, lean_regression=False, fused_regression=fused)
                                  for fused in (False, True))
    for a, c in zip(p0, p1):
        assert c.dtype == torch.float32
        torch.testing.assert_close(c, a, rtol=0, atol=1e-4)
    for n in g0:
        torch.testing.assert_close(g1[n], g0[n], rtol=1e-3, atol=1e-3 * g0[n].abs().max().item() + 1e-12, msg=n)
    b, _, h, w = left.shape
    volume = b * 64 * h * w * 4
    assert s0 - s1 >= 3 * volume * (1 - 1 / 64), (s0, s1, volume)


@pytest.mark.parametrize("name", ["tiny", "psmnet"])
def test_channels_last_gives_the_same_disparity(name):
    """models.to_channels_last (2-D weights channels_last, PSMNet's 3-D ones channels_last_3d): the same train-mode
    outputs as the NCHW model, within float32 rounding. (Train mode: in eval mode an untrained PSMNet's logits are
    so large that its softmax is one-hot, and rounding flips its argmax at a tenth of the pixels.)"""
    import copy

    from pseudostereo.models import to_channels_last

    torch.manual_seed(0)
    model = create_model(name, max_disp=32).train()
    converted = to_channels_last(copy.deepcopy(model))
    if name == "psmnet":
        assert any(p.dim() == 5 and p.is_contiguous(memory_format=torch.channels_last_3d)
                   for p in converted.parameters())
    assert any(p.dim() == 4 and p.shape[-1] > 1 and p.is_contiguous(memory_format=torch.channels_last)
               for p in converted.parameters())
    left, right = torch.rand(2, 3, 32, 64), torch.rand(2, 3, 32, 64)
    with torch.no_grad():
        want, got = model(left, right), converted(left, right)
    assert len(got) == len(want)
    for g, w in zip(got, want):
        torch.testing.assert_close(g, w, rtol=1e-4, atol=3e-3)
