"""Disparity metrics on hand-made arrays whose answers can be counted by hand."""
from __future__ import annotations

import math

import numpy as np
import pytest

from stereo_depth.metrics import disparity_metrics, mean_metrics

NAN = np.nan


def test_errors_over_valid_predictions_and_with_missing_counted_as_bad():
    truth = np.array([[10.0, 10.0, 10.0, 10.0],
                      [100.0, 100.0, NAN, np.inf]], np.float32)
    # errors: 0.5, 1.5, 2.5, missing | 4.0 (3 px but < 5 % of 100), 6.0 (> 3 px and > 5 %), no GT, no GT
    prediction = np.array([[10.5, 8.5, 12.5, NAN],
                           [104.0, 94.0, 50.0, 7.0]], np.float32)
    m = disparity_metrics(prediction, truth)
    assert m.evaluated_pixels == 6
    assert m.density == pytest.approx(5 / 6)
    assert m.epe == pytest.approx((0.5 + 1.5 + 2.5 + 4.0 + 6.0) / 5)
    assert (m.bad1, m.bad2, m.bad3) == pytest.approx((4 / 5, 3 / 5, 2 / 5))
    assert m.d1 == pytest.approx(1 / 5)  # only the 6 px error at 100 px is > 3 px and > 5 %
    assert (m.bad1_all, m.bad2_all, m.bad3_all) == pytest.approx((5 / 6, 4 / 6, 3 / 6))
    assert m.d1_all == pytest.approx(2 / 6)


def test_a_mask_restricts_the_evaluated_pixels():
    truth = np.full((2, 3), 20.0, np.float32)
    prediction = np.array([[20.0, 20.0, 20.0], [30.0, 30.0, 30.0]], np.float32)
    occluded_row_out = np.array([[True, True, True], [False, False, False]])
    assert disparity_metrics(prediction, truth).bad3 == pytest.approx(0.5)
    masked = disparity_metrics(prediction, truth, occluded_row_out)
    assert (masked.evaluated_pixels, masked.bad3, masked.epe) == (3, 0.0, 0.0)


def test_no_prediction_at_all_is_density_zero_and_everything_bad():
    truth = np.ones((4, 4), np.float32) * 5
    m = disparity_metrics(np.full((4, 4), NAN, np.float32), truth)
    assert m.density == 0.0 and m.bad2_all == 1.0 and m.d1_all == 1.0
    assert math.isnan(m.epe) and math.isnan(m.bad2)


def test_bad_inputs_are_refused_by_name():
    with pytest.raises(ValueError, match='differ in shape'):
        disparity_metrics(np.zeros((2, 2)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match='mask'):
        disparity_metrics(np.zeros((2, 2)), np.zeros((2, 2)), np.ones((3, 2), bool))
    with pytest.raises(ValueError, match='no pixel has ground truth'):
        disparity_metrics(np.zeros((2, 2)), np.full((2, 2), np.inf))


def test_scene_mean_weighs_each_scene_equally():
    assert mean_metrics([{'epe': 1.0, 'bad2': 0.1}, {'epe': 3.0, 'bad2': 0.3}]) == pytest.approx(
        {'epe': 2.0, 'bad2': 0.2})
    with pytest.raises(ValueError):
        mean_metrics([])
