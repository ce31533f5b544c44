"""Pinhole geometry against hand-computed points, and the hand-eye transform's validation and round trip."""
from __future__ import annotations

import numpy as np
import pytest

from localizer.geometry import RectifiedCamera, box_pixel_slices
from localizer.hand_eye import HandEye, HandEyeError

CAMERA = RectifiedCamera(width=200, height=100, fx=100.0, fy=110.0, cx=99.5, cy=49.5, baseline_m=0.02)


def rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_disparity_to_depth_and_back_projection_by_hand():
    # Z = fx B / d = 100 * 0.02 / 5 = 0.4 m; invalid disparities (0, negative, NaN, inf) give NaN.
    depth = CAMERA.depth_from_disparity(np.array([5.0, 0.0, -1.0, np.nan, np.inf]))
    assert depth[0] == pytest.approx(0.4) and np.all(np.isnan(depth[1:]))
    # u = cx + 100 px is x = Z at fx = 100; v = cy - 55 px is y = -Z / 2 at fy = 110.
    point = CAMERA.back_project(199.5, -5.5, 2.0)
    np.testing.assert_allclose(point, [2.0, -1.0, 2.0])
    np.testing.assert_allclose(CAMERA.project(point), [199.5, -5.5])
    np.testing.assert_allclose(CAMERA.ray(99.5, 49.5), [0.0, 0.0, 1.0])


def test_camera_from_a_projection_matrix():
    camera = RectifiedCamera.from_projection(640, 400, [380.0, 0, 319.5, 0, 0, 381.0, 199.5, 0, 0, 0, 1, 0], 0.02)
    assert (camera.fx, camera.fy, camera.cx, camera.cy) == (380.0, 381.0, 319.5, 199.5)
    with pytest.raises(ValueError, match='baseline'):
        RectifiedCamera.from_projection(640, 400, [380.0, 0, 319.5, 0, 0, 381.0, 199.5, 0, 0, 0, 1, 0], -0.02)


def test_box_pixels_use_centre_membership_and_are_clipped():
    rows, cols = box_pixel_slices((10.0, 20.0, 14.0, 22.0), 200, 100)   # centres 10.5 .. 13.5, 20.5 .. 21.5
    assert (cols.start, cols.stop, rows.start, rows.stop) == (10, 14, 20, 22)
    rows, cols = box_pixel_slices((-5.0, 90.0, 3.0, 130.0), 200, 100)
    assert (cols.start, cols.stop, rows.start, rows.stop) == (0, 3, 90, 100)
    rows, cols = box_pixel_slices((250.0, 10.0, 260.0, 20.0), 200, 100)   # off the image: empty
    assert cols.start >= cols.stop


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
