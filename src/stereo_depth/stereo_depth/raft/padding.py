"""Pad images to the model's size multiple and crop results back, as the official demo does.

The official InputPadder(divis_by=32) splits the padding evenly (the odd pixel right/bottom)
and replicates the border pixels.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F


def _split(size: int, multiple: int, minimum: int) -> tuple[int, int]:
    padded = max(-(-size // multiple) * multiple, -(-minimum // multiple) * multiple)
    extra = padded - size
    return extra // 2, extra - extra // 2


@dataclass(frozen=True)
class Padding:
    """Pixels added on each side: (left, right, top, bottom), F.pad's order."""

    left: int
    right: int
    top: int
    bottom: int

    @classmethod
    def for_size(cls, height: int, width: int, multiple: int = 32, min_width: int = 0) -> Padding:
        """Padding that makes HxW multiples of `multiple`, the width at least `min_width`."""
        return cls(*_split(width, multiple, min_width), *_split(height, multiple, 0))

    def pad(self, images: torch.Tensor) -> torch.Tensor:
        """The BxCxHxW images with replicated borders."""
        return F.pad(images, (self.left, self.right, self.top, self.bottom), mode='replicate')

    def crop(self, padded: torch.Tensor) -> torch.Tensor:
        """The original HxW window of a padded ...xHxW tensor."""
        height, width = padded.shape[-2:]
        return padded[..., self.top:height - self.bottom, self.left:width - self.right]
