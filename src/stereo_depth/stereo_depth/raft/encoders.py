"""Feature and context encoders (residual trunks); module names follow the official state_dict."""
from __future__ import annotations

import torch
from torch import nn

from .packed import conv_relu


class InstanceNorm(nn.Module):
    """nn.InstanceNorm2d as official (no affine, no running statistics, eps 1e-5), kept channels-last.

    torch's own instance norm reshapes to (1, B*C, H, W), which copies a channels-last input
    to NCHW and returns NCHW, so every following convolution converts it back; here the
    statistics come from one reduction and the output keeps the input's memory format.
    """

    def __init__(self, eps: float = 1e-5) -> None:
        super().__init__()
        self.eps = eps

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        var, mean = torch.var_mean(x, dim=(2, 3), keepdim=True, correction=0)
        scale = torch.rsqrt(var + self.eps)
        return torch.addcmul(-mean * scale, x, scale)


def norm_layer(kind: str, channels: int) -> nn.Module:
    """'batch' | 'instance' (no affine, no stats, as official) | 'group' (channels/8 groups) | 'none'."""
    if kind == 'batch':
        return nn.BatchNorm2d(channels)
    if kind == 'instance':
        return InstanceNorm()
    if kind == 'group':
        return nn.GroupNorm(channels // 8, channels)
    if kind == 'none':
        return nn.Identity()
    raise ValueError(f'unknown norm {kind!r}')


def conv_norm_relu(conv: nn.Module, norm: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """relu(norm(conv(x))); one fused call where the norm is folded away (packed.conv_relu)."""
    if isinstance(norm, nn.Identity):
        return conv_relu(conv, x)
    return torch.relu_(norm(conv(x)))


class ResidualBlock(nn.Module):
    """Two 3x3 conv-norm-ReLU layers with a (1x1 conv + norm) shortcut when shape changes."""

    def __init__(self, in_channels: int, channels: int, norm: str, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, channels, 3, padding=1, stride=stride)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)
        self.relu = nn.ReLU(inplace=True)
        self.norm1 = norm_layer(norm, channels)
        self.norm2 = norm_layer(norm, channels)
        self.downsample: nn.Module | None = None
        if stride != 1 or in_channels != channels:
            # Registered twice (norm3 and downsample.1), as in the official checkpoints.
            self.norm3 = norm_layer(norm, channels)
            self.downsample = nn.Sequential(nn.Conv2d(in_channels, channels, 1, stride=stride), self.norm3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = conv_norm_relu(self.conv1, self.norm1, x)
        y = conv_norm_relu(self.conv2, self.norm2, y)
        if self.downsample is not None:
            x = self.downsample(x)
        return self.relu(x + y)


def _stage(in_channels: int, channels: int, norm: str, stride: int) -> nn.Sequential:
    return nn.Sequential(ResidualBlock(in_channels, channels, norm, stride), ResidualBlock(channels, channels, norm))


class _Trunk(nn.Module):
    """7x7 stem and three residual stages: 128 channels at 1/2**n_downsample of the input."""

    def __init__(self, norm: str, n_downsample: int) -> None:
        super().__init__()
        self.norm1 = norm_layer(norm, 64)
        self.conv1 = nn.Conv2d(3, 64, 7, stride=1 + (n_downsample > 2), padding=3)
        self.layer1 = _stage(64, 64, norm, 1)
        self.layer2 = _stage(64, 96, norm, 1 + (n_downsample > 1))
        self.layer3 = _stage(96, 128, norm, 1 + (n_downsample > 0))

    def trunk(self, x: torch.Tensor) -> torch.Tensor:
        x = conv_norm_relu(self.conv1, self.norm1, x)
        return self.layer3(self.layer2(self.layer1(x)))


class FeatureEncoder(_Trunk):
    """Matching features (official `fnet`): instance norm, 256 channels at the field's resolution."""

    def __init__(self, n_downsample: int, output_dim: int = 256) -> None:
        super().__init__('instance', n_downsample)
        self.conv2 = nn.Conv2d(128, output_dim, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv2(self.trunk(x))


def _head(channels: int, norm: str) -> nn.Sequential:
    return nn.Sequential(ResidualBlock(128, 128, norm), nn.Conv2d(128, channels, 3, padding=1))


class ContextEncoder(_Trunk):
    """Multi-level context (official `cnet`): per GRU level a hidden-state and a context map.

    Levels are at 1, 1/2 and 1/4 of the field's resolution. layer5 and outputs32 exist whatever
    n_gru_layers is (the official checkpoints hold them); they only run with three levels.
    """

    def __init__(self, hidden_dims: tuple[int, int, int], norm: str, n_downsample: int) -> None:
        super().__init__(norm, n_downsample)
        self.layer4 = _stage(128, 128, norm, 2)
        self.layer5 = _stage(128, 128, norm, 2)
        # Index 0 of each list makes the GRU hidden state, index 1 its context input.
        self.outputs08 = nn.ModuleList([_head(hidden_dims[2], norm) for _ in range(2)])
        self.outputs16 = nn.ModuleList([_head(hidden_dims[1], norm) for _ in range(2)])
        self.outputs32 = nn.ModuleList([nn.Conv2d(128, hidden_dims[0], 3, padding=1) for _ in range(2)])

    def heads(self, x: torch.Tensor, n_levels: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """(hidden state, context) per level, finest first, from the trunk's output `x`."""
        outputs = [(self.outputs08[0](x), self.outputs08[1](x))]
        if n_levels > 1:
            x = self.layer4(x)
            outputs.append((self.outputs16[0](x), self.outputs16[1](x)))
        if n_levels > 2:
            x = self.layer5(x)
            outputs.append((self.outputs32[0](x), self.outputs32[1](x)))
        return outputs
