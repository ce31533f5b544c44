"""Speed presets: names per backend, explicit settings over the preset's, and the stage each one runs."""
from __future__ import annotations

import numpy as np
import pytest

from stereo_depth.presets import DEFAULT_PRESETS, preset_names, preset_stage, PRESETS, speed_preset
from weed_common.stereo import OAK_D_SR


def test_every_backend_has_its_default_and_only_its_own_presets():
    for backend, default in DEFAULT_PRESETS.items():
        assert speed_preset(backend) == PRESETS[default] and PRESETS[default].backend == backend
        assert all(speed_preset(backend, name).backend == backend for name in preset_names(backend))
    assert set(preset_names()) == set(preset_names('sgbm')) | set(preset_names('raft'))
    for preset in PRESETS.values():
        assert 0.1 <= preset.processing_scale <= 1
        assert (preset.iterations > 0) == (preset.backend == 'raft')
        assert (preset.sgbm_block_size % 2 == 1 and preset.sgbm_mode) if preset.backend == 'sgbm' else True


def test_a_wrong_name_is_refused_naming_the_choices():
    with pytest.raises(ValueError, match=r"'realtime-7' is not a sgbm preset; choose one of \['full'"):
        speed_preset('sgbm', 'realtime-7')
    with pytest.raises(ValueError, match='unknown disparity backend'):
        speed_preset('elas')


def test_given_settings_replace_the_presets_and_unset_ones_keep_it():
    fast = PRESETS['half']
    assert fast.with_overrides() == fast
    changed = fast.with_overrides(processing_scale=0.8, sgbm_block_size=7)
    assert (changed.processing_scale, changed.sgbm_block_size, changed.sgbm_mode) == (0.8, 7, fast.sgbm_mode)
    assert PRESETS['realtime-7'].with_overrides(iterations=12).iterations == 12


def test_a_preset_stage_matches_at_its_scale_with_its_sgbm_settings():
    half = PRESETS['half']
    stage = preset_stage(half)
    stage.set_stereo(OAK_D_SR.resized(320, 200))
    assert stage.matching_geometry().width == 160
    config = stage.estimator.config
    assert (config.mode, config.block_size, config.lr_check) == (half.sgbm_mode, half.sgbm_block_size, False)
    assert preset_stage(PRESETS['full']).scale == 1.0
    rng = np.random.default_rng(3)
    right = rng.integers(0, 255, (200, 320, 3), dtype=np.uint8)
    left = np.roll(right, 8, axis=1)    # 8 px of disparity everywhere
    disparity = stage(left, right)
    assert disparity.shape == (200, 320)
    assert np.nanmedian(disparity[:, 100:]) == pytest.approx(8, abs=0.5)
