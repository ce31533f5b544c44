"""Speed presets of the disparity backends: how much matching work a pair gets, by name.

A preset fixes the settings that trade depth accuracy for time: the processing scale (the
fraction of the input resolution matched), SGBM's mode, block size and left-right check,
RAFT-Stereo's update iterations. Every preset's Table 9 depth error and time are in the
package README, so a user can pick one; each backend has a default. The disparity node, `stereo-bench --speed-presets`
and `localizer-accuracy --preset` take the same names. A setting given explicitly (a node
parameter that is not 0 or empty) wins over its preset's.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

from stereo_depth.sgbm import FARTHEST_DEPTH_M, NEAREST_DEPTH_M, search_window, SgbmConfig, SgbmEstimator


@dataclass(frozen=True)
class SpeedPreset:
    """The accuracy-for-time settings of one backend; `sgbm_*` only for SGBM, `iterations` only for RAFT-Stereo."""

    name: str
    backend: str                  # 'sgbm' or 'raft'
    processing_scale: float
    summary: str
    sgbm_mode: str = ''
    sgbm_block_size: int = 0
    sgbm_lr_check: bool = False
    iterations: int = 0

    def with_overrides(self, processing_scale: float = 0.0, iterations: int = 0, sgbm_mode: str = '',
                       sgbm_block_size: int = 0) -> SpeedPreset:
        """This preset with each setting that is given (not 0 or empty) replaced."""
        given = {'processing_scale': processing_scale, 'iterations': iterations, 'sgbm_mode': sgbm_mode,
                 'sgbm_block_size': sgbm_block_size}
        return replace(self, **{name: value for name, value in given.items() if value})


PRESETS: dict[str, SpeedPreset] = {preset.name: preset for preset in [
    SpeedPreset('full', 'sgbm', 1.0, 'full resolution, 3-way SGBM, 5 px blocks, left-right check (the settings '
                'before presets)', sgbm_mode='3way', sgbm_block_size=5, sgbm_lr_check=True),
    SpeedPreset('fast', 'sgbm', 1.0, 'as full without the left-right check (one matching pass instead of two)',
                sgbm_mode='3way', sgbm_block_size=5),
    SpeedPreset('fastest', 'sgbm', 1.0, 'as fast with 3 px blocks', sgbm_mode='3way', sgbm_block_size=3),
    SpeedPreset('half', 'sgbm', 0.5, 'as fast at half the resolution (a quarter of the pixels)', sgbm_mode='3way',
                sgbm_block_size=5),
    SpeedPreset('accurate-32', 'raft', 1.0, 'full resolution, 32 iterations (the paper)', iterations=32),
    SpeedPreset('full-7', 'raft', 1.0, "full resolution, 7 iterations (the realtime weights' training)",
                iterations=7),
    SpeedPreset('realtime-7', 'raft', 0.5, 'half the resolution, 7 iterations', iterations=7),
]}
DEFAULT_PRESETS = {'sgbm': 'fastest', 'raft': 'accurate-32'}
BACKENDS = tuple(DEFAULT_PRESETS)


def preset_names(backend: str | None = None) -> list[str]:
    """The presets of `backend` (all when None), in the order above."""
    return [name for name, preset in PRESETS.items() if backend in (None, preset.backend)]


def speed_preset(backend: str, name: str = '') -> SpeedPreset:
    """The preset `name` of `backend` ('' = its default); ValueError naming the choices otherwise."""
    if backend not in DEFAULT_PRESETS:
        raise ValueError(f'unknown disparity backend {backend!r}; choose one of {list(BACKENDS)}')
    preset = PRESETS.get(name or DEFAULT_PRESETS[backend])
    if preset is None or preset.backend != backend:
        raise ValueError(f'{name!r} is not a {backend} preset; choose one of {preset_names(backend)}')
    return preset


def preset_stage(preset: SpeedPreset, *, min_depth_m: float = NEAREST_DEPTH_M,
                 max_depth_m: float = FARTHEST_DEPTH_M, weights=None, threads: int | None = None,
                 device: str = 'cpu'):
    """A DisparityStage running `preset` (set its geometry with set_camera or set_stereo before use).

    SGBM's search window spans min_depth_m to max_depth_m (0: no far limit) at the matching size;
    RAFT-Stereo loads `weights` (a path, a RAFTStereo, or None for the shipped weights) once.
    """
    from stereo_depth.stage import DisparityStage

    if preset.backend == 'sgbm':
        def backend(stereo):
            return SgbmEstimator(SgbmConfig(*search_window(stereo, min_depth_m, max_depth_m), mode=preset.sgbm_mode,
                                            block_size=preset.sgbm_block_size, lr_check=preset.sgbm_lr_check))
        return DisparityStage(backend, preset.processing_scale)
    from stereo_depth.raft import RAFTStereoEstimator  # torch only for this backend
    from stereo_depth.raft.checkpoint import shipped_weights

    raft = RAFTStereoEstimator(shipped_weights() if weights is None else weights, iters=preset.iterations,
                               device=device, threads=threads)
    return DisparityStage(lambda stereo: raft, preset.processing_scale)
