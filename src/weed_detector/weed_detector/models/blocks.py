"""Named building blocks of YOLOv8 and of the MobileNetV3 backbone, in plain torch.

Tensors are NCHW float. Every block documents its channels; strides are noted where a
block changes resolution.
"""
from __future__ import annotations

import math

import torch
from torch import nn

ACTIVATIONS = {'silu': nn.SiLU, 'hswish': nn.Hardswish, 'relu': nn.ReLU}


def make_divisible(value: float, divisor: int = 8) -> int:
    """Round channels to a multiple of `divisor`, never more than 10 % below `value` (MobileNet rule)."""
    rounded = max(divisor, int(value + divisor / 2) // divisor * divisor)
    return rounded + divisor if rounded < 0.9 * value else rounded


class ConvBNAct(nn.Module):
    """Conv2d (no bias) -> BatchNorm -> activation: YOLOv8's `Conv`, the paper's CBH with hswish."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 1, stride: int = 1,
                 groups: int = 1, act: str | None = 'silu') -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, kernel_size, stride, kernel_size // 2, groups=groups,
                              bias=False)
        self.bn = nn.BatchNorm2d(out_channels, eps=1e-3, momentum=0.03)
        self.act = ACTIVATIONS[act]() if act else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(self.conv(x)))


class DepthwiseSeparable(nn.Module):
    """The paper's DCBH: depthwise kxk then pointwise 1x1, each with BN and hswish."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1) -> None:
        super().__init__()
        self.depthwise = ConvBNAct(in_channels, in_channels, kernel_size, stride, groups=in_channels, act='hswish')
        self.pointwise = ConvBNAct(in_channels, out_channels, 1, act='hswish')

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.pointwise(self.depthwise(x))


class Bottleneck(nn.Module):
    """Two 3x3 convs with an optional residual (YOLOv8's, expansion 1)."""

    def __init__(self, in_channels: int, out_channels: int, shortcut: bool = True) -> None:
        super().__init__()
        self.cv1 = ConvBNAct(in_channels, out_channels, 3)
        self.cv2 = ConvBNAct(out_channels, out_channels, 3)
        self.add = shortcut and in_channels == out_channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.cv2(self.cv1(x))
        return x + y if self.add else y


class C2f(nn.Module):
    """YOLOv8's C2f: split, a chain of bottlenecks whose every output is kept, fuse."""

    def __init__(self, in_channels: int, out_channels: int, repeats: int = 1, shortcut: bool = False) -> None:
        super().__init__()
        self.hidden = out_channels // 2
        self.cv1 = ConvBNAct(in_channels, 2 * self.hidden, 1)
        self.cv2 = ConvBNAct((2 + repeats) * self.hidden, out_channels, 1)
        self.m = nn.ModuleList(Bottleneck(self.hidden, self.hidden, shortcut) for _ in range(repeats))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        parts = list(self.cv1(x).chunk(2, 1))
        for block in self.m:
            parts.append(block(parts[-1]))
        return self.cv2(torch.cat(parts, 1))


class SPPF(nn.Module):
    """Spatial pyramid pooling, fast: three chained 5x5 max-pools, concatenated."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 5) -> None:
        super().__init__()
        hidden = in_channels // 2
        self.cv1 = ConvBNAct(in_channels, hidden, 1)
        self.cv2 = ConvBNAct(hidden * 4, out_channels, 1)
        self.m = nn.MaxPool2d(kernel_size, 1, kernel_size // 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = [self.cv1(x)]
        for _ in range(3):
            y.append(self.m(y[-1]))
        return self.cv2(torch.cat(y, 1))


class SqueezeExcite(nn.Module):
    """MobileNetV3 squeeze-excitation: global average pool, 1x1 reduce, ReLU, 1x1 expand, hard sigmoid."""

    def __init__(self, channels: int, reduction: int = 4) -> None:
        super().__init__()
        hidden = make_divisible(channels / reduction)
        self.fc1 = nn.Conv2d(channels, hidden, 1)
        self.act = nn.ReLU(inplace=True)
        self.fc2 = nn.Conv2d(hidden, channels, 1)
        self.gate = nn.Hardsigmoid()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        scale = self.gate(self.fc2(self.act(self.fc1(x.mean((2, 3), keepdim=True)))))
        return x * scale


class InvertedResidual(nn.Module):
    """MobileNetV3 bneck: 1x1 expand, kxk depthwise (stride s), optional SE, 1x1 linear projection."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int, expanded: int,
                 se: bool, act: str) -> None:
        super().__init__()
        self.expand = ConvBNAct(in_channels, expanded, 1, act=act) if expanded != in_channels else nn.Identity()
        self.depthwise = ConvBNAct(expanded, expanded, kernel_size, stride, groups=expanded, act=act)
        self.se = SqueezeExcite(expanded) if se else nn.Identity()
        self.project = ConvBNAct(expanded, out_channels, 1, act=None)
        self.residual = stride == 1 and in_channels == out_channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.project(self.se(self.depthwise(self.expand(x))))
        return x + y if self.residual else y


class ChannelAttention(nn.Module):
    """CBAM's channel half (Woo et al., ECCV 2018).

    One shared MLP over the average- AND max-pooled descriptors, summed, sigmoid.
    """

    def __init__(self, channels: int, reduction: int = 16) -> None:
        super().__init__()
        hidden = max(channels // reduction, 1)
        self.mlp = nn.Sequential(nn.Conv2d(channels, hidden, 1, bias=False), nn.ReLU(inplace=True),
                                 nn.Conv2d(hidden, channels, 1, bias=False))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        average = self.mlp(x.mean((2, 3), keepdim=True))
        maximum = self.mlp(x.amax((2, 3), keepdim=True))
        return x * torch.sigmoid(average + maximum)


class SpatialAttention(nn.Module):
    """CBAM's spatial half: a 7x7 conv over the channel-wise mean and max maps, sigmoid."""

    def __init__(self, kernel_size: int = 7) -> None:
        super().__init__()
        self.conv = nn.Conv2d(2, 1, kernel_size, padding=kernel_size // 2, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        descriptor = torch.cat([x.mean(1, keepdim=True), x.amax(1, keepdim=True)], 1)
        return x * torch.sigmoid(self.conv(descriptor))


class CBAM(nn.Module):
    """Channel attention, then spatial attention, in series."""

    def __init__(self, channels: int, reduction: int = 16, kernel_size: int = 7) -> None:
        super().__init__()
        self.channel = ChannelAttention(channels, reduction)
        self.spatial = SpatialAttention(kernel_size)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.spatial(self.channel(x))


class DFL(nn.Module):
    """Distribution focal loss integral: expected value of a softmax over reg_max bins (fixed weights)."""

    def __init__(self, bins: int = 16) -> None:
        super().__init__()
        self.bins = bins
        self.conv = nn.Conv2d(bins, 1, 1, bias=False).requires_grad_(False)
        self.conv.weight.data[:] = torch.arange(bins, dtype=torch.float).view(1, bins, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        batch, _, anchors = x.shape
        return self.conv(x.view(batch, 4, self.bins, anchors).transpose(2, 1).softmax(1)).view(batch, 4, anchors)


class Detect(nn.Module):
    """YOLOv8's anchor-free decoupled head, with YOLOv8-pose's keypoint branch when `keypoints` > 0.

    Per level a box branch (4 x reg_max DFL logits), a class branch (logits) and optionally a
    keypoint branch (x, y offsets and a visibility logit per keypoint), each 3x3 convs then a
    1x1 prediction.
    """

    def __init__(self, num_classes: int, channels: tuple[int, ...], reg_max: int = 16,
                 strides: tuple[int, ...] = (8, 16, 32), keypoints: int = 0) -> None:
        super().__init__()
        self.num_classes, self.reg_max, self.strides, self.keypoints = num_classes, reg_max, strides, keypoints
        box_hidden = max(16, channels[0] // 4, reg_max * 4)
        class_hidden = max(channels[0], min(num_classes, 100))
        self.box = nn.ModuleList(nn.Sequential(ConvBNAct(c, box_hidden, 3), ConvBNAct(box_hidden, box_hidden, 3),
                                               nn.Conv2d(box_hidden, 4 * reg_max, 1)) for c in channels)
        self.cls = nn.ModuleList(nn.Sequential(ConvBNAct(c, class_hidden, 3), ConvBNAct(class_hidden, class_hidden, 3),
                                               nn.Conv2d(class_hidden, num_classes, 1)) for c in channels)
        keypoint_hidden = max(channels[0] // 4, 3 * keypoints)
        self.keypoint = nn.ModuleList(
            nn.Sequential(ConvBNAct(c, keypoint_hidden, 3), ConvBNAct(keypoint_hidden, keypoint_hidden, 3),
                          nn.Conv2d(keypoint_hidden, 3 * keypoints, 1)) for c in channels) if keypoints else None
        self.dfl = DFL(reg_max)
        self.initialise_biases()

    def initialise_biases(self) -> None:
        """YOLOv8's prior: box logits 1, class logits for ~5 objects per 640x640 image."""
        for box, cls, stride in zip(self.box, self.cls, self.strides):
            box[-1].bias.data[:] = 1.0
            cls[-1].bias.data[:] = math.log(5 / self.num_classes / (640 / stride) ** 2)

    def forward(self, features: list[torch.Tensor]) -> list[torch.Tensor]:
        """Raw maps per level: (N, 4 * reg_max + num_classes + 3 * keypoints, H_l, W_l)."""
        if self.keypoint is None:
            return [torch.cat([box(x), cls(x)], 1) for x, box, cls in zip(features, self.box, self.cls)]
        return [torch.cat([box(x), cls(x), keypoint(x)], 1)
                for x, box, cls, keypoint in zip(features, self.box, self.cls, self.keypoint)]
