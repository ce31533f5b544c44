"""Checkpoints: the state dict (fp16) and the model configuration, so a path is all a user passes.

Our detectors and the torchvision baselines (`models.baselines`) each have their format.
"""
from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from weed_detector.models import BaselineConfig, BaselineDetector, Detector, DetectorConfig

FORMAT = 'weedbot-detector/1'
BASELINE_FORMAT = 'weedbot-baseline/1'
# format -> (configuration class, model class)
FAMILIES = {FORMAT: (DetectorConfig, Detector), BASELINE_FORMAT: (BaselineConfig, BaselineDetector)}
# The checkpoints this package installs, by the short name users pass instead of a path
# (weights/MODEL_CARD.md says what each was trained on and how well it does).
SHIPPED_WEIGHTS = {
    'sim': 'mcs_yolov8_sim.pt',         # simulated beds: six weed species, crop, base keypoint
    'sesame': 'mcs_yolov8_sesame.pt',   # real sesame-field photos: crop and weed, no keypoint
}
DEFAULT_WEIGHTS = 'sim'


def shipped_weights(name: str = DEFAULT_WEIGHTS) -> Path:
    """The installed checkpoint of that short name."""
    from ament_index_python.packages import get_package_share_directory  # only this lookup needs ROS paths

    if name not in SHIPPED_WEIGHTS:
        raise ValueError(f"no shipped weights named '{name}' (shipped: {', '.join(SHIPPED_WEIGHTS)})")
    return Path(get_package_share_directory('weed_detector')) / 'weights' / SHIPPED_WEIGHTS[name]


def resolve(weights: str | Path) -> Path:
    """A checkpoint path from what a user passes: a shipped short name, a path, or '' (the default weights)."""
    weights = str(weights)
    if not weights or weights in SHIPPED_WEIGHTS:
        return shipped_weights(weights or DEFAULT_WEIGHTS)
    path = Path(weights)
    if not path.exists() and not path.suffix:
        raise ValueError(f"'{weights}' is neither a checkpoint file nor a shipped weights name "
                         f"({', '.join(SHIPPED_WEIGHTS)})")
    return path


def save(model: Detector | BaselineDetector, path: str | Path, **metadata) -> None:
    """Write weights as fp16 (half the size; inference casts back to fp32) with config and metadata."""
    state = {k: (v.half() if v.is_floating_point() else v) for k, v in model.state_dict().items()}
    format_name = next(name for name, (_, family) in FAMILIES.items() if isinstance(model, family))
    torch.save({'format': format_name, 'config': model.config.to_dict(), 'state_dict': state, 'metadata': metadata},
               Path(path))


def load(path: str | Path, device: str = 'cpu') -> tuple[nn.Module, dict]:
    """The model (a Detector or a BaselineDetector) in eval mode on `device`, and its metadata.

    `path` may also be a shipped short name (`resolve`).
    """
    path = resolve(path)
    checkpoint = torch.load(path, map_location=device, weights_only=True)
    if not isinstance(checkpoint, dict) or checkpoint.get('format') not in FAMILIES:
        raise ValueError(f'{path} is not a weed_detector checkpoint (format {" or ".join(FAMILIES)})')
    config_class, family = FAMILIES[checkpoint['format']]
    model = family(config_class.from_dict(checkpoint['config']))
    model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in checkpoint['state_dict'].items()})
    return model.to(device).eval(), checkpoint['metadata']
