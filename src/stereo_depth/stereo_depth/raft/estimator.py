"""RAFT-Stereo behind the disparity-backend contract of stereo_depth/estimator.py."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from .checkpoint import load, trained_on
from .config import RAFTStereoConfig
from .model import fold_batch_norm, RAFTStereo
from .packed import pack_convolutions
from .padding import Padding
from ..estimator import check_pair


def _to_tensor(image: np.ndarray, device: torch.device) -> torch.Tensor:
    if image.ndim == 2:
        image = image[..., None]
    if image.shape[2] == 1:  # grey: the network was trained on RGB, so replicate the channel
        image = np.repeat(image, 3, axis=2)
    return torch.tensor(image, device=device).permute(2, 0, 1)[None].float()  # a copy: inputs may be read-only


class RAFTStereoEstimator:
    """uint8 RGB (or grey) rectified pair in, HxW float32 positive disparity (px) out, full resolution.

    model: a RAFTStereo, or a weights path (official .pth or ours; see checkpoint.load).
    config: preset name or configuration for official files whose layout is ambiguous (else inferred).
    iters: update iterations per pair (default the model config's: 32, realtime 7).
    device: torch device; threads: torch CPU threads (None leaves torch's setting).
    RAFT-Stereo gives a value everywhere, so the output has no NaN.
    `metadata` is the weights file's (checkpoint.load; empty for a model passed in), `trained_on` what it
    says of their training.
    """

    def __init__(self, model: RAFTStereo | str | Path, config: RAFTStereoConfig | str | None = None,
                 iters: int | None = None, device: str = 'cpu', threads: int | None = None) -> None:
        if threads is not None:
            if threads < 1:
                raise ValueError(f'threads must be at least 1, got {threads}')
            torch.set_num_threads(threads)
        self.device = torch.device(device)
        self.metadata: dict = {}
        if not isinstance(model, RAFTStereo):
            model, self.metadata = load(model, config)
        self.trained_on = trained_on(self.metadata)
        # Folded BatchNorm, channels-last convolutions and weights kept in oneDNN's layout are faster on
        # CPU; results agree with the plain model to float32 round-off (test_raft_parity.py).
        self.model = fold_batch_norm(model).to(self.device, memory_format=torch.channels_last)
        if self.device.type == 'cpu':
            pack_convolutions(self.model)
        self.iters = model.config.iters if iters is None else iters
        if self.iters < 1:
            raise ValueError(f'iters must be at least 1, got {self.iters}')
        self.name = 'raft-realtime' if model.config.shared_backbone else 'raft-stereo'

    def __call__(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        check_pair(left, right)
        padding = Padding.for_size(*left.shape[:2], min_width=self.model.config.min_width)
        images = padding.pad(torch.cat([_to_tensor(left, self.device), _to_tensor(right, self.device)]))
        images = images.contiguous(memory_format=torch.channels_last)
        with torch.inference_mode():
            disparity = self.model(images[:1], images[1:], self.iters)
        return padding.crop(disparity)[0, 0].float().cpu().numpy()
