"""Checkpoints: the state dict (fp16) and the model configuration, so a path is all a user passes.

Our detectors, the torchvision baselines (`models.baselines`) and the base refiner's BaseNet each have their format.
"""
from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from weed_detector.models import BaselineConfig, BaselineDetector, BaseNet, BaseNetConfig, Detector, DetectorConfig

FORMAT = 'weedbot-detector/1'
BASELINE_FORMAT = 'weedbot-baseline/1'
BASE_NET_FORMAT = 'weedbot-base-net/1'   # the base refiner (weed_detector.base_refiner)
# format -> (configuration class, model class)
FAMILIES = {FORMAT: (DetectorConfig, Detector), BASELINE_FORMAT: (BaselineConfig, BaselineDetector),
            BASE_NET_FORMAT: (BaseNetConfig, BaseNet)}
# The checkpoints this package installs, by the short name users pass instead of a path
# (weights/MODEL_CARD.md says what each was trained on and how well it does).
SHIPPED_WEIGHTS = {
    'sim': 'mcs_yolov8_sim.pt',         # simulated beds: six weed species, crop, base keypoint
    'sesame': 'mcs_yolov8_sesame.pt',   # real sesame-field photos: crop and weed, no keypoint
    'sim-base': 'base_net_sim.pt',      # the base refiner for the sim detector's weeds (base_refiner)
}
DEFAULT_WEIGHTS = 'sim'
# The base refiner trained on a shipped detector's domain, by the detector's short name.
REFINER_OF = {'sim': 'sim-base'}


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


def refiner_for(detector_weights: str | Path, refiner: str) -> str:
    """The base refiner to run ('' for none) for the detector `detector_weights`.

    `refiner` itself; none for '' or 'none'; for 'auto' the shipped one trained on the domain of the
    shipped detector `detector_weights` resolves to (none for a user's own detector).
    """
    if refiner in ('', 'none'):
        return ''
    if refiner != 'auto':
        return refiner
    detector = resolve(detector_weights)
    return next((name for shipped, name in REFINER_OF.items() if detector == shipped_weights(shipped)), '')


def save(model: Detector | BaselineDetector, path: str | Path, **metadata) -> None:
    """Write weights as fp16 (half the size; inference casts back to fp32) with config and metadata."""
    state = {k: (v.half() if v.is_floating_point() else v) for k, v in model.state_dict().items()}
    format_name = next(name for name, (_, family) in FAMILIES.items() if isinstance(model, family))
    torch.save({'format': format_name, 'config': model.config.to_dict(), 'state_dict': state, 'metadata': metadata},
               Path(path))


KINDS = {'detector': (FORMAT, BASELINE_FORMAT), 'base refiner': (BASE_NET_FORMAT,)}


def load(path: str | Path, device: str = 'cpu', kind: str | None = None) -> tuple[nn.Module, dict]:
    """The model (a Detector, a BaselineDetector or a BaseNet) in eval mode on `device`, and its metadata.

    `path` may also be a shipped short name (`resolve`). `kind` ('detector' or 'base refiner'): what
    the caller runs; a checkpoint of the other kind is a ValueError that says so.
    """
    path = resolve(path)
    checkpoint = torch.load(path, map_location=device, weights_only=True)
    if not isinstance(checkpoint, dict) or checkpoint.get('format') not in FAMILIES:
        raise ValueError(f'{path} is not a weed_detector checkpoint (format {" or ".join(FAMILIES)})')
    if kind is not None and checkpoint['format'] not in KINDS[kind]:
        found = next(name for name, formats in KINDS.items() if checkpoint['format'] in formats)
        raise ValueError(f'{path} is a {found} checkpoint, not a {kind}')
    config_class, family = FAMILIES[checkpoint['format']]
    model = family(config_class.from_dict(checkpoint['config']))
    model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in checkpoint['state_dict'].items()})
    return model.to(device).eval(), checkpoint['metadata']
