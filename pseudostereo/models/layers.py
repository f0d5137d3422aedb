"""Layers and the base class shared by the model families.

:class:`StereoModel` implements the common interface of ``docs/conventions.md`` ("Models") once: input
checks, ImageNet normalisation, padding to ``size_multiple`` and cropping back, and the train / eval output
convention. A family implements only :meth:`StereoModel.predict`.
"""
from __future__ import annotations

from dataclasses import asdict

import torch
import torch.nn as nn
import torch.nn.functional as F

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def check_stereo_pair(left: torch.Tensor, right: torch.Tensor) -> None:
    """Raise ``ValueError`` naming the argument unless both are float [B, 3, H, W] tensors of equal shape."""
    for name, t in (("left", left), ("right", right)):
        if not isinstance(t, torch.Tensor):
            raise TypeError(f"{name} must be a torch.Tensor, got {type(t).__name__}")
        if t.dim() != 4 or t.shape[1] != 3:
            raise ValueError(f"{name} must have shape [B, 3, H, W] (RGB in [0, 1]), got {list(t.shape)}")
        if not t.is_floating_point():
            raise ValueError(f"{name} must be a floating-point tensor in [0, 1], got dtype {t.dtype}")
        if t.shape[2] < 1 or t.shape[3] < 1 or t.shape[0] < 1:
            raise ValueError(f"{name} must be non-empty, got shape {list(t.shape)}")
    if left.shape != right.shape:
        raise ValueError(
            f"left and right views must have the same shape, got left {list(left.shape)} "
            f"and right {list(right.shape)}"
        )
    if left.device != right.device:
        raise ValueError(f"left and right must be on the same device, got {left.device} and {right.device}")


class StereoModel(nn.Module):
    """Base class of every model of the zoo.

    ``forward(left, right)``: ``left``, ``right`` float [B, 3, H, W] RGB in [0, 1], any H, W >= 1.

    * eval mode: returns the final disparity, float32 [B, 1, H, W], aligned with the left view, in pixels
      at the input resolution, >= 0;
    * train mode: returns the list of full-resolution predictions [B, 1, H, W] the model is trained on,
      last = final.

    Subclasses set ``max_disp`` (pixels, input resolution) and ``size_multiple`` (the padded size must be a
    multiple of it) and implement :meth:`predict`. The inputs are padded at the bottom and on the right by
    edge replication (so left-view columns keep their x and disparities are unchanged) and the outputs are
    cropped back.
    """

    max_disp: int
    size_multiple: int

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    # -- to implement -------------------------------------------------------------------------------
    def predict(self, left: torch.Tensor, right: torch.Tensor) -> list[torch.Tensor]:
        """``left``, ``right``: ImageNet-normalised [B, 3, Hp, Wp], Hp, Wp multiples of ``size_multiple``.

        Returns full-resolution left-view disparities [B, 1, Hp, Wp] >= 0 (pixels), last = final. In eval
        mode it may return only the final one.
        """
        raise NotImplementedError

    # -- common interface ---------------------------------------------------------------------------
    def normalize(self, image: torch.Tensor) -> torch.Tensor:
        return (image - self._mean.to(image.dtype)) / self._std.to(image.dtype)

    def config_dict(self) -> dict:
        """The resolved config (dataclass fields) as a plain dict, for checkpoints."""
        return asdict(self.config) if hasattr(self, "config") else {}

    def forward(self, left: torch.Tensor, right: torch.Tensor):
        check_stereo_pair(left, right)
        h, w = left.shape[-2:]
        m = self.size_multiple
        ph, pw = (-h) % m, (-w) % m
        left, right = self.normalize(left.float()), self.normalize(right.float())
        if ph or pw:
            # edge replication works for any pad size (reflection would need pad < size)
            left = F.pad(left, (0, pw, 0, ph), mode="replicate")
            right = F.pad(right, (0, pw, 0, ph), mode="replicate")
        preds = self.predict(left, right)
        preds = [p[:, :, :h, :w].float() for p in preds]
        if self.training:
            return preds
        return preds[-1].clamp(min=0)


# -------------------------------------------------------------------------------------------------
# building blocks
# -------------------------------------------------------------------------------------------------
def conv_bn(cin: int, cout: int, k: int = 3, stride: int = 1, dilation: int = 1, relu: bool = True) -> nn.Sequential:
    """2D conv (no bias) + BatchNorm (+ ReLU); 'same' padding for odd k."""
    pad = dilation * (k - 1) // 2
    layers: list[nn.Module] = [
        nn.Conv2d(cin, cout, k, stride, pad, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
    ]
    if relu:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def conv_bn_3d(cin: int, cout: int, k: int = 3, stride: int = 1, relu: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = [nn.Conv3d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm3d(cout)]
    if relu:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def soft_argmin(logits: torch.Tensor, dim: int = 1) -> torch.Tensor:
    """Expected disparity index under softmax(logits) along ``dim`` (index i = disparity i), keepdim.

    ``logits``: [B, D, H, W] (or with ``dim`` pointing at the D axis). Returns [B, 1, H, W] in [0, D - 1],
    computed in float32 for stability under autocast.
    """
    prob = torch.softmax(logits.float(), dim=dim)
    shape = [1] * prob.dim()
    shape[dim] = prob.shape[dim]
    idx = torch.arange(prob.shape[dim], device=prob.device, dtype=prob.dtype).view(shape)
    return (prob * idx).sum(dim=dim, keepdim=True)


def group_correlation(fl: torch.Tensor, fr: torch.Tensor, max_disp: int, groups: int) -> torch.Tensor:
    """Group-wise correlation volume.

    ``fl``, ``fr``: [B, C, H, W] left / right features (C divisible by ``groups``). Returns
    [B, groups, max_disp, H, W] where ``[:, g, d, y, x]`` is the mean over the group's channels of
    ``fl[x] * fr[x - d]`` (0 where ``x - d < 0``); aligned with the left view.
    """
    b, c, h, w = fl.shape
    if c % groups:
        raise ValueError(f"feature channels {c} must be divisible by groups {groups}")
    vol = fl.new_zeros((b, groups, max_disp, h, w))
    flg = fl.view(b, groups, c // groups, h, w)
    frg = fr.view(b, groups, c // groups, h, w)
    for d in range(max_disp):
        if d >= w:
            break
        if d == 0:
            vol[:, :, 0] = (flg * frg).mean(dim=2)
        else:
            vol[:, :, d, :, d:] = (flg[..., d:] * frg[..., :-d]).mean(dim=2)
    return vol


def correlation_2d(fl: torch.Tensor, fr: torch.Tensor, max_disp: int) -> torch.Tensor:
    """1-D correlation volume [B, max_disp, H, W]: channel mean of ``fl[x] * fr[x - d]`` (0 off-image)."""
    return group_correlation(fl, fr, max_disp, 1)[:, 0]


def convex_upsample(disp: torch.Tensor, mask: torch.Tensor, factor: int) -> torch.Tensor:
    """Upsample ``disp`` [B, 1, h, w] by ``factor`` as a convex combination of its 3x3 neighbourhood.

    ``mask``: [B, 9 * factor**2, h, w] logits (softmax over the 9 neighbours). The values are multiplied by
    ``factor`` (disparity in pixels of the finer resolution). Returns [B, 1, h * factor, w * factor].
    """
    b, _, h, w = disp.shape
    mask = mask.view(b, 1, 9, factor, factor, h, w).softmax(dim=2)
    patches = F.unfold(factor * disp, 3, padding=1).view(b, 1, 9, 1, 1, h, w)
    up = (mask * patches).sum(dim=2)  # [B, 1, f, f, h, w]
    return up.permute(0, 1, 4, 2, 5, 3).reshape(b, 1, h * factor, w * factor)


def count_parameters(model: nn.Module, trainable_only: bool = True) -> int:
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)


def to_channels_last(model: nn.Module) -> nn.Module:
    """``model`` with its 4-D parameters and buffers in ``channels_last`` and its 5-D ones (3-D convolutions, as
    PSMNet's cost-volume filtering) in ``channels_last_3d``, in place; ``Module.to(memory_format=...)`` cannot
    mix the two. Convolutions then run in that layout whatever their inputs' (PyTorch follows the weight)."""
    for t in list(model.parameters()) + list(model.buffers()):
        if t.dim() == 4:
            t.data = t.data.contiguous(memory_format=torch.channels_last)
        elif t.dim() == 5:
            t.data = t.data.contiguous(memory_format=torch.channels_last_3d)
    return model


def warp_right_to_left(right: torch.Tensor, disp: torch.Tensor) -> torch.Tensor:
    """Backward-warp the right view to the left view: samples ``right`` at ``x - disp`` (bilinear, zeros off-image).

    ``right``: [B, C, H, W]; ``disp``: [B, 1, H, W] left-view disparity in pixels of this resolution.
    Returns float32 [B, C, H, W] aligned with the left view. Computed in float32 even under autocast: sampling
    coordinates in bf16 would be off by up to a quarter pixel at 128 px.
    """
    b, _, h, w = right.shape
    with torch.autocast(right.device.type, enabled=False):
        disp = disp.float()
        xs = torch.arange(w, device=right.device, dtype=torch.float32).view(1, 1, w).expand(b, h, w)
        ys = torch.arange(h, device=right.device, dtype=torch.float32).view(1, h, 1).expand(b, h, w)
        gx = 2.0 * (xs - disp[:, 0]) / max(w - 1, 1) - 1.0
        gy = 2.0 * ys / max(h - 1, 1) - 1.0
        grid = torch.stack((gx, gy), dim=-1)
        return F.grid_sample(right.float(), grid, mode="bilinear", padding_mode="zeros", align_corners=True)


class ResBlock(nn.Module):
    """Two 3x3 conv-BN layers with an identity (or 1x1 projection) shortcut."""

    def __init__(self, cin: int, cout: int, stride: int = 1, dilation: int = 1) -> None:
        super().__init__()
        self.conv1 = conv_bn(cin, cout, 3, stride, dilation)
        self.conv2 = conv_bn(cout, cout, 3, 1, dilation, relu=False)
        self.short = None
        if stride != 1 or cin != cout:
            self.short = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = x if self.short is None else self.short(x)
        return F.relu(self.conv2(self.conv1(x)) + s)
