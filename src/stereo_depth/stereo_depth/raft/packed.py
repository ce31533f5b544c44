"""Convolutions with their weights in oneDNN's own layout, reordered once instead of on every call.

Eager torch hands oneDNN the plain weight tensor, which it reorders to its blocked layout on
every call: for the small feature maps of the update loop that reordering costs about as much
as the convolution itself. `pack_convolutions` swaps every nn.Conv2d of an inference copy for
a PackedConv2d that keeps the reordered weight per input shape. The arithmetic is oneDNN's
either way, so the outputs are the same; with autograd on, or off the CPU, it is a plain Conv2d.
"""
from __future__ import annotations

import torch
from torch import nn
import torch.nn.functional as F


def packing_available() -> bool:
    """Whether this torch has the oneDNN operators (CPU builds with mkldnn)."""
    return torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, '_convolution_pointwise')


class PackedConv2d(nn.Module):
    """An nn.Conv2d (zero padding) for inference whose weight oneDNN reorders once per input shape."""

    def __init__(self, conv: nn.Conv2d) -> None:
        super().__init__()
        if conv.padding_mode != 'zeros' or isinstance(conv.padding, str):
            raise ValueError(f'cannot pack {conv}: only explicit zero padding')
        self.weight, self.bias = conv.weight, conv.bias
        self.stride, self.padding = list(conv.stride), list(conv.padding)
        self.dilation, self.groups = list(conv.dilation), conv.groups
        self.out_channels = conv.out_channels
        self._packed: dict[tuple[int, ...], torch.Tensor] = {}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return conv_relu(self, x, relu=False)

    def _plain(self, x: torch.Tensor) -> bool:
        return torch.is_grad_enabled() or x.device.type != 'cpu' or x.dtype != torch.float32

    def _weight_for(self, x: torch.Tensor) -> torch.Tensor:
        shape = tuple(x.shape)
        packed = self._packed.get(shape)
        if packed is None:
            packed = self._packed[shape] = torch._C._nn.mkldnn_reorder_conv2d_weight(
                self.weight.detach().to_mkldnn(), self.padding, self.stride, self.dilation, self.groups, list(shape))
        return packed


def conv_relu(conv: nn.Module, x: torch.Tensor, relu: bool = True) -> torch.Tensor:
    """relu(conv(x)) (or conv(x)); one oneDNN call, the ReLU applied to the result in place, for a PackedConv2d."""
    if not isinstance(conv, PackedConv2d) or conv._plain(x):
        y = conv(x) if not isinstance(conv, PackedConv2d) else F.conv2d(
            x, conv.weight, conv.bias, conv.stride, conv.padding, conv.dilation, conv.groups)
        return F.relu(y) if relu else y
    return torch.ops.mkldnn._convolution_pointwise(x, conv._weight_for(x), conv.bias, conv.padding, conv.stride,
                                                   conv.dilation, conv.groups, 'relu' if relu else 'none',
                                                   [None] if relu else [], '')


def conv_add(conv: nn.Module, x: torch.Tensor, other: torch.Tensor) -> torch.Tensor:
    """conv(x) + other; the sum made by oneDNN as it writes the result, for a PackedConv2d."""
    if not isinstance(conv, PackedConv2d) or conv._plain(x):
        return conv(x) + other
    return torch.ops.mkldnn._convolution_pointwise.binary(
        x, other, conv._weight_for(x), conv.bias, conv.padding, conv.stride, conv.dilation, conv.groups, 'add',
        None, None, [], None)


def pack_convolutions(model: nn.Module) -> nn.Module:
    """`model` (an inference copy, changed in place) with every nn.Conv2d packed; unchanged without oneDNN."""
    if not packing_available():
        return model
    for module in list(model.modules()):
        for name, child in module.named_children():
            if type(child) is nn.Conv2d:
                setattr(module, name, PackedConv2d(child))
    return model
