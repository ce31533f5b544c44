"""Multi-level ConvGRU update block, flow head and upsampling mask (official `update_block`)."""
from __future__ import annotations

import torch
from torch import nn
import torch.nn.functional as F

from .config import RAFTStereoConfig
from .packed import conv_add, conv_relu


class ConvGRU(nn.Module):
    """3x3 convolutional GRU whose gates also take precomputed context terms (cz, cr, cq)."""

    def __init__(self, hidden_dim: int, input_dim: int) -> None:
        super().__init__()
        self.convz = nn.Conv2d(hidden_dim + input_dim, hidden_dim, 3, padding=1)
        self.convr = nn.Conv2d(hidden_dim + input_dim, hidden_dim, 3, padding=1)
        self.convq = nn.Conv2d(hidden_dim + input_dim, hidden_dim, 3, padding=1)

    def forward(self, h: torch.Tensor, context: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
                *inputs: torch.Tensor) -> torch.Tensor:
        """context: (cz, cr, cq), from the model's context_zqr_convs."""
        cz, cr, cq = context
        hx = torch.cat([h, *inputs], dim=1)
        z = torch.sigmoid(conv_add(self.convz, hx, cz))
        r = torch.sigmoid(conv_add(self.convr, hx, cr))
        q = torch.tanh(conv_add(self.convq, torch.cat([r * h, hx[:, h.shape[1]:]], dim=1), cq))
        return (1 - z) * h + z * q


class MotionEncoder(nn.Module):
    """Correlation and current flow to 128 motion features (126 learned + the 2-channel flow)."""

    def __init__(self, corr_channels: int) -> None:
        super().__init__()
        self.convc1 = nn.Conv2d(corr_channels, 64, 1)
        self.convc2 = nn.Conv2d(64, 64, 3, padding=1)
        self.convf1 = nn.Conv2d(2, 64, 7, padding=3)
        self.convf2 = nn.Conv2d(64, 64, 3, padding=1)
        self.conv = nn.Conv2d(128, 126, 3, padding=1)

    def forward(self, flow_x: torch.Tensor, corr: torch.Tensor) -> torch.Tensor:
        cor = conv_relu(self.convc2, conv_relu(self.convc1, corr))
        # The flow's y channel is always zero in stereo.
        flow = torch.cat([flow_x, torch.zeros_like(flow_x)], dim=1)
        flo = conv_relu(self.convf2, conv_relu(self.convf1, flow))
        out = conv_relu(self.conv, torch.cat([cor, flo], dim=1))
        return torch.cat([out, flow], dim=1)


class FlowHead(nn.Module):
    def __init__(self, input_dim: int, hidden_dim: int = 256) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(input_dim, hidden_dim, 3, padding=1)
        self.conv2 = nn.Conv2d(hidden_dim, 2, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The x-flow update only (the official y update is zeroed anyway)."""
        return self.conv2(conv_relu(self.conv1, x))[:, :1]


def pool2x(x: torch.Tensor) -> torch.Tensor:
    return F.avg_pool2d(x, 3, stride=2, padding=1)


def resize_to(x: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    return F.interpolate(x, like.shape[2:], mode='bilinear', align_corners=True)


class MultiLevelUpdate(nn.Module):
    """GRUs at 1/8, 1/16, 1/32 (official names gru08/16/32 whatever the actual scale), coarse to fine."""

    def __init__(self, config: RAFTStereoConfig) -> None:
        super().__init__()
        d32, d16, d08 = config.hidden_dims
        levels = config.n_gru_layers
        self.n_levels = levels
        self.encoder = MotionEncoder(config.corr_levels * (2 * config.corr_radius + 1))
        self.gru08 = ConvGRU(d08, 128 + d16 * (levels > 1))
        self.gru16 = ConvGRU(d16, d32 * (levels == 3) + d08)
        self.gru32 = ConvGRU(d32, d16)
        self.flow_head = FlowHead(d08)
        self.mask = nn.Sequential(nn.Conv2d(d08, 256, 3, padding=1), nn.ReLU(inplace=True),
                                  nn.Conv2d(256, config.downsample_factor ** 2 * 9, 1))

    def forward(self, net: list[torch.Tensor], context: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]],
                corr: torch.Tensor | None = None, flow_x: torch.Tensor | None = None,
                iter08: bool = True, iter16: bool = True, iter32: bool = True) -> None:
        """Advance the hidden states `net` (finest first) in place; iter08 needs corr and flow_x."""
        if iter32:
            net[2] = self.gru32(net[2], context[2], pool2x(net[1]))
        if iter16:
            coarser = (resize_to(net[2], net[1]),) if self.n_levels > 2 else ()
            net[1] = self.gru16(net[1], context[1], pool2x(net[0]), *coarser)
        if iter08:
            coarser = (resize_to(net[1], net[0]),) if self.n_levels > 1 else ()
            net[0] = self.gru08(net[0], context[0], self.encoder(flow_x, corr), *coarser)

    def upsample_mask(self, net08: torch.Tensor) -> torch.Tensor:
        """Convex-combination logits, scaled by 0.25 as official (it balanced gradients in training)."""
        return 0.25 * self.mask(net08)
