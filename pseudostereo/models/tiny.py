"""``tiny``: the project's own small stereo network for CPU demos, tests and the embedded default model.

Design (all sizes for a [B, 3, H, W] input, H, W multiples of 16 after padding):

1. Shared feature encoder to 1/4 resolution: two stride-2 conv-BN-ReLU stages (16, 32 channels) and two
   residual blocks, then a 1x1 projection to ``feat_ch`` matching features.
2. 1-D correlation volume at 1/4 over ``max_disp / 4`` candidates: [B, D/4, H/4, W/4].
3. 2-D aggregation: the volume concatenated with the left features goes through a small 2-D hourglass
   (1/4 -> 1/8 -> 1/16 -> back), which outputs one logit per disparity candidate (the disparity axis lives
   in channels, as in DispNet-C style networks, which keeps this fast on a CPU).
4. Soft-argmin over the candidates gives the 1/4 disparity; a learned convex upsampling (3x3 neighbourhood
   weights per output pixel) brings it to full resolution.
5. Refinement: a 4-layer dilated network (first layer stride 2, so it runs at 1/2 resolution) sees the left
   image, the disparity and the photometric error of the right view warped with it, and predicts a residual
   that is upsampled bilinearly and added to the full-resolution disparity.

Train mode returns ``[upsampled, refined]`` (both full resolution); eval returns the refined one.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from .layers import ResBlock, StereoModel, conv_bn, convex_upsample, correlation_2d, soft_argmin, warp_right_to_left
from .registry import register_model

__all__ = ["TinyConfig", "TinyStereo", "tiny"]


@dataclass
class TinyConfig:
    max_disp: int = 192  #: largest disparity (pixels, input resolution); multiple of 4
    feat_ch: int = 32  #: channels of the matching features at 1/4
    agg_ch: tuple[int, int, int] = (48, 64, 96)  #: hourglass channels at 1/4, 1/8, 1/16
    refine_ch: int = 16  #: channels of the full-resolution refinement (0 disables it)

    def __post_init__(self) -> None:
        if self.max_disp < 4 or self.max_disp % 4:
            raise ValueError(f"max_disp must be a positive multiple of 4, got {self.max_disp}")
        if len(self.agg_ch) != 3:
            raise ValueError(f"agg_ch must have 3 entries (1/4, 1/8, 1/16), got {self.agg_ch}")


class TinyStereo(StereoModel):
    size_multiple = 16

    def __init__(self, config: TinyConfig | None = None) -> None:
        super().__init__()
        cfg = self.config = config or TinyConfig()
        self.max_disp = cfg.max_disp
        self.num_disp = cfg.max_disp // 4
        self.features = nn.Sequential(
            conv_bn(3, 16, 3, 2),
            conv_bn(16, 16, 3, 1),
            conv_bn(16, 32, 3, 2),
            ResBlock(32, 32),
            ResBlock(32, cfg.feat_ch),
        )
        self.match_proj = nn.Conv2d(cfg.feat_ch, cfg.feat_ch, 1)
        c4, c8, c16 = cfg.agg_ch
        self.agg_in = nn.Sequential(conv_bn(self.num_disp + cfg.feat_ch, c4), conv_bn(c4, c4))
        self.down8 = nn.Sequential(conv_bn(c4, c8, 3, 2), conv_bn(c8, c8))
        self.down16 = nn.Sequential(conv_bn(c8, c16, 3, 2), conv_bn(c16, c16))
        self.up8 = conv_bn(c16, c8)
        self.up4 = conv_bn(c8, c4)
        self.logits = nn.Conv2d(c4, self.num_disp, 3, 1, 1)
        self.up_mask = nn.Sequential(conv_bn(c4, c4), nn.Conv2d(c4, 16 * 9, 1))
        self.refine = None
        if cfg.refine_ch:
            r = cfg.refine_ch
            self.refine = nn.Sequential(
                conv_bn(3 + 1 + 3, r, 3, stride=2),
                conv_bn(r, r, 3, dilation=2),
                conv_bn(r, r, 3, dilation=4),
                conv_bn(r, r, 3, dilation=1),
                nn.Conv2d(r, 1, 3, 1, 1),
            )

    def predict(self, left: torch.Tensor, right: torch.Tensor) -> list[torch.Tensor]:
        b = left.shape[0]
        feats = self.features(torch.cat((left, right), dim=0))
        fl, fr = feats[:b], feats[b:]
        ml, mr = self.match_proj(fl), self.match_proj(fr)
        corr = correlation_2d(ml, mr, self.num_disp)  # [B, D/4, H/4, W/4], left-aligned
        x4 = self.agg_in(torch.cat((corr, fl), dim=1))
        x8 = self.down8(x4)
        x16 = self.down16(x8)
        y8 = self.up8(F.interpolate(x16, size=x8.shape[-2:], mode="bilinear", align_corners=False)) + x8
        y4 = self.up4(F.interpolate(y8, size=x4.shape[-2:], mode="bilinear", align_corners=False)) + x4
        disp4 = soft_argmin(self.logits(y4))  # [B, 1, H/4, W/4] in 1/4-resolution pixels
        disp = convex_upsample(disp4, self.up_mask(y4).float(), 4)  # full resolution pixels
        if self.refine is None:
            return [disp]
        warped = warp_right_to_left(right, disp)
        x = torch.cat((left, disp / self.max_disp, left - warped), dim=1)
        residual = F.interpolate(self.refine(x), size=disp.shape[-2:], mode="bilinear", align_corners=False)
        refined = F.relu(disp + residual)
        return [disp, refined]


@register_model
def tiny(**kwargs) -> TinyStereo:
    """Tiny 2-D correlation network (about 0.4 M parameters), max_disp 192 by default."""
    return TinyStereo(TinyConfig(**kwargs))
