"""RAFTStereoEstimator keeps the disparity-backend contract (stereo_depth/estimator.py)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from stereo_depth.estimator import median_seconds
from stereo_depth.raft import RAFTStereoEstimator, save
from stereo_depth.raft.padding import Padding
from stereo_depth.raft.testing import seeded_model, seeded_pair


@pytest.fixture(scope='module')
def estimate() -> RAFTStereoEstimator:
    return RAFTStereoEstimator(seeded_model('realtime'), iters=2, threads=2)


def test_full_resolution_float32_output_for_an_unpadded_size(estimate):
    left, right = seeded_pair(50, 70)
    disparity = estimate(left, right)
    assert disparity.shape == (50, 70) and disparity.dtype == np.float32
    assert np.isfinite(disparity).all()


def test_output_is_the_model_on_the_replicate_padded_pair_cropped_back(estimate):
    left, right = seeded_pair(50, 70)
    padding = Padding.for_size(50, 70, min_width=estimate.model.config.min_width)
    assert padding == Padding(left=13, right=13, top=7, bottom=7)  # to 64x96
    model = seeded_model('realtime')
    images = torch.from_numpy(np.stack([left, right])).permute(0, 3, 1, 2).float()
    with torch.inference_mode():
        expected = padding.crop(model(*padding.pad(images).split(1), iters=2))[0, 0].numpy()
    np.testing.assert_allclose(estimate(left, right), expected, rtol=0, atol=1e-4)  # measured 1e-5 (round-off)


def test_grey_pair_is_the_rgb_pair_with_replicated_channels(estimate):
    left, right = seeded_pair(64, 96)
    grey_left, grey_right = left[..., 0], right[..., 0]
    as_rgb = estimate(np.repeat(grey_left[..., None], 3, 2), np.repeat(grey_right[..., None], 3, 2))
    np.testing.assert_array_equal(estimate(grey_left, grey_right), as_rgb)


@pytest.mark.parametrize('right, message', [
    (np.zeros((50, 71, 3), np.uint8), 'differ in size'),
    (np.zeros((50, 70, 3), np.float32), 'must be uint8, got uint8 and float32'),
])
def test_bad_pairs_are_refused(estimate, right, message):
    left = np.zeros((50, 70, 3), np.uint8)
    with pytest.raises(ValueError, match=message):
        estimate(left, right)


def test_constructor_takes_a_weights_path_and_checks_arguments(tmp_path):
    save(seeded_model('realtime'), tmp_path / 'w.pt')
    estimator = RAFTStereoEstimator(tmp_path / 'w.pt', iters=1)
    assert estimator.name == 'raft-realtime' and estimator.iters == 1
    with pytest.raises(ValueError, match='iters must be at least 1'):
        RAFTStereoEstimator(tmp_path / 'w.pt', iters=0)


def test_median_seconds_times_a_call(estimate):
    pair = np.random.default_rng(0).integers(0, 256, (2, 64, 64, 3), dtype=np.uint8)
    assert 0 < median_seconds(estimate, pair[0], pair[1], repeats=1) < 30
