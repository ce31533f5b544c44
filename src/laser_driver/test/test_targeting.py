"""Target choice under each policy, and prediction of a moving target."""
from __future__ import annotations

import numpy as np
import pytest

from laser_driver.targeting import Candidate, choose, predict, visiting_order


def candidate(track_id: int, score: float, pan: float, tilt: float) -> Candidate:
    return Candidate(track_id, score, np.zeros(3), np.zeros(3), 0, (pan, tilt))


TARGETS = [candidate(1, 0.6, 0.30, 0.0), candidate(2, 0.9, -0.20, 0.0), candidate(3, 0.7, 0.05, 0.02)]


def test_each_policy_picks_its_target():
    assert choose(TARGETS, 'highest_score', (0.0, 0.0)).track_id == 2
    assert choose(TARGETS, 'nearest', (0.0, 0.0)).track_id == 3
    # From pan 0.28 the order 1, 3, 2 travels 0.02 + 0.25 + 0.25 = 0.52 rad; starting at the nearest-
    # but-one (3, 1, 2) costs 0.23 + 0.25 + 0.50 = 0.98 rad.
    assert [c.track_id for c in visiting_order((0.28, 0.0), TARGETS)] == [1, 3, 2]
    assert choose(TARGETS, 'shortest_path', (0.28, 0.0)).track_id == 1
    assert choose([], 'nearest', (0.0, 0.0)) is None
    with pytest.raises(ValueError, match='unknown targeting policy'):
        choose(TARGETS, 'random', (0.0, 0.0))


def test_a_long_list_falls_back_to_nearest_neighbour_order():
    row = [candidate(k, 0.5, 0.05 * k, 0.0) for k in range(1, 12)]
    order = visiting_order((0.0, 0.0), row[::-1])
    assert [c.track_id for c in order] == list(range(1, 12))


def test_prediction_moves_the_point_at_its_velocity():
    later = predict(np.array([0.0, 0.0, 0.3]), np.array([0.05, 0.0, 0.0]), 1_000_000_000, 1_200_000_000)
    np.testing.assert_allclose(later, [0.01, 0.0, 0.3])
