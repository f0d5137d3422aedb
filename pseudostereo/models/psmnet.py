"""``psmnet``: Pyramid Stereo Matching Network (Chang & Chen, CVPR 2018), stacked-hourglass version.

Written from the paper: a residual CNN with dilated final stages and spatial pyramid pooling (SPP) gives
32-channel features at 1/4 resolution; left and right features are concatenated for every disparity
candidate into a [B, 64, D/4, H/4, W/4] volume; a 3-D CNN with three stacked hourglasses (each with
intermediate supervision) regularises it; each output is upsampled trilinearly to [D, H, W] and turned into
a disparity by soft-argmin (softmax over the D candidates, expectation of the index).

The module names follow the authors' public release (``feature_extraction.layer2.0.conv1.0.0.weight`` ...),
so its checkpoints (``{"state_dict": {"module.<key>": ...}}``) load directly with
:func:`pseudostereo.models.load_weights`. One deviation: the SPP average-pool windows (64, 32, 16, 8 at 1/4
resolution) are clipped to the feature size, so inputs smaller than 256 px work; at 256 px and above the
pooling is the paper's.

Train mode returns the three hourglass outputs (full resolution, last = final); eval returns the third.
Parameter count: 5,224,768 (paper: 5.2 M).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.utils.checkpoint import checkpoint

from ..ops import soft_argmin_upsample, soft_argmin_upsample_compiled
from .layers import StereoModel, soft_argmin
from .registry import register_model

__all__ = ["PSMNetConfig", "PSMNet", "psmnet"]


@dataclass
class PSMNetConfig:
    max_disp: int = 192  #: number of disparity candidates (pixels, input resolution); multiple of 16
    grad_checkpoint: bool = False  #: recompute each 3-D hourglass in backward (less memory, ~25 % slower)
    #: upsample + soft-argmin one sample at a time, recomputed in backward: the full-resolution [D, H, W]
    #: probability volumes (0.75 GiB per output at batch 8, 256x512, fp32) are never kept for backward and
    #: only one sample's exists at a time. Same values and gradients; see docs/models.md for the measured saving.
    lean_regression: bool = True
    #: upsample + soft-argmin in the extension's fused op (:func:`pseudostereo.soft_argmin_upsample`) where it
    #: is built for the tensor's device: the full-resolution volume is never stored, forward or backward, and
    #: the backward is deterministic. Without the extension, ``lean_regression`` decides. Same values (float32).
    fused_regression: bool = True

    def __post_init__(self) -> None:
        if self.max_disp < 16 or self.max_disp % 16:
            raise ValueError(f"max_disp must be a positive multiple of 16, got {self.max_disp}")


def _cbn(cin, cout, k, stride, pad, dilation):
    """Conv2d (no bias) + BN; the padding is ``dilation`` for dilated convs, as in the paper's network."""
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, stride, dilation if dilation > 1 else pad, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
    )


def _cbn3(cin, cout, stride=1):
    return nn.Sequential(nn.Conv3d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm3d(cout))


class _Block(nn.Module):
    """PSMNet residual block: conv-BN-ReLU, conv-BN, plus shortcut (no ReLU after the sum)."""

    def __init__(self, cin, cout, stride, dilation):
        super().__init__()
        self.conv1 = nn.Sequential(_cbn(cin, cout, 3, stride, 1, dilation), nn.ReLU(inplace=True))
        self.conv2 = _cbn(cout, cout, 3, 1, 1, dilation)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x):
        s = x if self.downsample is None else self.downsample(x)
        return self.conv2(self.conv1(x)) + s


def _stage(cin, cout, n, stride, dilation):
    return nn.Sequential(*[_Block(cin if i == 0 else cout, cout, stride if i == 0 else 1, dilation) for i in range(n)])


class _SPPFeatures(nn.Module):
    """[B, 3, H, W] -> [B, 32, H/4, W/4] matching features."""

    POOLS = (64, 32, 16, 8)

    def __init__(self):
        super().__init__()
        self.firstconv = nn.Sequential(
            _cbn(3, 32, 3, 2, 1, 1), nn.ReLU(inplace=True),
            _cbn(32, 32, 3, 1, 1, 1), nn.ReLU(inplace=True),
            _cbn(32, 32, 3, 1, 1, 1), nn.ReLU(inplace=True),
        )
        self.layer1 = _stage(32, 32, 3, 1, 1)
        self.layer2 = _stage(32, 64, 16, 2, 1)
        self.layer3 = _stage(64, 128, 3, 1, 1)
        self.layer4 = _stage(128, 128, 3, 1, 2)
        for i in range(1, 5):  # branch1 pools 64x64 ... branch4 8x8; index 0 is the (parameter-free) pool
            self.add_module(f"branch{i}", nn.Sequential(nn.Identity(), _cbn(128, 32, 1, 1, 0, 1), nn.ReLU(inplace=True)))
        self.lastconv = nn.Sequential(
            _cbn(320, 128, 3, 1, 1, 1), nn.ReLU(inplace=True), nn.Conv2d(128, 32, 1, bias=False)
        )

    def forward(self, x):
        x = self.layer1(self.firstconv(x))
        raw = self.layer2(x)
        skip = self.layer4(self.layer3(raw))
        h, w = skip.shape[-2:]
        pyramid = []
        for i in (4, 3, 2, 1):  # concatenation order: finest pool first
            k = self.POOLS[i - 1]
            kh, kw = min(k, h), min(k, w)
            pooled = F.avg_pool2d(skip, (kh, kw), stride=(kh, kw))
            y = getattr(self, f"branch{i}")(pooled)
            pyramid.append(F.interpolate(y, size=(h, w), mode="bilinear", align_corners=False))
        return self.lastconv(torch.cat([raw, skip] + pyramid, dim=1))


class _Hourglass(nn.Module):
    """3-D encoder-decoder (1/4 -> 1/16 of the volume) with skips to the previous hourglass."""

    def __init__(self, c):
        super().__init__()
        self.conv1 = nn.Sequential(_cbn3(c, 2 * c, 2), nn.ReLU(inplace=True))
        self.conv2 = _cbn3(2 * c, 2 * c)
        self.conv3 = nn.Sequential(_cbn3(2 * c, 2 * c, 2), nn.ReLU(inplace=True))
        self.conv4 = nn.Sequential(_cbn3(2 * c, 2 * c), nn.ReLU(inplace=True))
        self.conv5 = nn.Sequential(
            nn.ConvTranspose3d(2 * c, 2 * c, 3, 2, 1, output_padding=1, bias=False), nn.BatchNorm3d(2 * c)
        )
        self.conv6 = nn.Sequential(
            nn.ConvTranspose3d(2 * c, c, 3, 2, 1, output_padding=1, bias=False), nn.BatchNorm3d(c)
        )

    def forward(self, x, presqu, postsqu):
        pre = self.conv2(self.conv1(x))
        pre = F.relu(pre + postsqu) if postsqu is not None else F.relu(pre)
        out = self.conv4(self.conv3(pre))
        post = F.relu(self.conv5(out) + (presqu if presqu is not None else pre))
        return self.conv6(post), pre, post


class PSMNet(StereoModel):
    size_multiple = 16

    def __init__(self, config: PSMNetConfig | None = None):
        super().__init__()
        cfg = self.config = config or PSMNetConfig()
        self.max_disp = cfg.max_disp
        self.feature_extraction = _SPPFeatures()
        self.dres0 = nn.Sequential(_cbn3(64, 32), nn.ReLU(inplace=True), _cbn3(32, 32), nn.ReLU(inplace=True))
        self.dres1 = nn.Sequential(_cbn3(32, 32), nn.ReLU(inplace=True), _cbn3(32, 32))
        self.dres2, self.dres3, self.dres4 = _Hourglass(32), _Hourglass(32), _Hourglass(32)
        for i in (1, 2, 3):
            self.add_module(
                f"classif{i}", nn.Sequential(_cbn3(32, 32), nn.ReLU(inplace=True), nn.Conv3d(32, 1, 3, 1, 1, bias=False))
            )
        self._init_weights()

    def _init_weights(self):
        # He-style normal init with fan = k*k*(k)*out_channels, as the paper's release does.
        for m in self.modules():
            if isinstance(m, (nn.Conv2d, nn.Conv3d)):
                n = m.out_channels
                for k in m.kernel_size:
                    n *= k
                nn.init.normal_(m.weight, 0.0, (2.0 / n) ** 0.5)
            elif isinstance(m, (nn.BatchNorm2d, nn.BatchNorm3d)):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    @staticmethod
    def concat_volume(fl: torch.Tensor, fr: torch.Tensor, num_disp: int) -> torch.Tensor:
        """[B, C, h, w] x 2 -> [B, 2C, num_disp, h, w]: left features and right features shifted by d.

        Plane d holds ``fl[..., x]`` and ``fr[..., x - d]`` at columns x >= d, zeros left of them. Built from a
        handful of whole-volume kernels (pad, unfold, flip, where, cat) instead of two slice copies per plane:
        on the H100 that made PSMNet's bf16 channels_last training step 25 % faster (docs/benchmarks.md).
        """
        b, c, h, w = fl.shape
        x = torch.arange(w, device=fl.device)
        keep = (x >= torch.arange(num_disp, device=fl.device)[:, None])[:, None, :]  # [D, 1, w]
        left = torch.where(keep, fl[:, :, None], fl.new_zeros(()))
        # window k of the left-padded right features starts at column k - (D - 1): flipped, plane d = shift d
        right = F.pad(fr, (num_disp - 1, 0)).unfold(3, w, 1).flip(3).permute(0, 1, 3, 2, 4)
        return torch.cat([left, right], dim=1)

    def _regress_dense(self, cost: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        cost = F.interpolate(cost, size=(self.max_disp, *size), mode="trilinear", align_corners=False)
        return soft_argmin(cost[:, 0], dim=1)

    def _regress(self, cost: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        """[B, 1, D/4, h, w] cost -> [B, 1, H, W] disparity (trilinear upsampling, soft-argmin over D)."""
        if self.config.fused_regression and soft_argmin_upsample_compiled(cost.device):
            return soft_argmin_upsample(cost[:, 0], self.max_disp, *size)
        if not (self.config.lean_regression and torch.is_grad_enabled() and cost.requires_grad):
            return self._regress_dense(cost, size)
        # Per sample, under checkpoint: autograd keeps only the small 1/4-resolution slice, and backward
        # recomputes one sample's full-resolution volume at a time.
        return torch.cat(
            [checkpoint(self._regress_dense, c, size, use_reentrant=False) for c in cost.split(1, dim=0)], dim=0
        )

    def _stage(self, k: int, x, cost0, presqu, postsqu, prev_cost):
        """Hourglass k (1-3) on x with the residual to cost0, and its classifier (+ the previous stage's cost)."""
        out, pre, post = getattr(self, f"dres{k + 1}")(x, presqu, postsqu)
        out = out + cost0
        cost = getattr(self, f"classif{k}")(out)
        return out, pre, post, (cost if prev_cost is None else cost + prev_cost)

    def _aggregate(self, cost0):
        """The three stacked hourglasses -> their three [B, 1, D/4, h, w] costs. With ``grad_checkpoint`` each
        hourglass is one checkpointed segment, so backward holds one hourglass's activations at a time."""
        recompute = self.config.grad_checkpoint and self.training and torch.is_grad_enabled()

        def stage(*args):
            return checkpoint(self._stage, *args, use_reentrant=False) if recompute else self._stage(*args)

        out1, pre1, post1, cost1 = stage(1, cost0, cost0, None, None, None)
        out2, _pre2, post2, cost2 = stage(2, out1, cost0, pre1, post1, cost1)
        _out3, _pre3, _post3, cost3 = stage(3, out2, cost0, pre1, post2, cost2)
        return cost1, cost2, cost3

    def predict(self, left, right):
        b = left.shape[0]
        feats = self.feature_extraction(torch.cat((left, right), dim=0))
        vol = self.concat_volume(feats[:b], feats[b:], self.max_disp // 4)
        cost0 = self.dres0(vol)
        cost0 = self.dres1(cost0) + cost0
        costs = self._aggregate(cost0)
        size = left.shape[-2:]
        if not self.training:
            return [self._regress(costs[2], size)]
        return [self._regress(c, size) for c in costs]


@register_model
def psmnet(**kwargs) -> PSMNet:
    """PSMNet stacked hourglass, 5.22 M parameters, 192 disparities."""
    return PSMNet(PSMNetConfig(**kwargs))
