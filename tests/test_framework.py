"""The pseudo-stereo framework: each preset wires exactly the parts it names; semantics with exact GT."""
from __future__ import annotations

import warnings

import pytest
import torch
import torch.nn as nn

import pseudostereo.framework as fwmod
from pseudostereo.config import Config, ConfigError, LossConfig, PRESETS, resolve
from pseudostereo.framework import PseudoStereoFramework, flip

warnings.filterwarnings("ignore", message=".*pure-PyTorch reference render.*")

H, W, M = 32, 64, 16


class Recorder(nn.Module):
    """Throwaway backbone: predicts a constant disparity (a learnable scalar) and records every call."""

    def __init__(self, d0: float = 3.0) -> None:
        super().__init__()
        self.d = nn.Parameter(torch.tensor(d0))
        self.bn = nn.BatchNorm2d(3)
        self.calls = []

    def forward(self, left, right):
        self.calls.append(dict(left=left.detach().clone(), right=right.detach().clone(), training=self.training,
                               grad=torch.is_grad_enabled()))
        self.bn(left)
        d = self.d.expand(left.shape[0], 1, *left.shape[2:]) * torch.ones_like(left[:, :1])
        return [d, d] if self.training else d


class Oracle(nn.Module):
    """Backbone returning the GT disparity of whichever known view it is given as the left input."""

    def __init__(self, views: list[tuple[torch.Tensor, torch.Tensor]], scale: float = 1.0) -> None:
        super().__init__()
        self.views = views
        self.scale = nn.Parameter(torch.tensor(scale))

    def forward(self, left, right):
        out = []
        for a in left:
            for img, d in self.views:
                w = img.shape[-1]
                if a.shape[-1] == w and torch.equal(a, img):
                    out.append(d)
                    break
                if a.shape[-1] == w and torch.equal(a, flip(img)):
                    out.append(flip(d))
                    break
                if a.shape[-1] < w and torch.equal(a, img[..., : a.shape[-1]]):
                    out.append(d[..., : a.shape[-1]])
                    break
            else:
                raise AssertionError("oracle got an unknown view")
        d = torch.stack(out) * self.scale
        return [d] if self.training else d


def _batch(b=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    lw = torch.rand(b, 3, H, W + M, generator=g)
    rw = torch.rand(b, 3, H, W + M, generator=g)
    return {"left": lw[..., :W].contiguous(), "right": rw[..., :W].contiguous(), "left_wide": lw, "right_wide": rw}


def _framework(model, preset, **fw):
    cfg = Config()
    cfg.framework.preset = preset
    cfg.framework.real_pairs_steps = 0
    for k, v in fw.items():
        setattr(cfg.framework, k, v)
    cfg = resolve(cfg)
    return PseudoStereoFramework(model, cfg.framework, cfg.loss)


@pytest.fixture
def spy(monkeypatch):
    """Record the framework's render (generation) and occlusion_mask calls."""
    calls = {"render": [], "occ": []}
    real_render, real_occ = fwmod.render, fwmod.occlusion_mask

    def render(image, disp, baseline, fill_iters):
        calls["render"].append(dict(width=image.shape[-1], baseline=baseline, fill=fill_iters, n=image.shape[0]))
        return real_render(image, disp, baseline, fill_iters)

    def occ(disp, direction, **kw):
        calls["occ"].append(dict(direction=direction, n=disp.shape[0], **kw))
        return real_occ(disp, direction, **kw)

    monkeypatch.setattr(fwmod, "render", render)
    monkeypatch.setattr(fwmod, "occlusion_mask", occ)
    return calls


def _force(monkeypatch, fw, right: bool):
    monkeypatch.setattr(fw, "choose_branches", lambda b, step: torch.full((b,), right, dtype=torch.bool))


# Expected wiring per preset and branch: (generation render?, wide?, fill, occlusion direction or None,
# second input is pseudo?)
EXPECT = {
    ("a", "L"): (False, None, None, None, False),
    ("b", "L"): (False, None, None, +1.0, False),
    ("c", "L"): (False, None, None, None, False),
    ("c", "R"): (True, False, 0, None, True),
    ("d", "L"): (False, None, None, +1.0, False),
    ("d", "R"): (True, False, 0, -1.0, True),
    ("e", "L"): (True, False, 0, None, True),
    ("e", "R"): (True, False, 0, None, True),
    ("f", "L"): (True, False, 0, +1.0, True),
    ("f", "R"): (True, False, 0, -1.0, True),
    ("g", "L"): (True, True, 4, +1.0, True),
    ("g", "R"): (True, True, 4, -1.0, True),
}


@pytest.mark.parametrize("preset,branch", sorted(EXPECT))
def test_preset_wires_exactly_its_parts(preset, branch, spy, monkeypatch):
    model = Recorder()
    fw = _framework(model, preset)
    _force(monkeypatch, fw, branch == "R")
    batch = _batch()
    out = fw(batch, step=10)
    out.loss.backward()
    gen, wide, fill, occ_dir, pseudo = EXPECT[(preset, branch)]
    ref, oth = (batch["right"], batch["left"]) if branch == "R" else (batch["left"], batch["right"])
    ref_w, oth_w = (batch["right_wide"], batch["left_wide"]) if branch == "R" else (batch["left_wide"], batch["right_wide"])
    if gen:
        assert len(spy["render"]) == 1
        r = spy["render"][0]
        assert r["baseline"] == 1.0 and r["fill"] == fill and r["width"] == (W + M if wide else W)
        g, t = model.calls[0], model.calls[1]
        assert not g["grad"] and not g["training"]  # no-grad generation, BatchNorm frozen (default)
        src_ref, src_oth = (ref_w, oth_w) if wide else (ref, oth)
        if branch == "R":  # flip-swap: net(flip(I^R), flip(I^L))
            assert torch.equal(g["left"], flip(src_ref)) and torch.equal(g["right"], flip(src_oth))
        else:
            assert torch.equal(g["left"], src_ref) and torch.equal(g["right"], src_oth)
    else:
        assert spy["render"] == [] and len(model.calls) == 1
        t = model.calls[0]
    assert t["grad"] and t["training"]
    assert torch.equal(t["left"], ref)  # the reference view is the first network input
    if pseudo:
        # the pseudo view from a constant disparity 3: I_ref shifted left by 3 px (filled at the border)
        assert not torch.equal(t["right"], oth)
        assert torch.allclose(t["right"][..., : W - 4], ref[..., 3 : W - 1])
    else:
        assert torch.equal(t["right"], oth)
    if occ_dir is None:
        assert spy["occ"] == []
    else:
        assert [c["direction"] for c in spy["occ"]] == [occ_dir]
        assert spy["occ"][0]["test"] == "tolerant" and spy["occ"][0]["erode"] is True
    assert float(out.stats["right_fraction"]) == (1.0 if branch == "R" else 0.0)
    assert model.d.grad is not None and torch.isfinite(model.d.grad)


def test_wide_generation_feeds_right_border_with_real_pixels(monkeypatch):
    model = Recorder(d0=5.0)
    batch = _batch()
    seen = {}
    fw = _framework(model, "g")
    _force(monkeypatch, fw, False)
    p, hole = fw.generate(batch, torch.zeros(2, dtype=torch.bool), torch.ones(2, dtype=torch.bool))
    assert p.shape == (2, 3, H, W) and not hole.any()  # the margin fills the last 5 columns
    assert torch.allclose(p, batch["left_wide"][..., 5 : W + 5])
    fw_f = _framework(model, "f")
    p_f, hole_f = fw_f.generate(batch, torch.zeros(2, dtype=torch.bool), torch.ones(2, dtype=torch.bool))
    assert hole_f[..., W - 5 :].all() and (p_f[..., W - 5 :] == 0).all()  # no wide crop, no filling: holes


def test_real_pairs_warmup_and_generation_bn_option(monkeypatch):
    model = Recorder()
    cfg = resolve(Config())
    fw = PseudoStereoFramework(model, cfg.framework, cfg.loss)
    assert cfg.framework.real_pairs_steps == 500
    out = fw(_batch(), step=499)
    assert len(model.calls) == 1 and float(out.stats["pseudo_fraction"]) == 0.0
    model.calls.clear()
    monkeypatch.setattr(fw, "choose_branches", lambda b, step: torch.zeros(b, dtype=torch.bool))
    fw(_batch(), step=500)
    assert len(model.calls) == 2
    cfg.framework.generation_bn = "train"
    fw2 = PseudoStereoFramework(model, cfg.framework, cfg.loss)
    model.calls.clear()
    fw2(_batch(), step=600)
    assert model.calls[0]["training"] and not model.calls[0]["grad"]


def test_branch_coin_per_batch_and_per_sample_deterministic():
    fw = _framework(Recorder(), "g")
    draws = [fw.choose_branches(8, s) for s in range(40)]
    assert all(d.all() or (~d).all() for d in draws)  # one coin per batch
    frac = sum(float(d[0]) for d in draws) / 40
    assert 0.2 < frac < 0.8
    assert all(torch.equal(fw.choose_branches(8, s), draws[s]) for s in range(40))  # pure function of step
    fws = _framework(Recorder(), "g", branch_per="sample")
    mixed = fws.choose_branches(64, 3)
    assert 0 < int(mixed.sum()) < 64
    assert not _framework(Recorder(), "a").choose_branches(8, 3).any()  # a/b: L branch only


def test_per_sample_branches_mix_in_one_step(spy):
    fw = _framework(Recorder(), "g", branch_per="sample")
    step = next(s for s in range(100) if 0 < int(fw.choose_branches(4, s).sum()) < 4)
    out = fw(_batch(4), step)
    assert sorted(c["direction"] for c in spy["occ"]) == [-1.0, 1.0]
    assert 0 < float(out.stats["right_fraction"]) < 1


@pytest.fixture(scope="module")
def scene():
    from pseudostereo.data.synthetic import SyntheticStereo

    s = SyntheticStereo(n=1, seed=3, size=(64, 128), camera=False)[0]
    return s


@pytest.mark.parametrize("branch", ["L", "R"])
def test_gt_disparity_minimises_the_masked_loss_on_both_branches(scene, branch, monkeypatch):
    """With the true disparity the masked photometric loss is near zero on either branch; a wrong scale
    (or a wrong warp direction, which a swapped sign would be) is clearly worse."""
    left, right = scene["left"][None], scene["right"][None]
    views = [(left[0], scene["disp"]), (right[0], scene["disp_right"])]
    res = {}
    for scale in (1.0, 0.9, 1.1):
        model = Oracle(views, scale)
        fw = _framework(model, "d")  # real L branch, pseudo R branch, mask; no wide crop needed
        fw.loss_cfg = LossConfig(smooth_start=0.0, smooth_end=0.0)
        _force(monkeypatch, fw, branch == "R")
        # the oracle must see the real reference view as its first input: generation uses real views,
        # and the pseudo R input is (I^R, P^R)
        out = fw({"left": left, "right": right}, step=10)
        res[scale] = float(out.stats["photometric"])
    assert res[1.0] < 0.02, res
    assert res[0.9] > 2 * res[1.0] and res[1.1] > 2 * res[1.0], res


def test_output_weights_and_bad_batches():
    fw = _framework(Recorder(), "a")
    fw.loss_cfg = LossConfig(output_weights=[1.0])
    with pytest.raises(ValueError, match="output_weights"):
        fw(_batch(), 10)
    fw = _framework(Recorder(), "a")
    with pytest.raises(KeyError, match="right"):
        fw({"left": torch.rand(1, 3, 8, 8)}, 0)
    with pytest.raises(ValueError, match="left"):
        fw({"left": torch.rand(1, 3, 8, 8), "right": torch.rand(1, 3, 8, 9)}, 0)


def test_presets_table_and_resolution():
    assert set(PRESETS) == set("abcdefg")
    g = resolve(Config()).framework
    assert (g.pseudo_right, g.pseudo_left, g.occlusion_mask, g.refined_generation, g.p_right) == (True, True, True, True, 0.5)
    cfg = Config()
    cfg.framework.preset = "g"
    cfg.framework.occlusion_mask = False  # an explicit value wins over the preset
    assert resolve(cfg).framework.occlusion_mask is False
    cfg = Config()
    cfg.framework.preset = "a"
    cfg.framework.p_right = 0.5
    with pytest.raises(ConfigError, match="pseudo_right"):
        resolve(cfg)
    with pytest.raises(ValueError, match="resolved"):
        PseudoStereoFramework(Recorder(), Config().framework)


def test_tiny_backbone_step_gives_every_parameter_a_gradient():
    from pseudostereo.models import create_model

    torch.manual_seed(0)
    model = create_model("tiny", max_disp=32)
    fw = _framework(model, "g")
    out = fw(_batch(2), 7)
    out.loss.backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None]
    assert not missing and torch.isfinite(out.loss)
    assert set(out.visuals) == {"reference", "second_input", "keep", "disparity"}
