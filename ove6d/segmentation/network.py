"""The segmentation network: a small U-Net over the geometry channels that predicts, per
pixel of the working image, object-or-not, the centre heatmap of the instances and the offset
from the pixel to its instance's centre (Panoptic-DeepLab's bottom-up form, class-agnostic).

Convention: outputs at the working resolution; offsets in working pixels divided by
:data:`OFFSET_SCALE`, ``(du, dv)`` (column, row).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from ove6d.config import check_fields
from ove6d.segmentation.features import CHANNELS

OFFSET_SCALE = 10.0
"""Offsets are predicted in units of this many working pixels."""


@dataclass(frozen=True)
class SegNetConfig:
    """Network shape and the working resolution it was trained at."""

    width_px: int = field(default=160, metadata={
        "help": "working image width (the input is resampled to it, aspect kept)"})
    channels: tuple[int, ...] = field(default=(16, 32, 48, 64), metadata={
        "help": "feature channels at strides 1, 2, 4, 8 of the working image"})

    def __post_init__(self) -> None:
        check_fields(self)
        if not 32 <= self.width_px <= 1280:
            raise ValueError(f"width_px must lie in [32, 1280], got {self.width_px}")
        if len(self.channels) != 4 or min(self.channels) < 4:
            raise ValueError(f"channels must be 4 widths >= 4, got {self.channels}")

    def to_json(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def _block(cin: int, cout: int, stride: int = 1, dilation: int = 1, kernel: int = 3,
           groups: int = 1) -> nn.Sequential:
    pad = dilation * (kernel // 2)
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, stride=stride, padding=pad, dilation=dilation,
                  groups=groups, bias=False),
        nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class SegNet(nn.Module):
    """(B, 7, h, w) geometry channels, h and w multiples of 8 → (B, 4, h, w): foreground
    logit, centre heatmap (regressed, peaks near 1), offset ``(du, dv) / OFFSET_SCALE``.

    Most of the work runs at strides 2-8; the full working resolution has one convolution in
    (edges) and a 1×1 + depthwise one out, so boundaries stay sharp at little cost.
    """

    def __init__(self, config: SegNetConfig) -> None:
        super().__init__()
        self.config = config
        c1, c2, c3, c4 = config.channels
        self.enc1 = _block(CHANNELS, c1)
        self.enc2 = nn.Sequential(_block(c1, c2, stride=2), _block(c2, c2))
        self.enc3 = nn.Sequential(_block(c2, c3, stride=2), _block(c3, c3))
        self.enc4 = nn.Sequential(_block(c3, c4, stride=2), _block(c4, c4, dilation=2),
                                  _block(c4, c4, dilation=4))
        self.dec3 = _block(c4 + c3, c3)
        self.dec2 = nn.Sequential(_block(c3 + c2, c2, kernel=1), _block(c2, c2))
        self.dec1 = nn.Sequential(_block(c2 + c1, c1, kernel=1), _block(c1, c1, groups=c1))
        self.head = nn.Conv2d(c1, 4, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        e1 = self.enc1(x)
        e2 = self.enc2(e1)
        e3 = self.enc3(e2)
        e4 = self.enc4(e3)
        d3 = self.dec3(torch.cat([_up(e4, e3), e3], dim=1))
        d2 = self.dec2(torch.cat([_up(d3, e2), e2], dim=1))
        d1 = self.dec1(torch.cat([_up(d2, e1), e1], dim=1))
        return self.head(d1)


def _up(x: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    return F.interpolate(x, size=like.shape[-2:], mode="bilinear", align_corners=False)
