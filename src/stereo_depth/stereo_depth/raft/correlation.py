"""All-pairs 1D correlation with a pooled pyramid, looked up around the current match.

Equivalent to the official CorrBlock1D (grid_sample, align_corners=True, zeros outside), but
the lookup is one gather of 2r+2 neighbours per level and a linear interpolation between
them, on a volume zero-padded by one column each side so out-of-range taps read zero.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F


class CorrelationPyramid:
    """Correlation of each left feature with every right feature of the same row.

    fmap1, fmap2: Bx D x H x W features of the left and right image (any memory format).
    Level l averages 2**l neighbouring right columns (width floor(W / 2**l)).
    """

    def __init__(self, fmap1: torch.Tensor, fmap2: torch.Tensor, levels: int, radius: int) -> None:
        batch, dim, height, width = fmap1.shape
        self.shape = (batch, height, width)
        self.radius = radius
        left = fmap1.permute(0, 2, 3, 1).reshape(batch * height, width, dim)
        right = fmap2.permute(0, 2, 1, 3).reshape(batch * height, dim, fmap2.shape[3])
        volume = torch.bmm(left, right).view(batch * height * width, -1) / math.sqrt(dim)
        padded, widths = [], []
        for _ in range(levels):
            widths.append(volume.shape[1])
            padded.append(F.pad(volume, (1, 1)))
            volume = F.avg_pool1d(volume[:, None], 2, 2)[:, 0] if volume.shape[1] >= 2 else volume[:, :0]
        # All levels side by side in one row per left pixel, so a lookup is a single gather.
        self.volume = torch.cat(padded, dim=1)
        device = fmap1.device
        starts = torch.tensor([0] + [w + 2 for w in widths[:-1]], device=device).cumsum(0)
        self._start = starts.view(1, levels, 1)
        self._last = torch.tensor(widths, device=device).view(1, levels, 1) + 1
        self._scale = torch.tensor([2.0 ** -level for level in range(levels)], device=device).view(1, levels, 1)
        self._taps = torch.arange(-radius, radius + 2, device=device).view(1, 1, -1)
        self._columns = torch.arange(width, device=device, dtype=fmap1.dtype).view(1, 1, width)

    @property
    def channels(self) -> int:
        return self._scale.shape[1] * (2 * self.radius + 1)

    def __call__(self, flow_x: torch.Tensor) -> torch.Tensor:
        """Bx(levels*(2r+1))xHxW correlations at x + flow_x + k, k in [-r, r] (level-major, channels-last).

        flow_x: Bx1xHxW x-flow (negative disparity) at the feature resolution.
        """
        batch, height, width = self.shape
        centre = (flow_x.reshape(batch, height, width) + self._columns).reshape(-1, 1, 1) * self._scale
        floor = centre.floor()
        fraction = centre - floor
        # Padded index of each tap; -1 and width land in the zero columns, as does anything beyond.
        index = (floor.long() + self._taps + 1).clamp_(min=torch.zeros_like(self._last), max=self._last)
        values = self.volume.gather(1, (index + self._start).flatten(1)).view(index.shape)
        taps = torch.lerp(values[..., :-1], values[..., 1:], fraction)
        return taps.view(batch, height, width, -1).permute(0, 3, 1, 2)
