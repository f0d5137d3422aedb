"""``gmstereo``: GMStereo from "Unifying Flow, Stereo and Depth Estimation" (Xu et al., TPAMI 2023).

Written from the paper; module names follow the authors' public release (``backbone.layer1.0.conv1``,
``transformer.layers.0.cross_attn_ffn.mlp.0``, ``refine.gru.convz1`` ...) so that its checkpoints are meant
to load with :func:`pseudostereo.models.load_weights` (not verified against a released file here).

Pipeline for one scale (1/8, and for the 2-scale variant then 1/4):

1. A residual CNN (instance norm, 64-96-128 channels) gives 128-channel features; with two scales the
   last stage keeps 1/4 and a weight-shared "trident" 3x3 conv gives 1/4 and 1/8 features.
2. Sine position encoding (per attention window), then a transformer of 6 blocks, each self-attention
   (full 2-D, or split into ``attn_splits`` x ``attn_splits`` windows shifted on odd blocks) and 1-D cross
   attention along the image row (the epipolar line), with an FFN. Both views are updated symmetrically.
3. Matching: global 1-D correlation with softmax over the candidates left of each pixel (first scale), or a
   local window of ``2 * corr_radius + 1`` candidates around the current disparity (second scale, the
   right features warped by it) giving a residual.
4. Propagation: self-attention on the left features spreads the disparity (globally, or over a
   ``(2 prop_radius + 1)^2`` neighbourhood).
5. Upsampling by a learned convex combination (RAFT style), or, with ``num_refine > 0``, local regression
   refinement: a ConvGRU update block fed with a 9x9 local correlation around the current disparity, whose
   mask head also does the convex upsampling.

Train mode returns every supervised prediction (bilinear upsamplings of the intermediate disparities,
then the final one(s)), all at full resolution; eval returns the final one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from torch.utils.checkpoint import checkpoint

from .layers import StereoModel, convex_upsample, warp_right_to_left
from .registry import register_model

__all__ = ["GMStereoConfig", "GMStereo", "gmstereo_scale1", "gmstereo_scale2", "gmstereo_scale2_regrefine3"]


@dataclass
class GMStereoConfig:
    num_scales: int = 1  #: 1 (1/8 only) or 2 (1/8 then 1/4)
    feature_channels: int = 128
    num_transformer_layers: int = 6
    ffn_dim_expansion: int = 4
    upsample_factor: int = 8  #: resolution of the finest scale: 8 (1/8) or 4 (1/4)
    attn_splits: tuple[int, ...] = (1,)  #: windows per side of the self-attention, per scale
    corr_radius: tuple[int, ...] = (-1,)  #: -1 = global matching, else local radius, per scale
    prop_radius: tuple[int, ...] = (-1,)  #: -1 = global propagation, else local radius, per scale
    num_refine: int = 0  #: local regression refinement iterations (0 = convex upsampling only)
    grad_checkpoint: bool = False  #: recompute each transformer block in backward (less memory, slower)
    max_disp: int = 400  #: global matching only considers disparities up to this (pixels, input resolution)

    def __post_init__(self) -> None:
        if self.num_scales not in (1, 2):
            raise ValueError(f"num_scales must be 1 or 2, got {self.num_scales}")
        for name in ("attn_splits", "corr_radius", "prop_radius"):
            value = tuple(getattr(self, name))
            if len(value) != self.num_scales:
                raise ValueError(f"{name} needs one entry per scale ({self.num_scales}), got {value}")
            setattr(self, name, value)
        if self.upsample_factor * 2 ** (self.num_scales - 1) != 8:
            raise ValueError(
                f"upsample_factor {self.upsample_factor} with num_scales {self.num_scales}: the coarsest scale must be 1/8"
            )
        if self.num_refine < 0:
            raise ValueError(f"num_refine must be >= 0, got {self.num_refine}")


# ------------------------------------------------------------------------------------------------
# CNN backbone
# ------------------------------------------------------------------------------------------------
class _ResidualBlock(nn.Module):
    def __init__(self, cin, cout, stride=1):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.norm1, self.norm2 = nn.InstanceNorm2d(cout), nn.InstanceNorm2d(cout)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride), nn.InstanceNorm2d(cout))

    def forward(self, x):
        y = F.relu(self.norm1(self.conv1(x)))
        y = F.relu(self.norm2(self.conv2(y)))
        return F.relu((x if self.downsample is None else self.downsample(x)) + y)


class _TridentConv(nn.Module):
    """One 3x3 conv applied with several strides (weights shared): multi-scale outputs of one input."""

    def __init__(self, channels, strides):
        super().__init__()
        self.strides = strides
        self.weight = nn.Parameter(torch.empty(channels, channels, 3, 3))
        self.bias = nn.Parameter(torch.zeros(channels))
        nn.init.kaiming_uniform_(self.weight, a=1)

    def forward(self, x):
        return [F.conv2d(x, self.weight, self.bias, s, 1) for s in self.strides]


class _CNNEncoder(nn.Module):
    """[N, 3, H, W] -> list of [N, C, H/s, W/s], coarsest first (s = 8, then 4 with two scales)."""

    def __init__(self, out_ch, num_scales):
        super().__init__()
        dims = (64, 96, 128)
        self.conv1 = nn.Conv2d(3, dims[0], 7, 2, 3, bias=False)
        self.norm1 = nn.InstanceNorm2d(dims[0])
        self.layer1 = nn.Sequential(_ResidualBlock(dims[0], dims[0]), _ResidualBlock(dims[0], dims[0]))
        self.layer2 = nn.Sequential(_ResidualBlock(dims[0], dims[1], 2), _ResidualBlock(dims[1], dims[1]))
        s3 = 2 if num_scales == 1 else 1
        self.layer3 = nn.Sequential(_ResidualBlock(dims[1], dims[2], s3), _ResidualBlock(dims[2], dims[2]))
        self.conv2 = nn.Conv2d(dims[2], out_ch, 1)
        self.trident_conv = _TridentConv(out_ch, (2, 1)) if num_scales == 2 else None
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x):
        x = self.conv2(self.layer3(self.layer2(self.layer1(F.relu(self.norm1(self.conv1(x)))))))
        return [x] if self.trident_conv is None else self.trident_conv(x)


# ------------------------------------------------------------------------------------------------
# attention
# ------------------------------------------------------------------------------------------------
def sine_position(h: int, w: int, channels: int, device, dtype) -> torch.Tensor:
    """DETR-style normalised sine position encoding, [1, channels, h, w] (half for y, half for x)."""
    npf = channels // 2
    y = torch.arange(1, h + 1, device=device, dtype=torch.float32).view(h, 1).expand(h, w)
    x = torch.arange(1, w + 1, device=device, dtype=torch.float32).view(1, w).expand(h, w)
    eps, scale = 1e-6, 2 * math.pi
    y = y / (h + eps) * scale
    x = x / (w + eps) * scale
    dim_t = 10000 ** (2 * (torch.arange(npf, device=device, dtype=torch.float32) // 2) / npf)
    px, py = x[..., None] / dim_t, y[..., None] / dim_t
    px = torch.stack((px[..., 0::2].sin(), px[..., 1::2].cos()), dim=3).flatten(2)
    py = torch.stack((py[..., 0::2].sin(), py[..., 1::2].cos()), dim=3).flatten(2)
    return torch.cat((py, px), dim=2).permute(2, 0, 1)[None].to(dtype)


def add_position(f0, f1, splits, channels):
    """Add the position encoding, computed per window when the attention is split into windows."""
    b, c, h, w = f0.shape
    if splits > 1:
        pos = sine_position(h // splits, w // splits, channels, f0.device, f0.dtype).repeat(1, 1, splits, splits)
    else:
        pos = sine_position(h, w, channels, f0.device, f0.dtype)
    return f0 + pos, f1 + pos


def _windows(x, h, w, s):
    """[N, H*W, C] -> [N*s*s, (H/s)*(W/s), C]."""
    n, _, c = x.shape
    x = x.view(n, s, h // s, s, w // s, c).permute(0, 1, 3, 2, 4, 5)
    return x.reshape(n * s * s, (h // s) * (w // s), c)


def _unwindows(x, n, h, w, s):
    c = x.shape[-1]
    x = x.view(n, s, s, h // s, w // s, c).permute(0, 1, 3, 2, 4, 5)
    return x.reshape(n, h * w, c)


def shift_window_mask(h, w, s, device) -> torch.Tensor:
    """Additive mask [s*s, L, L] (L = window area) blocking attention across the regions a cyclic shift
    by half a window brings together (0 inside a region, -100 across)."""
    wh, ww = h // s, w // s
    sh, sw = wh // 2, ww // 2
    labels = torch.zeros(1, h, w, 1, device=device)
    cnt = 0
    for ys in (slice(0, -wh), slice(-wh, -sh), slice(-sh, None)):
        for xs in (slice(0, -ww), slice(-ww, -sw), slice(-sw, None)):
            labels[:, ys, xs, :] = cnt
            cnt += 1
    lab = _windows(labels.view(1, h * w, 1), h, w, s)[..., 0]  # [s*s, L]
    return (lab[:, None, :] != lab[:, :, None]).float() * -100.0


def attention(q, k, v, mask=None):
    """Single-head softmax(q k^T / sqrt(C) + mask) v; q [N, L, C], k, v [N, S, C], mask [N, L, S] additive.

    Uses ``scaled_dot_product_attention`` so fused kernels (no stored probabilities) run where available.
    """
    if mask is not None:
        mask = mask.to(q.dtype)
    return F.scaled_dot_product_attention(q, k, v, attn_mask=mask)


class _TransformerLayer(nn.Module):
    def __init__(self, d, no_ffn, expansion):
        super().__init__()
        self.q_proj = nn.Linear(d, d, bias=False)
        self.k_proj = nn.Linear(d, d, bias=False)
        self.v_proj = nn.Linear(d, d, bias=False)
        self.merge = nn.Linear(d, d, bias=False)
        self.norm1 = nn.LayerNorm(d)
        self.no_ffn = no_ffn
        if not no_ffn:
            self.mlp = nn.Sequential(nn.Linear(2 * d, 2 * d * expansion, bias=False), nn.GELU(),
                                     nn.Linear(2 * d * expansion, d, bias=False))
            self.norm2 = nn.LayerNorm(d)

    def forward(self, source, target, h, w, is_self, splits, shift, mask):
        """source, target: [N, H*W, C] tokens of the updated view and the attended view."""
        q, k, v = self.q_proj(source), self.k_proj(target), self.v_proj(target)
        n, _, c = q.shape
        if is_self and splits > 1:
            if shift:
                sh, sw = h // splits // 2, w // splits // 2
                q, k, v = (t.view(n, h, w, c).roll((-sh, -sw), (1, 2)).reshape(n, h * w, c) for t in (q, k, v))
            msg = attention(_windows(q, h, w, splits), _windows(k, h, w, splits), _windows(v, h, w, splits),
                            mask.repeat(n, 1, 1) if shift else None)
            msg = _unwindows(msg, n, h, w, splits)
            if shift:
                msg = msg.view(n, h, w, c).roll((sh, sw), (1, 2)).reshape(n, h * w, c)
        elif is_self:
            msg = attention(q, k, v)
        else:  # 1-D cross attention along each row
            msg = attention(q.view(n * h, w, c), k.view(n * h, w, c), v.view(n * h, w, c)).view(n, h * w, c)
        msg = self.norm1(self.merge(msg))
        if not self.no_ffn:
            msg = self.norm2(self.mlp(torch.cat((source, msg), dim=-1)))
        return source + msg


class _TransformerBlock(nn.Module):
    def __init__(self, d, expansion):
        super().__init__()
        self.self_attn = _TransformerLayer(d, True, expansion)
        self.cross_attn_ffn = _TransformerLayer(d, False, expansion)

    def forward(self, source, target, h, w, splits, shift, mask):
        source = self.self_attn(source, source, h, w, True, splits, shift, mask)
        return self.cross_attn_ffn(source, target, h, w, False, splits, shift, mask)


class _FeatureTransformer(nn.Module):
    def __init__(self, layers, d, expansion, grad_checkpoint=False):
        super().__init__()
        self.grad_checkpoint = grad_checkpoint
        self.layers = nn.ModuleList([_TransformerBlock(d, expansion) for _ in range(layers)])
        for p in self.parameters():
            if p.dim() > 1:
                nn.init.xavier_uniform_(p)

    def forward(self, f0, f1, splits):
        b, c, h, w = f0.shape
        mask = shift_window_mask(h, w, splits, f0.device).to(f0.dtype) if splits > 1 else None
        x0 = torch.cat((f0, f1), 0).flatten(2).transpose(1, 2)  # both views updated in one batch
        for i, layer in enumerate(self.layers):
            x1 = torch.cat(x0.chunk(2, 0)[::-1], 0)
            args = (x0, x1, h, w, splits, splits > 1 and i % 2 == 1, mask)
            if self.grad_checkpoint and self.training and torch.is_grad_enabled():
                x0 = checkpoint(layer, *args, use_reentrant=False)
            else:
                x0 = layer(*args)
        out = x0.transpose(1, 2).reshape(2 * b, c, h, w)
        return out[:b], out[b:]


class _SelfAttnPropagation(nn.Module):
    """Propagate a disparity map [B, 1, h, w] with self-attention on the (left) features [B, C, h, w]."""

    def __init__(self, c):
        super().__init__()
        self.q_proj = nn.Linear(c, c)
        self.k_proj = nn.Linear(c, c)
        for p in self.parameters():
            if p.dim() > 1:
                nn.init.xavier_uniform_(p)

    def forward(self, feat, disp, radius):
        # float32 throughout: the output is a disparity, bf16 would quantise it to ~1/256 of its value
        with torch.autocast(feat.device.type, enabled=False):
            return self._forward(feat.float(), disp.float(), radius)

    def _forward(self, feat, disp, radius):
        b, c, h, w = feat.shape
        tokens = feat.flatten(2).transpose(1, 2)  # [B, hw, C]
        q = self.q_proj(tokens)
        if radius < 0:
            k = self.k_proj(tokens)
            out = attention(q, k, disp.flatten(2).transpose(1, 2))  # [B, hw, 1]
            return out.transpose(1, 2).view(b, 1, h, w)
        k = self.k_proj(tokens).transpose(1, 2).reshape(b, c, h, w)
        size = 2 * radius + 1
        k_win = F.unfold(k, size, padding=radius).view(b, c, size * size, h * w)  # [B, C, K, hw]
        d_win = F.unfold(disp, size, padding=radius).view(b, 1, size * size, h * w)
        scores = torch.einsum("bnc,bckn->bnk", q, k_win) / math.sqrt(c)  # [B, hw, K]
        prob = torch.softmax(scores, dim=-1)
        out = torch.einsum("bnk,bkn->bn", prob, d_win[:, 0])
        return out.view(b, 1, h, w)


# ------------------------------------------------------------------------------------------------
# matching
# ------------------------------------------------------------------------------------------------
def global_matching(f0, f1, max_disp: float):
    """Softmax over the candidates ``x0 - max_disp <= x1 <= x0`` on the same row (``max_disp`` in pixels at
    this resolution): disparity [B, 1, h, w] (pixels at this resolution)."""
    b, c, h, w = f0.shape
    with torch.autocast(f0.device.type, enabled=False):  # scores in float32: bf16 would blur the softmax
        a = f0.float().permute(0, 2, 3, 1)  # [B, h, w, C]
        bt = f1.float().permute(0, 2, 1, 3)  # [B, h, C, w]
        corr = (a @ bt) / math.sqrt(c)  # [B, h, w0, w1]
    x = torch.arange(w, device=f0.device)
    d = x.view(w, 1) - x.view(1, w)  # candidate disparity x0 - x1
    invalid = (d < 0) | (d > max_disp)
    corr = corr.float().masked_fill(invalid, float("-inf"))
    prob = torch.softmax(corr, dim=-1)
    xs = torch.arange(w, device=f0.device, dtype=prob.dtype)
    match = prob @ xs  # expected x1, [B, h, w]
    return (xs - match).clamp(min=0).unsqueeze(1)


def local_matching(f0, f1_warped, radius):
    """Residual disparity from 2R+1 candidates around the current one (right features already warped)."""
    b, c, h, w = f0.shape
    size = 2 * radius + 1
    f0 = f0.float()
    padded = F.pad(f1_warped.float(), (radius, radius))
    # candidate j samples the warped right features at x + (j - R), i.e. a disparity change of (R - j)
    corr = torch.stack([(f0 * padded[..., j: j + w]).sum(1) for j in range(size)], dim=1) / math.sqrt(c)
    prob = torch.softmax(corr.float(), dim=1)
    offsets = (radius - torch.arange(size, device=f0.device, dtype=prob.dtype)).view(1, size, 1, 1)
    return (prob * offsets).sum(1, keepdim=True)


def local_correlation_2d(f0, f1_warped, radius):
    """[B, (2R+1)^2, h, w] correlation of f0 with the warped right features in a (2R+1)^2 window."""
    b, c, h, w = f0.shape
    f0 = f0.float()
    padded = F.pad(f1_warped.float(), (radius, radius, radius, radius))
    size = 2 * radius + 1
    out = [(f0 * padded[:, :, dy: dy + h, dx: dx + w]).sum(1) for dy in range(size) for dx in range(size)]
    return torch.stack(out, dim=1) / math.sqrt(c)


# ------------------------------------------------------------------------------------------------
# local regression refinement (ConvGRU update block)
# ------------------------------------------------------------------------------------------------
class _MotionEncoder(nn.Module):
    def __init__(self, corr_ch, disp_dim=1):
        super().__init__()
        self.convc1 = nn.Conv2d(corr_ch, 256, 1)
        self.convc2 = nn.Conv2d(256, 192, 3, padding=1)
        self.convf1 = nn.Conv2d(disp_dim, 128, 7, padding=3)
        self.convf2 = nn.Conv2d(128, 64, 3, padding=1)
        self.conv = nn.Conv2d(64 + 192, 128 - disp_dim, 3, padding=1)

    def forward(self, disp, corr):
        c = F.relu(self.convc2(F.relu(self.convc1(corr))))
        f = F.relu(self.convf2(F.relu(self.convf1(disp))))
        return torch.cat((F.relu(self.conv(torch.cat((c, f), 1))), disp), 1)


class _SepConvGRU(nn.Module):
    """ConvGRU with separable (1x5 then 5x1) gates."""

    def __init__(self, hidden=128, inp=256):
        super().__init__()
        for suffix, k, p in (("1", (1, 5), (0, 2)), ("2", (5, 1), (2, 0))):
            for gate in "zrq":
                self.add_module(f"conv{gate}{suffix}", nn.Conv2d(hidden + inp, hidden, k, padding=p))

    def forward(self, h, x):
        for suffix in "12":
            hx = torch.cat((h, x), 1)
            z = torch.sigmoid(getattr(self, f"convz{suffix}")(hx))
            r = torch.sigmoid(getattr(self, f"convr{suffix}")(hx))
            q = torch.tanh(getattr(self, f"convq{suffix}")(torch.cat((r * h, x), 1)))
            h = (1 - z) * h + z * q
        return h


class _FlowHead(nn.Module):
    def __init__(self, cin=128, hidden=256, out=1):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, hidden, 3, padding=1)
        self.conv2 = nn.Conv2d(hidden, out, 3, padding=1)

    def forward(self, x):
        return self.conv2(F.relu(self.conv1(x)))


class _UpdateBlock(nn.Module):
    def __init__(self, corr_ch, factor):
        super().__init__()
        self.encoder = _MotionEncoder(corr_ch)
        self.gru = _SepConvGRU(128, 128 + 128)
        self.flow_head = _FlowHead(128, 256, 1)
        self.mask = nn.Sequential(nn.Conv2d(128, 256, 3, padding=1), nn.ReLU(inplace=True),
                                  nn.Conv2d(256, factor ** 2 * 9, 1))

    def forward(self, net, inp, corr, disp):
        motion = self.encoder(disp, corr)
        net = self.gru(net, torch.cat((inp, motion), 1))
        return net, 0.25 * self.mask(net), self.flow_head(net)


# ------------------------------------------------------------------------------------------------
class GMStereo(StereoModel):
    def __init__(self, config: GMStereoConfig | None = None):
        super().__init__()
        cfg = self.config = config or GMStereoConfig()
        self.max_disp = cfg.max_disp
        # scale s has features at 1/r (r = 8, then 4); its attention windows split each side in attn_splits[s]
        ratios = [cfg.upsample_factor * 2 ** (cfg.num_scales - 1 - i) for i in range(cfg.num_scales)]
        self.size_multiple = max(16, *(r * k for r, k in zip(ratios, cfg.attn_splits)))
        c = cfg.feature_channels
        self.backbone = _CNNEncoder(c, cfg.num_scales)
        self.transformer = _FeatureTransformer(cfg.num_transformer_layers, c, cfg.ffn_dim_expansion, cfg.grad_checkpoint)
        self.feature_flow_attn = _SelfAttnPropagation(c)
        if cfg.num_refine == 0:
            self.upsampler = nn.Sequential(nn.Conv2d(2 + c, 256, 3, 1, 1), nn.ReLU(inplace=True),
                                           nn.Conv2d(256, cfg.upsample_factor ** 2 * 9, 1))
        else:
            self.refine_proj = nn.Conv2d(c, 256, 1)
            self.refine = _UpdateBlock((2 * 4 + 1) ** 2, cfg.upsample_factor)

    @staticmethod
    def _bilinear_up(disp, factor):
        return F.interpolate(disp, scale_factor=factor, mode="bilinear", align_corners=True) * factor

    def predict(self, left, right):
        cfg = self.config
        b = left.shape[0]
        feats = self.backbone(torch.cat((left, right), 0))  # coarsest first
        preds: list[torch.Tensor] = []
        disp = None
        for s in range(cfg.num_scales):
            f0, f1 = feats[s][:b], feats[s][b:]
            f0_ori, f1_ori = f0, f1
            factor = cfg.upsample_factor * 2 ** (cfg.num_scales - 1 - s)
            if disp is not None:
                disp = (F.interpolate(disp, scale_factor=2, mode="bilinear", align_corners=True) * 2).detach()
                f1 = warp_right_to_left(f1, disp)
            f0, f1 = add_position(f0, f1, cfg.attn_splits[s], cfg.feature_channels)
            f0, f1 = self.transformer(f0, f1, cfg.attn_splits[s])
            if cfg.corr_radius[s] < 0:
                match = global_matching(f0, f1, cfg.max_disp / factor)
            else:
                match = local_matching(f0, f1, cfg.corr_radius[s])
            disp = match if disp is None else disp + match
            disp = disp.clamp(min=0)
            if self.training:
                preds.append(self._bilinear_up(disp, factor))
            disp = self.feature_flow_attn(f0, disp.detach(), cfg.prop_radius[s])
            last = s == cfg.num_scales - 1
            if self.training and (not last or cfg.num_refine > 0):
                preds.append(self._bilinear_up(disp, factor))
            if last and cfg.num_refine == 0:
                mask = self.upsampler(torch.cat((disp, torch.zeros_like(disp), f0), 1))
                preds.append(convex_upsample(disp, mask, factor))
            elif last:
                for it in range(cfg.num_refine):
                    disp = disp.detach()
                    corr = local_correlation_2d(f0_ori, warp_right_to_left(f1_ori, disp), 4)
                    net, inp = self.refine_proj(f0).chunk(2, dim=1)
                    _net, mask, delta = self.refine(torch.tanh(net), torch.relu(inp), corr, disp)
                    disp = (disp + delta).clamp(min=0)
                    if self.training or it == cfg.num_refine - 1:
                        preds.append(convex_upsample(disp, mask, factor))
        return preds


@register_model
def gmstereo_scale1(**kwargs) -> GMStereo:
    """GMStereo, one scale (1/8), global matching and propagation, convex upsampling x8."""
    return GMStereo(GMStereoConfig(**kwargs))


@register_model
def gmstereo_scale2(**kwargs) -> GMStereo:
    """GMStereo, two scales (1/8 global, 1/4 local radius 4), convex upsampling x4."""
    base = dict(num_scales=2, upsample_factor=4, attn_splits=(2, 8), corr_radius=(-1, 4), prop_radius=(-1, 1))
    return GMStereo(GMStereoConfig(**{**base, **kwargs}))


@register_model
def gmstereo_scale2_regrefine3(**kwargs) -> GMStereo:
    """GMStereo, two scales plus 3 local regression refinements (the paper's strongest stereo variant)."""
    base = dict(num_scales=2, upsample_factor=4, attn_splits=(2, 8), corr_radius=(-1, 4), prop_radius=(-1, 1),
                num_refine=3)
    return GMStereo(GMStereoConfig(**{**base, **kwargs}))
