"""Our RAFT-Stereo against the official implementation's output on the same seeded weights and input.

The fixtures are the official forward's upsampled output (the x-flow = NEGATIVE disparity),
made by tools/make_raft_reference.py from a clone of princeton-vl/RAFT-Stereo.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from stereo_depth.raft import RAFTStereoEstimator
from stereo_depth.raft.testing import PARITY_CASES, seeded_model, seeded_pair

DATA = Path(__file__).parent / 'data' / 'raft'
# Measured largest difference: 1.6e-5 px (outputs up to 19.2 px), float32 round-off; 1e-4 leaves margin.
TOLERANCE_PX = 1e-4


@pytest.mark.parametrize('name', sorted(PARITY_CASES))
def test_model_equals_official_with_positive_sign(name):
    height, width, iters, seed = PARITY_CASES[name]
    official_flow = np.load(DATA / f'official_{name}.npy')
    left, right = (torch.from_numpy(image).permute(2, 0, 1)[None].float() for image in seeded_pair(height, width, seed))
    with torch.inference_mode():
        disparity = seeded_model(name)(left, right, iters).numpy()
    assert disparity.shape == official_flow.shape == (1, 1, height, width)
    assert np.abs(official_flow).max() > 5  # a non-trivial field (19.2 / 14.4 px)
    np.testing.assert_allclose(disparity, -official_flow, rtol=0, atol=TOLERANCE_PX)


@pytest.mark.parametrize('name', sorted(PARITY_CASES))
def test_estimator_speedups_keep_official_results(name):
    # The estimator folds BatchNorm and runs channels-last; it must still match the official output.
    height, width, iters, seed = PARITY_CASES[name]
    estimate = RAFTStereoEstimator(seeded_model(name), iters=iters)
    disparity = estimate(*seeded_pair(height, width, seed))
    np.testing.assert_allclose(disparity, -np.load(DATA / f'official_{name}.npy')[0, 0], rtol=0, atol=TOLERANCE_PX)
