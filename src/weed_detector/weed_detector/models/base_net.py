"""BaseNet: a plant's base (its growing point) from a square crop around the plant's box.

A small encoder-decoder (top-down keypoint estimation, as SimpleBaseline or HRNet do for people,
sized for one keypoint): the crop goes down to stride 16 for the whole plant's context, then up
with skips to a heatmap at stride 4. The base is the heatmap's soft-argmax (integral regression,
sub-cell precise); a second head, from the pooled deepest features, scores how likely the base
lies within the confidence radius (`BaseNetConfig.confident_within`). Tensors are NCHW float.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn
import torch.nn.functional as F

from weed_detector.models.blocks import Bottleneck, ConvBNAct


@dataclass(frozen=True)
class BaseNetConfig:
    """Everything needed to rebuild a BaseNet; stored in every checkpoint."""

    input_size: int = 64                        # crop side in pixels (a multiple of 16)
    widths: tuple[int, ...] = (16, 32, 64, 96)   # channels at strides 2, 4, 8, 16
    context: float = 1.3                        # crop side over the box's longer side
    confident_within: float = 0.1               # the confidence head's radius, in crop sides

    @property
    def heatmap_size(self) -> int:
        return self.input_size // 4

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> BaseNetConfig:
        return cls(**{**data, 'widths': tuple(data['widths'])})


class DownStage(nn.Module):
    """Stride-2 conv to `out_channels`, then (optionally) a residual bottleneck."""

    def __init__(self, in_channels: int, out_channels: int, bottleneck: bool = True) -> None:
        super().__init__()
        self.down = ConvBNAct(in_channels, out_channels, 3, 2)
        self.block = Bottleneck(out_channels, out_channels) if bottleneck else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.block(self.down(x))


class UpStage(nn.Module):
    """x2 nearest upsampling, concatenated with the skip at that stride, fused by a 3x3 conv."""

    def __init__(self, in_channels: int, skip_channels: int, out_channels: int) -> None:
        super().__init__()
        self.fuse = ConvBNAct(in_channels + skip_channels, out_channels, 3)

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        return self.fuse(torch.cat([F.interpolate(x, scale_factor=2.0, mode='nearest'), skip], 1))


class BaseNet(nn.Module):
    """(N, 3, S, S) crops in [0, 1] -> base (N, 2) in crop sides, heatmap logits (N, S/4, S/4), confidence (N,).

    The confidence is a logit.
    """

    def __init__(self, config: BaseNetConfig = BaseNetConfig()) -> None:
        super().__init__()
        if config.input_size % 16:
            raise ValueError(f'input_size {config.input_size} is not a multiple of 16')
        self.config = config
        w = config.widths
        self.down = nn.ModuleList([DownStage(3, w[0], bottleneck=False)] +
                                  [DownStage(a, b) for a, b in zip(w[:-1], w[1:])])
        self.up = nn.ModuleList(UpStage(w[i + 1], w[i], w[i]) for i in reversed(range(1, len(w) - 1)))
        self.heatmap = nn.Conv2d(w[1], 1, 1)
        self.confidence = nn.Linear(w[-1], 1)
        cells = (torch.arange(config.heatmap_size, dtype=torch.float32) + 0.5) / config.heatmap_size
        self.register_buffer('cell_centres', cells, persistent=False)

    def forward(self, crops: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        skips = []
        x = crops
        for stage in self.down:
            x = stage(x)
            skips.append(x)
        confidence = self.confidence(x.mean((2, 3))).squeeze(1)
        for stage, skip in zip(self.up, reversed(skips[1:-1])):
            x = stage(x, skip)
        logits = self.heatmap(x).squeeze(1)                    # (N, H, W) at stride 4
        probabilities = logits.flatten(1).softmax(1).view_as(logits)
        base = torch.stack([(probabilities.sum(1) * self.cell_centres).sum(1),    # x: over columns
                            (probabilities.sum(2) * self.cell_centres).sum(1)], 1)  # y: over rows
        return base, logits, confidence


def base_net(input_size: int = 64) -> BaseNet:
    """The shipped configuration at `input_size`."""
    return BaseNet(BaseNetConfig(input_size=input_size))
