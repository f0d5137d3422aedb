"""ViT encoder and DPT head for MonSter's monocular branch (Depth-Anything-V2 layout).

The module names mirror the DINOv2 / Depth-Anything-V2 release (``blocks.0.attn.qkv``, ``ls1.gamma``,
``scratch.refinenet1.resConfUnit2.conv1`` ...) so :func:`remap_depth_anything_v2` only has to move prefixes,
drop the two unused tensors and resample the position embedding.
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

__all__ = ["ViTEncoder", "DPTHead", "ENCODER_CONFIGS", "remap_depth_anything_v2"]

#: encoder name -> (embed dim, depth, heads, DPT features, DPT out channels, intermediate block indices).
#: ``vits`` / ``vitb`` / ``vitl`` are Depth-Anything-V2's; ``small`` is this project's from-scratch default.
ENCODER_CONFIGS = {
    "small": (192, 8, 3, 64, (48, 96, 192, 192), (1, 3, 5, 7)),
    "vits": (384, 12, 6, 64, (48, 96, 192, 384), (2, 5, 8, 11)),
    "vitb": (768, 12, 12, 128, (96, 192, 384, 768), (2, 5, 8, 11)),
    "vitl": (1024, 24, 16, 256, (256, 512, 1024, 1024), (4, 11, 17, 23)),
}
PATCH = 14
BASE_GRID = 37  # Depth-Anything-V2 / DINOv2 position embeddings are stored for a 518 px (37 x 37) grid


class _PatchEmbed(nn.Module):
    def __init__(self, dim):
        super().__init__()
        self.proj = nn.Conv2d(3, dim, PATCH, PATCH)

    def forward(self, x):
        return self.proj(x).flatten(2).transpose(1, 2)  # [B, N, D]


class _Attention(nn.Module):
    def __init__(self, dim, heads):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x):
        b, n, d = x.shape
        q, k, v = self.qkv(x).view(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(q, k, v)
        return self.proj(out.transpose(1, 2).reshape(b, n, d))


class _LayerScale(nn.Module):
    def __init__(self, dim, init):
        super().__init__()
        self.gamma = nn.Parameter(torch.full((dim,), float(init)))

    def forward(self, x):
        return x * self.gamma


class _Mlp(nn.Module):
    def __init__(self, dim, hidden):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x):
        return self.fc2(F.gelu(self.fc1(x)))


class _Block(nn.Module):
    def __init__(self, dim, heads, ls_init):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = _Attention(dim, heads)
        self.ls1 = _LayerScale(dim, ls_init)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = _Mlp(dim, 4 * dim)
        self.ls2 = _LayerScale(dim, ls_init)

    def forward(self, x):
        x = x + self.ls1(self.attn(self.norm1(x)))
        return x + self.ls2(self.mlp(self.norm2(x)))


class ViTEncoder(nn.Module):
    """Plain ViT with 14 px patches and a class token.

    ``forward(x)``: x [B, 3, 14 * ph, 14 * pw] (ImageNet-normalised) -> four normalised intermediate token
    maps, each [B, D, ph, pw] (class token dropped), from the blocks ``out_indices``.
    """

    def __init__(self, dim, depth, heads, out_indices, ls_init=0.1):
        super().__init__()
        self.dim, self.out_indices = dim, tuple(out_indices)
        self.patch_embed = _PatchEmbed(dim)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + BASE_GRID * BASE_GRID, dim))
        self.blocks = nn.ModuleList([_Block(dim, heads, ls_init) for _ in range(depth)])
        self.norm = nn.LayerNorm(dim, eps=1e-6)
        nn.init.trunc_normal_(self.pos_embed, std=0.02)
        nn.init.normal_(self.cls_token, std=1e-6)
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.trunc_normal_(m.weight, std=0.02)
                nn.init.zeros_(m.bias)

    def _pos(self, ph, pw, dtype):
        cls_pos, grid = self.pos_embed[:, :1], self.pos_embed[:, 1:]
        g = int(math.isqrt(grid.shape[1]))
        grid = grid.reshape(1, g, g, self.dim).permute(0, 3, 1, 2)
        if (ph, pw) != (g, g):
            grid = F.interpolate(grid.float(), size=(ph, pw), mode="bicubic", align_corners=False)
        grid = grid.to(dtype).flatten(2).transpose(1, 2)
        return torch.cat((cls_pos.to(dtype), grid), dim=1)

    def forward(self, x):
        b, _, h, w = x.shape
        ph, pw = h // PATCH, w // PATCH
        tokens = self.patch_embed(x)
        tokens = torch.cat((self.cls_token.expand(b, -1, -1).to(tokens.dtype), tokens), dim=1)
        tokens = tokens + self._pos(ph, pw, tokens.dtype)
        outs = []
        for i, blk in enumerate(self.blocks):
            tokens = blk(tokens)
            if i in self.out_indices:
                outs.append(self.norm(tokens)[:, 1:].transpose(1, 2).reshape(b, self.dim, ph, pw))
        return outs


class _ResidualConvUnit(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.conv1 = nn.Conv2d(c, c, 3, 1, 1)
        self.conv2 = nn.Conv2d(c, c, 3, 1, 1)

    def forward(self, x):
        return self.conv2(F.relu(self.conv1(F.relu(x)))) + x


class _FusionBlock(nn.Module):
    """Adds the skip (through a residual unit), refines, upsamples x2 (or to ``size``), projects 1x1."""

    def __init__(self, c, with_skip=True):
        super().__init__()
        if with_skip:
            self.resConfUnit1 = _ResidualConvUnit(c)
        self.resConfUnit2 = _ResidualConvUnit(c)
        self.out_conv = nn.Conv2d(c, c, 1)

    def forward(self, x, skip=None, size=None):
        if skip is not None:
            x = x + self.resConfUnit1(skip)
        x = self.resConfUnit2(x)
        if size is None:
            x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=True)
        else:
            x = F.interpolate(x, size=size, mode="bilinear", align_corners=True)
        return self.out_conv(x)


class _Scratch(nn.Module):
    def __init__(self, out_channels, features):
        super().__init__()
        for i, c in enumerate(out_channels, start=1):
            self.add_module(f"layer{i}_rn", nn.Conv2d(c, features, 3, 1, 1, bias=False))
        self.refinenet1 = _FusionBlock(features)
        self.refinenet2 = _FusionBlock(features)
        self.refinenet3 = _FusionBlock(features)
        self.refinenet4 = _FusionBlock(features, with_skip=False)
        self.output_conv1 = nn.Conv2d(features, features // 2, 3, 1, 1)
        self.output_conv2 = nn.Sequential(
            nn.Conv2d(features // 2, 32, 3, 1, 1), nn.ReLU(inplace=True), nn.Conv2d(32, 1, 1), nn.ReLU(inplace=True)
        )


class DPTHead(nn.Module):
    """Dense prediction head: four token maps [B, D, ph, pw] -> relative inverse depth and features.

    Returns ``(depth, features)``: depth [B, 1, 14 ph, 14 pw] >= 0 (relative, larger = nearer, like a
    disparity up to scale and shift) and the finest fused features [B, features, 8 ph, 8 pw].
    """

    def __init__(self, dim, features, out_channels):
        super().__init__()
        self.projects = nn.ModuleList([nn.Conv2d(dim, c, 1) for c in out_channels])
        self.resize_layers = nn.ModuleList([
            nn.ConvTranspose2d(out_channels[0], out_channels[0], 4, 4),
            nn.ConvTranspose2d(out_channels[1], out_channels[1], 2, 2),
            nn.Identity(),
            nn.Conv2d(out_channels[3], out_channels[3], 3, 2, 1),
        ])
        self.scratch = _Scratch(out_channels, features)

    def forward(self, maps):
        ph, pw = maps[0].shape[-2:]
        layers = [rs(pj(x)) for x, pj, rs in zip(maps, self.projects, self.resize_layers)]
        s = self.scratch
        l1, l2, l3, l4 = (getattr(s, f"layer{i}_rn")(x) for i, x in enumerate(layers, start=1))
        p4 = s.refinenet4(l4, size=l3.shape[-2:])
        p3 = s.refinenet3(p4, l3, size=l2.shape[-2:])
        p2 = s.refinenet2(p3, l2, size=l1.shape[-2:])
        p1 = s.refinenet1(p2, l1)
        out = s.output_conv1(p1)
        out = F.interpolate(out, size=(ph * PATCH, pw * PATCH), mode="bilinear", align_corners=True)
        return s.output_conv2(out), p1


def remap_depth_anything_v2(state: dict, prefix_encoder: str, prefix_head: str, pos_embed_shape) -> dict:
    """Translate a Depth-Anything-V2 state dict (``pretrained.*`` encoder, ``depth_head.*`` head).

    Moves the prefixes, drops ``pretrained.mask_token`` (masked-image pre-training only) and the head's
    ``scratch.refinenet4.resConfUnit1.*`` (never used in the forward pass, so never trained), and resamples
    the position embedding bicubically to ``pos_embed_shape`` when the grid differs.
    """
    out = {}
    for k, v in state.items():
        if k == "pretrained.mask_token" or k.startswith("depth_head.scratch.refinenet4.resConfUnit1."):
            continue
        if k.startswith("pretrained."):
            k = prefix_encoder + k[len("pretrained."):]
        elif k.startswith("depth_head."):
            k = prefix_head + k[len("depth_head."):]
        else:
            raise ValueError(f"not a Depth-Anything-V2 key: {k!r} (expected 'pretrained.' or 'depth_head.')")
        if k == prefix_encoder + "pos_embed" and tuple(v.shape) != tuple(pos_embed_shape):
            g_in = int(math.isqrt(v.shape[1] - 1))
            g_out = int(math.isqrt(pos_embed_shape[1] - 1))
            if v.shape[2] != pos_embed_shape[2] or g_in * g_in != v.shape[1] - 1:
                raise ValueError(f"pos_embed of shape {tuple(v.shape)} cannot be resampled to {tuple(pos_embed_shape)}")
            grid = v[:, 1:].reshape(1, g_in, g_in, -1).permute(0, 3, 1, 2).float()
            grid = F.interpolate(grid, size=(g_out, g_out), mode="bicubic", align_corners=False)
            v = torch.cat((v[:, :1], grid.flatten(2).transpose(1, 2).to(v.dtype)), dim=1)
        out[k] = v
    return out
