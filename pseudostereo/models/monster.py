"""``monster``: MonSter (Cheng et al., CVPR 2025), monocular depth married to stereo matching.

Written from the paper, at a size that trains from scratch (the paper's default, and the only option here:
pretrained Depth-Anything-V2 weights cannot be downloaded; a local file can be loaded, see below).

* **Monocular branch**: a ViT encoder (14 px patches) with a DPT head (Depth-Anything-V2 layout, see
  :mod:`pseudostereo.models.vit`) predicts a relative inverse depth of the left view; its fused features
  of both views also enter the stereo features.
* **Stereo branch** (IGEV-Stereo style): CNN + mono features at 1/4, a group-wise correlation volume
  over ``max_disp / 4`` candidates regularised by a small 3-D hourglass with feature-guided excitation into
  a geometry encoding volume (GEV); soft-argmin of the GEV gives the initial disparity; ``iters`` ConvGRU
  updates look up the GEV and the correlation (two disparity levels, radius 4) around the current estimate.
* **Mutual refinement** (``mutual_iters`` rounds): the mono inverse depth is aligned to the stereo
  disparity by a per-image least-squares scale and shift; *stereo-guided alignment* (SGA), a ConvGRU that
  reads the GEV at the mono disparity, corrects the aligned mono disparity; *mono-guided refinement*
  (MGR), a ConvGRU that reads the GEV at the stereo disparity plus the refined mono disparity and their
  difference, corrects the stereo disparity.
* Convex upsampling (x4) of every stereo estimate.

Train mode returns [initial (bilinear x4), each stereo iteration, each MGR round] at full resolution,
last = final; eval returns the final one.

Variants: ``monster`` (encoder ``small``, from scratch) and ``monster_vits`` (Depth-Anything-V2 ViT-S
layout, to load ``depth_anything_v2_vits.pth``); ``encoder="vitb"`` / ``"vitl"`` build the larger
layouts. :meth:`MonSter.load_depth_anything` loads a local Depth-Anything-V2 file into the mono branch.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from .layers import ResBlock, StereoModel, conv_bn, conv_bn_3d, convex_upsample, group_correlation, soft_argmin
from .registry import register_model
from .vit import ENCODER_CONFIGS, PATCH, DPTHead, ViTEncoder, remap_depth_anything_v2

__all__ = ["MonSterConfig", "MonSter", "monster", "monster_vits"]


@dataclass
class MonSterConfig:
    encoder: str = "small"  #: mono ViT layout: small (from scratch) | vits | vitb | vitl (Depth-Anything-V2)
    max_disp: int = 192  #: disparity candidates of the GEV (pixels, input resolution); multiple of 16
    iters: int = 8  #: stereo ConvGRU iterations before the mutual refinement
    mutual_iters: int = 2  #: rounds of SGA + MGR
    feat_ch: int = 96  #: matching feature channels at 1/4 (divisible by groups)
    groups: int = 8  #: groups of the correlation volume (also the GEV channels)
    hidden: int = 64  #: ConvGRU hidden channels
    radius: int = 4  #: lookup radius (candidates per level: 2 r + 1)
    levels: int = 2  #: disparity pyramid levels of the lookup

    def __post_init__(self) -> None:
        if self.encoder not in ENCODER_CONFIGS:
            raise ValueError(f"encoder must be one of {sorted(ENCODER_CONFIGS)}, got {self.encoder!r}")
        if self.max_disp < 16 or self.max_disp % 16:
            raise ValueError(f"max_disp must be a positive multiple of 16, got {self.max_disp}")
        if self.iters < 1 or self.mutual_iters < 0:
            raise ValueError(f"iters must be >= 1 and mutual_iters >= 0, got {self.iters}, {self.mutual_iters}")
        if self.feat_ch % self.groups:
            raise ValueError(f"feat_ch {self.feat_ch} must be divisible by groups {self.groups}")


# ------------------------------------------------------------------------------------------------
# geometry encoding volume
# ------------------------------------------------------------------------------------------------
class _Excite(nn.Module):
    """Feature-guided excitation: cost [B, C, D, h, w] * sigmoid(conv(left features)) broadcast over D."""

    def __init__(self, cost_ch, feat_ch):
        super().__init__()
        self.att = nn.Sequential(conv_bn(feat_ch, feat_ch // 2, 1), nn.Conv2d(feat_ch // 2, cost_ch, 1))

    def forward(self, cost, feat):
        return cost * torch.sigmoid(self.att(feat)).unsqueeze(2)


class _GEVNet(nn.Module):
    """3-D hourglass over the group-wise correlation: [B, G, D, h, w] -> GEV [B, G, D, h, w] and logits."""

    def __init__(self, g, feat_ch):
        super().__init__()
        c = 2 * g
        self.stem = nn.Sequential(conv_bn_3d(g, c), conv_bn_3d(c, c))
        self.down1 = nn.Sequential(conv_bn_3d(c, 2 * c, stride=2), conv_bn_3d(2 * c, 2 * c))
        self.down2 = nn.Sequential(conv_bn_3d(2 * c, 3 * c, stride=2), conv_bn_3d(3 * c, 3 * c))
        self.up1 = nn.Sequential(nn.ConvTranspose3d(3 * c, 2 * c, 4, 2, 1, bias=False), nn.BatchNorm3d(2 * c), nn.ReLU(inplace=True))
        self.up0 = nn.Sequential(nn.ConvTranspose3d(2 * c, c, 4, 2, 1, bias=False), nn.BatchNorm3d(c), nn.ReLU(inplace=True))
        self.excite = nn.ModuleList([_Excite(c, feat_ch), _Excite(2 * c, feat_ch), _Excite(3 * c, feat_ch),
                                     _Excite(2 * c, feat_ch), _Excite(c, feat_ch)])
        self.to_gev = nn.Conv3d(c, g, 3, 1, 1)
        self.classifier = nn.Conv3d(g, 1, 3, 1, 1, bias=False)

    def forward(self, vol, feat):
        f8 = F.avg_pool2d(feat, 2)
        f16 = F.avg_pool2d(f8, 2)
        x0 = self.excite[0](self.stem(vol), feat)
        x1 = self.excite[1](self.down1(x0), f8)
        x2 = self.excite[2](self.down2(x1), f16)
        y1 = self.excite[3](self.up1(x2) + x1, f8)
        y0 = self.excite[4](self.up0(y1) + x0, feat)
        gev = self.to_gev(y0)
        return gev, self.classifier(gev)[:, 0]  # logits [B, D, h, w]


def _lookup(volume: torch.Tensor, disp: torch.Tensor, radius: int) -> torch.Tensor:
    """Linear interpolation of ``volume`` [B, C, D, h, w] along D at ``disp + k``, k = -r..r.

    ``disp`` [B, 1, h, w] in candidate units of this level. Returns [B, C * (2r + 1), h, w]; candidates
    outside [0, D - 1] read 0.
    """
    b, c, d, h, w = volume.shape
    offs = torch.arange(-radius, radius + 1, device=disp.device, dtype=disp.dtype).view(1, -1, 1, 1)
    pos = disp + offs  # [B, K, h, w]
    lo = pos.floor()
    frac = (pos - lo).unsqueeze(1)
    out = 0
    for idx, wgt in ((lo, 1 - frac), (lo + 1, frac)):
        inside = ((idx >= 0) & (idx <= d - 1)).unsqueeze(1)
        i = idx.clamp(0, d - 1).long().unsqueeze(1).expand(b, c, -1, h, w)
        out = out + torch.gather(volume, 2, i) * (wgt * inside).to(volume.dtype)
    return out.reshape(b, c * (2 * radius + 1), h, w)


class _Lookup:
    """GEV + correlation pyramid (pooled along D) sampled around a disparity (1/4-resolution pixels)."""

    def __init__(self, gev, corr, levels, radius):
        vol = torch.cat((gev, corr), dim=1)
        self.pyramid = [vol]
        for _ in range(levels - 1):
            v = self.pyramid[-1]
            b, c, d, h, w = v.shape
            self.pyramid.append(F.avg_pool3d(v, (2, 1, 1), (2, 1, 1)) if d >= 2 else v)
        self.radius = radius

    def __call__(self, disp):
        return torch.cat([_lookup(v, disp / 2 ** i, self.radius) for i, v in enumerate(self.pyramid)], dim=1)


# ------------------------------------------------------------------------------------------------
# recurrent updates
# ------------------------------------------------------------------------------------------------
class _ConvGRU(nn.Module):
    def __init__(self, hidden, inp):
        super().__init__()
        self.convz = nn.Conv2d(hidden + inp, hidden, 3, padding=1)
        self.convr = nn.Conv2d(hidden + inp, hidden, 3, padding=1)
        self.convq = nn.Conv2d(hidden + inp, hidden, 3, padding=1)

    def forward(self, h, x, cz, cr, cq):
        hx = torch.cat((h, x), 1)
        z = torch.sigmoid(self.convz(hx) + cz)
        r = torch.sigmoid(self.convr(hx) + cr)
        q = torch.tanh(self.convq(torch.cat((r * h, x), 1)) + cq)
        return (1 - z) * h + z * q


class _Updater(nn.Module):
    """Motion encoder (lookups + disparity cues) -> ConvGRU -> disparity residual and upsampling mask.

    ``n_disp`` disparity-like cue maps enter besides the lookup features (the stereo disparity; for SGA / MGR
    also the other branch's disparity and the difference).
    """

    def __init__(self, corr_ch, n_disp, hidden, inp_ch, with_mask=True):
        super().__init__()
        self.convc1 = nn.Conv2d(corr_ch, 96, 1)
        self.convc2 = nn.Conv2d(96, 64, 3, padding=1)
        self.convd1 = nn.Conv2d(n_disp, 48, 7, padding=3)
        self.convd2 = nn.Conv2d(48, 32, 3, padding=1)
        self.conv = nn.Conv2d(96, 64 - n_disp, 3, padding=1)
        self.gru = _ConvGRU(hidden, 64 + inp_ch)
        self.head = nn.Sequential(nn.Conv2d(hidden, 96, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(96, 1, 3, padding=1))
        self.mask = None
        if with_mask:
            self.mask = nn.Sequential(nn.Conv2d(hidden, 96, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(96, 16 * 9, 1))

    def forward(self, h, inp, ctx_gates, corr, cues):
        c = F.relu(self.convc2(F.relu(self.convc1(corr))))
        d = F.relu(self.convd2(F.relu(self.convd1(cues))))
        motion = torch.cat((F.relu(self.conv(torch.cat((c, d), 1))), cues), 1)
        h = self.gru(h, torch.cat((inp, motion), 1), *ctx_gates)
        return h, self.head(h), (0.25 * self.mask(h) if self.mask is not None else None)


def align_scale_shift(mono: torch.Tensor, disp: torch.Tensor) -> torch.Tensor:
    """Per-image least-squares ``s * mono + t`` fitted to ``disp`` (both [B, 1, h, w]); ``disp`` is a target
    (no gradient flows into it). Returns the aligned mono disparity, clamped at 0."""
    b = mono.shape[0]
    m = mono.reshape(b, -1).float()
    d = disp.detach().reshape(b, -1).float()
    mm, dm = m.mean(1, keepdim=True), d.mean(1, keepdim=True)
    var = ((m - mm) ** 2).mean(1, keepdim=True)
    cov = ((m - mm) * (d - dm)).mean(1, keepdim=True)
    s = cov / (var + 1e-6)
    t = dm - s * mm
    return (s * m + t).view_as(mono).clamp(min=0)


# ------------------------------------------------------------------------------------------------
class MonSter(StereoModel):
    size_multiple = 16

    def __init__(self, config: MonSterConfig | None = None):
        super().__init__()
        cfg = self.config = config or MonSterConfig()
        self.max_disp = cfg.max_disp
        dim, depth, heads, dpt_feat, dpt_out, out_idx = ENCODER_CONFIGS[cfg.encoder]
        self.mono = nn.Module()
        self.mono.encoder = ViTEncoder(dim, depth, heads, out_idx)
        self.mono.head = DPTHead(dim, dpt_feat, dpt_out)
        # stereo features at 1/4: CNN + projected mono features
        self.cnn = nn.Sequential(conv_bn(3, 32, 3, 2), ResBlock(32, 32), conv_bn(32, 48, 3, 2), ResBlock(48, 48))
        self.mono_proj = conv_bn(dpt_feat, 48, 1)
        self.fuse = nn.Sequential(ResBlock(96, cfg.feat_ch), nn.Conv2d(cfg.feat_ch, cfg.feat_ch, 1))
        self.context = nn.Sequential(ResBlock(96, 96), nn.Conv2d(96, 2 * cfg.hidden + 3 * cfg.hidden, 3, padding=1))
        self.gev = _GEVNet(cfg.groups, cfg.feat_ch)
        corr_ch = cfg.levels * (2 * cfg.radius + 1) * (cfg.groups + 1)
        self.stereo_update = _Updater(corr_ch, 1, cfg.hidden, cfg.hidden)
        self.sga = _Updater(corr_ch, 3, cfg.hidden, cfg.hidden, with_mask=False)  # its output is never upsampled
        self.mgr = _Updater(corr_ch, 3, cfg.hidden, cfg.hidden)
        self.init_mask = nn.Sequential(nn.Conv2d(cfg.feat_ch, 96, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(96, 16 * 9, 1))

    # -- mono ---------------------------------------------------------------------------------------
    def run_mono(self, images: torch.Tensor):
        """ImageNet-normalised [N, 3, H, W] -> (inverse depth [N, 1, H, W] >= 0, features [N, F, ~H/1.75, ~W/1.75])."""
        h, w = images.shape[-2:]
        ph, pw = max(2, h // PATCH), max(2, w // PATCH)
        x = F.interpolate(images, size=(ph * PATCH, pw * PATCH), mode="bilinear", align_corners=False)
        depth, feats = self.mono.head(self.mono.encoder(x))
        return F.interpolate(depth, size=(h, w), mode="bilinear", align_corners=False), feats

    # -- weights -------------------------------------------------------------------------------------
    def remap_state_dict(self, state: dict) -> dict:
        """Used by :func:`load_weights`: a Depth-Anything-V2 file (``pretrained.*`` / ``depth_head.*`` keys)
        is translated into ``mono.encoder.*`` / ``mono.head.*``; other files pass unchanged."""
        if any(k.startswith("pretrained.") for k in state):
            return remap_depth_anything_v2(state, "mono.encoder.", "mono.head.", self.mono.encoder.pos_embed.shape)
        return state

    def load_depth_anything(self, path: str | os.PathLike) -> None:
        """Load a local Depth-Anything-V2 checkpoint (e.g. ``depth_anything_v2_vits.pth``) into the mono branch.

        The encoder layout must match (``encoder="vits"`` for a ViT-S file, ...). Every mono-branch tensor
        must be present in the file; the stereo branch is left as it is.
        """
        from .weights import load_weights

        report = load_weights(self, path, strict=False)
        missing_mono = [k for k in report["missing"] if k.startswith("mono.")]
        if missing_mono or report["unexpected"]:
            raise ValueError(
                f"{path} is not a Depth-Anything-V2 {self.config.encoder} checkpoint: missing {missing_mono[:6]}, "
                f"unexpected {report['unexpected'][:6]}"
            )

    # -- forward -------------------------------------------------------------------------------------
    def predict(self, left, right):
        cfg = self.config
        b = left.shape[0]
        both = torch.cat((left, right), 0)
        mono_depth, mono_feat = self.run_mono(both)
        mono_depth = mono_depth[:b]  # left view only
        cnn = self.cnn(both)
        h4, w4 = cnn.shape[-2:]
        mono4 = self.mono_proj(F.interpolate(mono_feat, size=(h4, w4), mode="bilinear", align_corners=False))
        x = torch.cat((cnn, mono4), 1)
        feats = self.fuse(x)
        fl, fr = feats[:b], feats[b:]
        ctx = self.context(x[:b])
        hdn = cfg.hidden
        net, inp = torch.tanh(ctx[:, :hdn]), F.relu(ctx[:, hdn: 2 * hdn])
        gates = torch.split(ctx[:, 2 * hdn:], hdn, dim=1)

        nd = cfg.max_disp // 4
        gwc = group_correlation(fl, fr, nd, cfg.groups)  # [B, G, D/4, h, w]
        gev, logits = self.gev(gwc, fl)
        lookup = _Lookup(gev, gwc.mean(1, keepdim=True), cfg.levels, cfg.radius)
        disp = soft_argmin(logits)  # [B, 1, h, w], 1/4-resolution pixels
        preds = [convex_upsample(disp, self.init_mask(fl).float(), 4)] if self.training else []

        mask = None
        for _ in range(cfg.iters):
            disp = disp.detach()
            net, delta, mask = self.stereo_update(net, inp, gates, lookup(disp), disp)
            disp = disp + delta
            if self.training:
                preds.append(convex_upsample(disp, mask.float(), 4))

        if cfg.mutual_iters:
            mono4d = F.interpolate(mono_depth, size=(h4, w4), mode="bilinear", align_corners=False)
            disp_m = align_scale_shift(mono4d, disp)
            net_m = net
            for _ in range(cfg.mutual_iters):
                disp = disp.detach()
                # SGA: correct the aligned mono disparity with the stereo geometry read at its own value
                cues_m = torch.cat((disp_m, disp, disp - disp_m), 1)
                net_m, delta_m, _ = self.sga(net_m, inp, gates, lookup(disp_m), cues_m)
                disp_m = (disp_m + delta_m).clamp(min=0)
                # MGR: correct the stereo disparity guided by the refined mono disparity
                cues_s = torch.cat((disp, disp_m, disp_m - disp), 1)
                net, delta, mask = self.mgr(net, inp, gates, lookup(disp), cues_s)
                disp = disp + delta
                if self.training:
                    preds.append(convex_upsample(disp, mask.float(), 4))
        if not self.training:
            preds.append(convex_upsample(disp, mask.float(), 4))
        return preds


@register_model
def monster(**kwargs) -> MonSter:
    """MonSter with the small from-scratch ViT (192-d, 8 blocks) mono branch."""
    return MonSter(MonSterConfig(**kwargs))


@register_model
def monster_vits(**kwargs) -> MonSter:
    """MonSter with a Depth-Anything-V2 ViT-S mono branch (load ``depth_anything_v2_vits.pth``)."""
    return MonSter(MonSterConfig(**{"encoder": "vits", **kwargs}))
