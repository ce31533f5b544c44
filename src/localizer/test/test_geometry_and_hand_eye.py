"""The hand-eye transform against a known one, its validation and its YAML round trip.

The pinhole geometry the localizer uses is weed_common.stereo's, tested there.
"""
from __future__ import annotations

import numpy as np
import pytest

from localizer.hand_eye import HandEye, HandEyeError


def rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_hand_eye_round_trip_and_known_transform():
    matrix = np.eye(4)
    matrix[:3, :3] = rotation_z(np.pi / 2)
    matrix[:3, 3] = [0.1, -0.2, 0.3]
    hand_eye = HandEye(matrix, 'laser_link', 'cam')
    # R_z(90°) maps x to y: (1, 0, 0) -> (0, 1, 0), then the translation.
    np.testing.assert_allclose(hand_eye.to_laser(np.array([1.0, 0.0, 0.0])), [0.1, 0.8, 0.3], atol=1e-12)
    points = np.random.default_rng(0).uniform(-1, 1, (10, 3))
    np.testing.assert_allclose(hand_eye.to_camera(hand_eye.to_laser(points)), points, atol=1e-12)
    np.testing.assert_allclose(hand_eye.rotate_to_laser(np.array([0.0, 1.0, 0.0])), [-1.0, 0.0, 0.0], atol=1e-12)


def test_hand_eye_yaml_round_trip(tmp_path):
    matrix = np.eye(4)
    matrix[:3, :3] = rotation_z(0.3)
    matrix[:3, 3] = [0.01, 0.02, 0.03]
    HandEye(matrix, 'laser_link', 'cam').save(tmp_path / 'he.yaml')
    loaded = HandEye.load(tmp_path / 'he.yaml')
    np.testing.assert_allclose(loaded.matrix, matrix)
    assert (loaded.parent_frame, loaded.child_frame) == ('laser_link', 'cam')


@pytest.mark.parametrize('change, message', [
    (lambda m: m.__setitem__((0, 0), 1.01), 'not orthonormal'),
    (lambda m: m.__setitem__((2, 2), -1.0), 'determinant -1'),
    (lambda m: m.__setitem__((3, 0), 0.5), 'last row'),
    (lambda m: m.__setitem__((1, 3), np.nan), 'NaN'),
])
def test_invalid_hand_eye_matrices_are_refused(change, message):
    matrix = np.eye(4)
    change(matrix)
    with pytest.raises(HandEyeError, match=message):
        HandEye(matrix)


def test_unreadable_hand_eye_files_name_the_problem(tmp_path):
    with pytest.raises(HandEyeError, match='cannot read'):
        HandEye.load(tmp_path / 'missing.yaml')
    (tmp_path / 'short.yaml').write_text('matrix: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n')
    with pytest.raises(HandEyeError, match='4x4'):
        HandEye.load(tmp_path / 'short.yaml')
    (tmp_path / 'text.yaml').write_text('frame: x\n')
    with pytest.raises(HandEyeError, match='matrix'):
        HandEye.load(tmp_path / 'text.yaml')
