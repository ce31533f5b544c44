"""Model complexity as the YOLO literature reports it: parameters and GFLOPs (2 x MACs)."""
from __future__ import annotations

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode


def parameter_count(model: nn.Module) -> int:
    """All parameters, trainable or not (as ultralytics' model.info counts them)."""
    return sum(p.numel() for p in model.parameters())


def gflops(model: nn.Module, image_size: int = 640) -> float:
    """Floating-point operations of one forward pass at image_size x image_size, in 1e9.

    torch's FlopCounterMode counts a multiply-accumulate as two operations, as the
    YOLO papers do; element-wise work (activations, BN, pooling) is not counted.
    """
    was_training = model.training
    model.eval()
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        model(torch.zeros(1, 3, image_size, image_size))
    model.train(was_training)
    return counter.get_total_flops() / 1e9
