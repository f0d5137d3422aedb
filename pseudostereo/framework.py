"""The pseudo-stereo framework: one training step's losses for any backbone (paper Sec. 3, Table 3 presets).

:class:`PseudoStereoFramework` wraps a backbone (``model(left, right)``, docs/conventions.md "Models") and
turns a training batch (docs/conventions.md "Training batches") into a loss. One step, per sample:

1. Branch: L (reference = left view, feedback from the real right view) or R (reference = right view,
   feedback from the real left view), with probability ``p_right`` for R, per batch or per sample.
2. Generation (no gradient, only for samples trained on pseudo inputs): ``D^L = net(I^L, I^R)`` for the L
   branch, ``D^R = flip(net(flip(I^R), flip(I^L)))`` for the R branch (a mirrored right view is a valid left
   view), on the wide crops when refined generation is on. Pseudo views ``P^L = render(I^L, D^L, +1)`` and
   ``P^R = render(I^R, D^R, +1)``, hole-filled with refined generation, cropped back to the training width.
3. Network inputs: (I^L, P^L) or (I^L, I^R) on the L branch, (I^R, P^R) on the R branch; colour augmentation
   (the batch's ``color`` factors: first input gets view 0's, second input view 1's) on these copies only.
4. Feedback from the real other view: warp the real I^R at ``x - D`` (L) or the real I^L at ``x + D`` (R).
5. Occlusion keep mask (no gradient) from the detached final prediction: render the reference view toward the
   feedback view (+1 for L, -1 for R), strict or tolerant test, 3x3 erosion (pseudostereo.occlusion).
6. ``L = sum_k w_k (L_p(D_k) + lambda(step) L_s(D_k))`` over the model's train-mode outputs ``D_k``.

Every option (docs/method.md lists them with our defaults and the reasons) lives in
:class:`pseudostereo.config.FrameworkConfig` and :class:`pseudostereo.config.LossConfig`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn as nn

from . import losses
from .config import PRESETS, FrameworkConfig, LossConfig, resolve, Config
from .occlusion import occlusion_mask
from .ops import render

__all__ = ["PseudoStereoFramework", "StepOutput", "PRESETS", "flip", "branch_generator"]


def flip(x: torch.Tensor) -> torch.Tensor:
    """Mirror along the width (last) axis."""
    return torch.flip(x, dims=(-1,))


def branch_generator(seed: int, rank: int, step: int) -> torch.Generator:
    """CPU generator for the branch coin of ``step`` on ``rank``: a pure function of its arguments, so a
    resumed run draws the same branches as an uninterrupted one."""
    g = torch.Generator()
    g.manual_seed((seed * 1_000_003 + rank * 7_919 + step * 2_654_435_761) % (2**63 - 1))
    return g


@dataclass
class StepOutput:
    """Result of one framework step.

    Attributes:
        loss: scalar float32 tensor with gradient.
        stats: detached scalar tensors (no host sync until read): ``loss``, ``photometric``, ``smoothness``
            (final output), ``lambda``, ``keep_fraction`` (pixels in the photometric mean), ``right_fraction``
            (samples on the R branch), ``pseudo_fraction`` (samples trained on pseudo inputs).
        visuals: detached tensors of the first sample for logging: ``reference`` [3, h, w], ``second_input``
            [3, h, w] (pseudo or real), ``keep`` [1, h, w] bool, ``disparity`` [1, h, w]; all aligned with
            the reference view except ``second_input``.
        branch_right: bool [B] on CPU, True where the sample used the R branch.
    """

    loss: torch.Tensor
    stats: dict = field(default_factory=dict)
    visuals: dict = field(default_factory=dict)
    branch_right: torch.Tensor | None = None


def _as_list(out) -> list[torch.Tensor]:
    if isinstance(out, torch.Tensor):
        return [out]
    if isinstance(out, (list, tuple)) and out and all(isinstance(o, torch.Tensor) for o in out):
        return list(out)
    raise TypeError(f"model output must be a tensor or a list of tensors, got {type(out).__name__}")


def _where_b(mask: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Per-sample select: mask bool [B] on a's device; a, b [B, ...]."""
    return torch.where(mask.view(-1, *([1] * (a.dim() - 1))), a, b)


class PseudoStereoFramework(nn.Module):
    """Computes the pseudo-stereo training loss of a batch for any backbone.

    Args:
        model: a backbone (``pseudostereo.models``): ``model(left, right)`` returns a list of [B, 1, H, W]
            left-aligned disparities in train mode and one [B, 1, H, W] tensor in eval mode.
        framework: a *resolved* :class:`FrameworkConfig` (see :func:`pseudostereo.config.resolve`), or a preset
            letter.
        loss: :class:`LossConfig`.
        seed, rank: make the branch coin a pure function of (seed, rank, step).
        amp_dtype: autocast dtype for the network passes on CUDA (None: no autocast). Losses stay float32.
    """

    def __init__(self, model: nn.Module, framework: FrameworkConfig | str = "g", loss: LossConfig | None = None,
                 seed: int = 0, rank: int = 0, amp_dtype: torch.dtype | None = None) -> None:
        super().__init__()
        if isinstance(framework, str):
            cfg = Config()
            cfg.framework.preset = framework
            framework = resolve(cfg).framework
        if None in (framework.pseudo_left, framework.pseudo_right, framework.occlusion_mask,
                    framework.refined_generation, framework.p_right):
            raise ValueError("framework config must be resolved (pseudostereo.config.resolve) before use")
        self.model = model
        self.fw = framework
        self.loss_cfg = loss or LossConfig()
        self.seed = seed
        self.rank = rank
        self.amp_dtype = amp_dtype

    # -- pieces (public so that tests and the benchmark can time and check them separately) -----------------

    def choose_branches(self, batch_size: int, step: int) -> torch.Tensor:
        """bool [B] on CPU: True = R branch. All False during the real-pairs warm-up."""
        fw = self.fw
        if step < fw.real_pairs_steps or fw.p_right <= 0:
            return torch.zeros(batch_size, dtype=torch.bool)
        g = branch_generator(self.seed, self.rank, step)
        if fw.branch_per == "batch":
            return (torch.rand(1, generator=g) < fw.p_right).expand(batch_size).clone()
        return torch.rand(batch_size, generator=g) < fw.p_right

    def uses_pseudo(self, right: torch.Tensor, step: int) -> torch.Tensor:
        """bool [B] on CPU: True where the sample trains on a pseudo pair."""
        if step < self.fw.real_pairs_steps:
            return torch.zeros_like(right)
        return torch.where(right, torch.tensor(bool(self.fw.pseudo_right)), torch.tensor(bool(self.fw.pseudo_left)))

    def _autocast(self, device: torch.device):
        enabled = self.amp_dtype is not None and device.type == "cuda"
        return torch.autocast(device_type=device.type, dtype=self.amp_dtype or torch.bfloat16, enabled=enabled)

    @torch.no_grad()
    def estimate(self, ref: torch.Tensor, other: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """No-grad disparity of the reference views: ``net(ref, other)`` where ``right`` is False,
        ``flip(net(flip(ref), flip(other)))`` where True (the flip-swap trick for the right view).

        Args:
            ref, other: [N, 3, H, W] real views (reference and the other one), any width.
            right: bool [N] on ref's device.
        Returns:
            float32 [N, 1, H, W], aligned with ``ref``.
        """
        a = _where_b(right, flip(ref), ref)
        b = _where_b(right, flip(other), other)
        model = self.model
        with self._autocast(ref.device):
            if self.fw.generation_bn == "eval":
                was = model.training
                model.eval()
                try:
                    d = _as_list(model(a, b))[-1]
                finally:
                    model.train(was)
            else:  # the authors' code: train mode (BatchNorm statistics move on the wide crops)
                d = _as_list(model(a, b))[-1]
        d = d.float()
        return _where_b(right, flip(d), d)

    @torch.no_grad()
    def generate(self, batch: dict, right: torch.Tensor, need: torch.Tensor):
        """Pseudo views for the samples in ``need`` (bool [B] on CPU), cropped to the training width.

        Returns:
            ``(pseudo, hole)``: pseudo [B, 3, h, w] float32 (zeros where not needed) aligned with the virtual
            view one baseline to the right of the reference; hole bool [B, 1, h, w] (before filling), or
            ``(None, None)`` when no sample needs one.
        """
        if not bool(need.any()):
            return None, None
        left, rgt = batch["left"], batch["right"]
        b, _, h, w = left.shape
        wide = bool(self.fw.refined_generation) and "left_wide" in batch
        lw, rw = (batch["left_wide"], batch["right_wide"]) if wide else (left, rgt)
        dev = left.device
        idx = need.nonzero(as_tuple=True)[0]
        all_needed = idx.numel() == b
        r = right.to(dev)
        ref_w = _where_b(r, rw, lw)
        oth_w = _where_b(r, lw, rw)
        if not all_needed:
            ref_w, oth_w, r = ref_w[idx.to(dev)], oth_w[idx.to(dev)], r[idx.to(dev)]
        d = self.estimate(ref_w, oth_w, r)
        fill = int(self.fw.fill_iters) if self.fw.refined_generation else 0
        out = render(ref_w.float(), d, 1.0, fill)
        pseudo, hole = out.image[..., :w], out.hole[..., :w]
        if all_needed:
            return pseudo.contiguous(), hole.contiguous()
        full = left.new_zeros((b, 3, h, w), dtype=torch.float32)
        full_hole = torch.zeros((b, 1, h, w), dtype=torch.bool, device=dev)
        full[idx.to(dev)] = pseudo
        full_hole[idx.to(dev)] = hole
        return full, full_hole

    @torch.no_grad()
    def occlusion(self, disparity: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """Keep mask [B, 1, h, w] (reference-aligned) from the detached disparity: direction +1 for the L
        branch (feedback from the right view), -1 for the R branch (feedback from the left view)."""
        fw = self.fw
        b = disparity.shape[0]
        kw = dict(test=fw.occlusion_test, tau=fw.occlusion_tau, erode=fw.occlusion_erode)
        n_right = int(right.sum())
        if n_right == 0:
            return occlusion_mask(disparity, 1.0, **kw)
        if n_right == b:
            return occlusion_mask(disparity, -1.0, **kw)
        dev = disparity.device
        keep = torch.ones_like(disparity, dtype=torch.bool)
        for direction, sel in ((1.0, ~right), (-1.0, right)):
            idx = sel.nonzero(as_tuple=True)[0].to(dev)
            keep[idx] = occlusion_mask(disparity[idx], direction, **kw)
        return keep

    # -- the step -------------------------------------------------------------------------------------------

    def forward(self, batch: dict, step: int) -> StepOutput:
        """Loss of one training step.

        Args:
            batch: dict with ``left``, ``right`` float32 [B, 3, h, w] in [0, 1] (real crops, untouched),
                optionally ``left_wide``/``right_wide`` [B, 3, h, w + margin] (wide generation) and ``color``
                [B, 2, 2] (colour-augmentation factors for the network inputs).
            step: global 0-based step (lambda ramp, real-pairs warm-up, branch coin).
        """
        for key in ("left", "right"):
            if key not in batch:
                raise KeyError(f"batch has no '{key}' (keys: {sorted(batch)})")
        left, rgt = batch["left"], batch["right"]
        if left.dim() != 4 or left.shape != rgt.shape or left.shape[1] != 3:
            raise ValueError(f"batch 'left'/'right' must be [B, 3, h, w] of one shape, got {tuple(left.shape)}, {tuple(rgt.shape)}")
        b, _, h, w = left.shape
        dev = left.device
        lc = self.loss_cfg

        right = self.choose_branches(b, step)
        pseudo_mask = self.uses_pseudo(right, step)
        r_dev = right.to(dev)
        first = _where_b(r_dev, rgt, left)  # reference view (real)
        other = _where_b(r_dev, left, rgt)  # feedback view (real)

        pseudo, _hole = self.generate(batch, right, pseudo_mask)
        second = other if pseudo is None else _where_b(pseudo_mask.to(dev), pseudo.to(left.dtype), other)

        in0, in1 = first, second
        if "color" in batch:
            from .data.augment import apply_color

            color = batch["color"]
            in0, in1 = apply_color(first, color[:, 0]), apply_color(second, color[:, 1])

        with self._autocast(dev):
            outs = _as_list(self.model(in0, in1))
        outs = [o.float() for o in outs]
        weights = lc.output_weights if lc.output_weights is not None else [1.0] * len(outs)
        if len(weights) != len(outs):
            raise ValueError(f"loss.output_weights has {len(weights)} entries but the model returned {len(outs)} outputs")

        sign = torch.where(r_dev, 1.0, -1.0).to(torch.float32)  # R: sample the left view at x + D
        keep_occ = self.occlusion(outs[-1].detach(), right) if self.fw.occlusion_mask else None

        ref_loss, oth_loss = first.float(), other.float()
        if lc.loss_images == "imagenet":
            ref_loss, oth_loss = losses.imagenet_normalize(ref_loss), losses.imagenet_normalize(oth_loss)
        lam = losses.smoothness_weight(step, lc.smooth_start, lc.smooth_end, lc.smooth_ramp_steps, lc.smooth_ramp)

        total = torch.zeros((), device=dev, dtype=torch.float32)
        for wk, d in zip(weights, outs):
            warped, inside = losses.warp(oth_loss, d, sign)
            pe = losses.photometric_error(ref_loss, warped, lc.alpha)
            keep = keep_occ
            if lc.out_of_image == "exclude":
                keep = inside if keep is None else keep & inside
            else:  # the authors' code: out-of-image samples are counted but pass no gradient
                pe = torch.where(inside, pe, pe.detach())
            lp = losses.masked_mean(pe, keep, lc.mask_denominator)
            ls = losses.smoothness_loss(d, first.float())
            total = total + float(wk) * (lp + lam * ls)

        final_keep = keep if keep is not None else torch.ones_like(inside)
        stats = {
            "loss": total.detach(),
            "photometric": lp.detach(),
            "smoothness": ls.detach(),
            "lambda": torch.tensor(lam),
            "keep_fraction": final_keep.float().mean().detach(),
            "right_fraction": right.float().mean(),
            "pseudo_fraction": pseudo_mask.float().mean(),
        }
        visuals = {
            "reference": first[0].detach(),
            "second_input": second[0].detach(),
            "keep": final_keep[0].detach(),
            "disparity": outs[-1][0].detach(),
        }
        return StepOutput(loss=total, stats=stats, visuals=visuals, branch_right=right)
