"""Weights in and out: official RAFT-Stereo .pth files unchanged, and our own checkpoint format.

Official files (raftstereo-middlebury/-eth3d/-sceneflow/-realtime.pth) are plain state_dicts,
usually saved through DataParallel (keys prefixed 'module.'); both forms load strictly. Ours is
one file with the fp16 state dict, the configuration and a metadata dict.
"""
from __future__ import annotations

from pathlib import Path

import torch

from .config import preset, PRESETS, RAFTStereoConfig
from .model import RAFTStereo

FORMAT = 'weedbot-raft-stereo/1'
SHIPPED_WEIGHTS = 'raft_stereo_realtime_sim.pt'
_PREFIX = 'module.'


def shipped_weights() -> Path:
    """The RAFT-Stereo checkpoint this package installs: realtime preset trained on simulated scenes.

    weights/MODEL_CARD.md says on what and how well.
    """
    from ament_index_python.packages import get_package_share_directory  # only this lookup needs ROS paths

    return Path(get_package_share_directory('stereo_depth')) / 'weights' / SHIPPED_WEIGHTS


def trained_on(metadata: dict) -> str:
    """One line on what weights were trained on, from `load`'s metadata, for a node's start-up log."""
    if metadata.get('source') == 'official':
        return (f"official RAFT-Stereo weights {Path(metadata.get('path', '')).name} ({metadata.get('preset', '?')} "
                'layout): trained by its authors (their README names the data)')
    if metadata.get('source') != 'weedbot':
        return 'weights passed in as a model: training not recorded'
    data, validation = metadata.get('data', {}), metadata.get('validation', {})
    text = (f"weedbot {metadata.get('preset', '?')} weights: {metadata.get('steps', '?')} steps on "
            f"{data.get('frames', '?')} frames of {data.get('path', '?')} ({data.get('split', '?')} split)")
    if 'epe' in validation:
        text += f", held-out EPE {validation['epe']:.3f} px on {validation.get('frames', '?')} frames"
    return text


def _layout(state: dict[str, torch.Tensor]) -> dict[str, tuple[int, ...]]:
    return {k: tuple(v.shape) for k, v in state.items()}


def _empty_model(config: RAFTStereoConfig) -> RAFTStereo:
    """The module tree without allocating or initialising weights (loading assigns them)."""
    with torch.device('meta'):
        return RAFTStereo(config)


def layout_mismatches(state: dict[str, torch.Tensor], config: RAFTStereoConfig, limit: int = 5) -> list[str]:
    """The first `limit` differences between a state dict and the layout `config` builds (empty: it fits)."""
    expected = _layout(_empty_model(config).state_dict())
    given = _layout(state)
    problems = [f'missing {k}' for k in expected if k not in given]
    problems += [f'unexpected {k}' for k in given if k not in expected]
    problems += [f'{k}: checkpoint {list(given[k])} vs model {list(expected[k])}'
                 for k in expected if k in given and given[k] != expected[k]]
    return problems[:limit]


def official_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """An official checkpoint's tensors with any DataParallel 'module.' prefix removed."""
    state = torch.load(Path(path), map_location='cpu', weights_only=True)
    if isinstance(state, dict) and isinstance(state.get('state_dict'), dict):
        state = state['state_dict']
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f'{path} is neither a RAFT-Stereo state_dict nor a {FORMAT} checkpoint')
    return {k.removeprefix(_PREFIX): v for k, v in state.items()}


def infer_config(state: dict[str, torch.Tensor], source: str = 'checkpoint') -> tuple[str, RAFTStereoConfig]:
    """The preset whose layout the state dict has; ValueError naming the first mismatches otherwise."""
    report = []
    for name, config in PRESETS.items():
        problems = layout_mismatches(state, config)
        if not problems:
            return name, config
        report.append(f"preset '{name}': " + '; '.join(problems))
    raise ValueError(f'{source} matches no RAFT-Stereo preset (give its options explicitly):\n  '
                     + '\n  '.join(report))


def load(path: str | Path, config: RAFTStereoConfig | str | None = None,
         device: str | torch.device = 'cpu') -> tuple[RAFTStereo, dict]:
    """The model in eval mode on `device`, and metadata ({'source', 'preset'?, ...}).

    path: an official .pth (with or without 'module.') or a checkpoint written by `save`.
    config: a preset name or configuration for official files; inferred from the layout when None.
        For our format the stored configuration is used (a given one must agree in layout).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f'no weights file at {path}')
    checkpoint = torch.load(path, map_location='cpu', weights_only=True)
    if isinstance(checkpoint, dict) and checkpoint.get('format') == FORMAT:
        stored = RAFTStereoConfig.from_dict(checkpoint['config'])
        state = {k: v.float() if v.is_floating_point() else v for k, v in checkpoint['state_dict'].items()}
        metadata = dict(checkpoint['metadata'], source='weedbot')
        config = stored if config is None else (preset(config) if isinstance(config, str) else config)
        # Iterations are a run-time choice; only the layout must agree with the stored model.
        if config != stored and layout_mismatches(state, config):
            raise ValueError(f'{path} holds a model of configuration {stored.to_dict()}, not {config.to_dict()}')
    else:
        state = official_state_dict(path)
        metadata = {'source': 'official', 'path': str(path)}
        if config is None:
            metadata['preset'], config = infer_config(state, str(path))
        elif isinstance(config, str):
            metadata['preset'], config = config, preset(config)
    problems = layout_mismatches(state, config)
    if problems:
        raise ValueError(f'{path} does not fit RAFT-Stereo {config.to_dict()}: ' + '; '.join(problems))
    model = _empty_model(config)
    model.load_state_dict(state, strict=True, assign=True)
    return model.to(device).eval(), metadata


def save(model: RAFTStereo, path: str | Path, **metadata) -> None:
    """Write fp16 weights (half the size; loading casts back to fp32) with the config and metadata."""
    state = {k: (v.half() if v.is_floating_point() else v) for k, v in model.state_dict().items()}
    torch.save({'format': FORMAT, 'config': model.config.to_dict(), 'state_dict': state, 'metadata': metadata},
               Path(path))
