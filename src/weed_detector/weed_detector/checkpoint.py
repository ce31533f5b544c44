"""Checkpoints: the state dict (fp16) and the model configuration, so a path is all a user passes."""
from __future__ import annotations

from pathlib import Path

import torch

from weed_detector.models import Detector, DetectorConfig

FORMAT = 'weedbot-detector/1'
SHIPPED_WEIGHTS = 'mcs_yolov8_sim.pt'


def shipped_weights() -> Path:
    """The MCS-YOLOv8 checkpoint this package installs: trained on simulated scenes (weights/MODEL_CARD.md)."""
    from ament_index_python.packages import get_package_share_directory  # only this lookup needs ROS paths

    return Path(get_package_share_directory('weed_detector')) / 'weights' / SHIPPED_WEIGHTS


def save(model: Detector, path: str | Path, **metadata) -> None:
    """Write weights as fp16 (half the size; inference casts back to fp32) with config and metadata."""
    state = {k: (v.half() if v.is_floating_point() else v) for k, v in model.state_dict().items()}
    torch.save({'format': FORMAT, 'config': model.config.to_dict(), 'state_dict': state, 'metadata': metadata},
               Path(path))


def load(path: str | Path, device: str = 'cpu') -> tuple[Detector, dict]:
    """The model in eval mode on `device`, and the metadata it was saved with."""
    checkpoint = torch.load(Path(path), map_location=device, weights_only=True)
    if not isinstance(checkpoint, dict) or checkpoint.get('format') != FORMAT:
        raise ValueError(f'{path} is not a weed_detector checkpoint (format {FORMAT})')
    model = Detector(DetectorConfig.from_dict(checkpoint['config']))
    model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in checkpoint['state_dict'].items()})
    return model.to(device).eval(), checkpoint['metadata']
