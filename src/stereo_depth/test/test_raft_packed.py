"""Packed convolutions give the plain convolution's result, and autograd still works through them."""
from __future__ import annotations

import pytest
import torch
from torch import nn

from stereo_depth.raft.packed import pack_convolutions, PackedConv2d, packing_available

pytestmark = pytest.mark.skipif(not packing_available(), reason='this torch has no oneDNN')


@pytest.mark.parametrize('channels_last', [False, True])
def test_packed_convolution_equals_the_plain_one(channels_last):
    torch.manual_seed(0)
    conv = nn.Conv2d(16, 24, 3, padding=1, stride=2)
    x = torch.randn(2, 16, 20, 30)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    packed = PackedConv2d(conv)
    with torch.inference_mode():
        torch.testing.assert_close(packed(x), conv(x), rtol=0, atol=1e-6)
        torch.testing.assert_close(packed(x[:1]), conv(x[:1]), rtol=0, atol=1e-6)  # another shape, another packing


def test_with_autograd_it_is_a_plain_convolution_that_trains():
    model = pack_convolutions(nn.Sequential(nn.Conv2d(3, 4, 3, padding=1), nn.ReLU(), nn.Conv2d(4, 1, 1)))
    assert all(isinstance(model[i], PackedConv2d) for i in (0, 2))
    model(torch.randn(1, 3, 8, 8)).sum().backward()
    assert model[0].weight.grad is not None and model[0].weight.grad.abs().sum() > 0
