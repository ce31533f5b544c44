"""The RAFT-Stereo weights the package ships.

What they say about themselves, and their error on Motorcycle and Cones (real, never seen in
training) and on a simulated frame, with the bad-2 px figures measured for weights/MODEL_CARD.md
as bounds.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stereo_depth.metrics import disparity_metrics
from stereo_depth.raft import load, RAFTStereoEstimator
from stereo_depth.raft.checkpoint import shipped_weights, trained_on
from stereo_depth.stereo_data import cones, motorcycle
from weed_sim.bag_frames import read_frames


@pytest.fixture(scope='module')
def estimator():
    return RAFTStereoEstimator(shipped_weights(), iters=7, threads=2)


def test_the_file_is_small_and_says_what_it_was_trained_on():
    assert shipped_weights().stat().st_size < 25 * 2 ** 20
    model, metadata = load(shipped_weights())
    assert metadata['preset'] == 'realtime' and sum(p.numel() for p in model.parameters()) == 9_865_568
    assert metadata['data']['frames'] == 645 and metadata['steps'] == 2000
    assert metadata['validation']['epe'] < 0.2   # held-out simulated frames; MODEL_CARD.md has the figures


def test_the_estimator_says_what_its_weights_were_trained_on(estimator):
    # The disparity node logs this line at start.
    assert estimator.trained_on.startswith('weedbot realtime weights: 2000 steps on 645 frames of ')
    assert '(train split), held-out EPE 0.13' in estimator.trained_on
    assert trained_on({'source': 'official', 'path': '/x/raftstereo-realtime.pth', 'preset': 'realtime'}) == (
        'official RAFT-Stereo weights raftstereo-realtime.pth (realtime layout): trained by its authors (their README '
        'names the data)')


def test_motorcycle(estimator):
    sample = next(motorcycle())
    metrics = disparity_metrics(estimator(sample.left, sample.right), sample.disparity)
    # Measured (stereo-eval, 7 iterations): EPE 5.31 px, bad-2 54.3 % (SGBM: 0.86 px, 5.1 %): never saw a real image.
    assert metrics.bad2 < 0.60 and metrics.epe < 6.0 and metrics.density == 1.0


def test_cones(shared_data, estimator):
    sample = next(cones(shared_data))
    metrics = disparity_metrics(estimator(sample.left, sample.right), sample.disparity, sample.mask)
    # Measured (stereo-eval, 7 iterations, non-occluded pixels): EPE 2.20 px, bad-2 38.5 % (SGBM: 0.34 px, 2.1 %).
    assert metrics.bad2 < 0.43 and metrics.epe < 2.6


def test_a_simulated_frame_of_the_bundled_bag(estimator):
    frame = next(read_frames(Path(__file__).resolve().parents[3] / 'bags' / 'sim_static_300mm'))
    truth = frame.truth_disparity
    predicted = estimator(frame.left, frame.right)
    known = truth > 0
    error = np.abs(predicted[known] - truth[known])
    # Measured at 320x200 (a quarter of the camera's pixels; trained at half): EPE 0.278 px, bad-2 0.51 %,
    # every pixel predicted (SGBM on the same frame: 0.283 px and 0.76 % on the 88.9 % it predicts).
    assert error.mean() < 0.35 and np.mean(error > 2) < 0.01
