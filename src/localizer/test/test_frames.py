"""The static frame tree's maths: rotations, quaternions and the direction of each transform."""
from __future__ import annotations

import math

import numpy as np
import pytest

from localizer.frames import (camera_tree, invert_rigid, matrix_from_translation_quaternion, matrix_from_xyz_rpy,
                              quaternion_from_rotation, rotation_from_rpy)
from localizer.hand_eye import HandEye


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def test_rpy_is_about_fixed_axes_x_then_y_then_z():
    # A point on x, rolled (about x) stays; pitched by +90 deg (about y) goes to -z; then yawed.
    assert np.allclose(rotation_from_rpy(0.3, 0.0, 0.0) @ [1, 0, 0], [1, 0, 0])
    assert np.allclose(rotation_from_rpy(0.0, math.pi / 2, 0.0) @ [1, 0, 0], [0, 0, -1])
    assert np.allclose(rotation_from_rpy(0.0, 0.0, math.pi / 2) @ [1, 0, 0], [0, 1, 0])
    roll, pitch, yaw = 0.1, -0.7, 2.0
    rx = rotation_from_rpy(roll, 0, 0)
    ry = rotation_from_rpy(0, pitch, 0)
    rz = rotation_from_rpy(0, 0, yaw)
    assert np.allclose(rotation_from_rpy(roll, pitch, yaw), rz @ ry @ rx, atol=1e-15)


def test_the_default_mount_looks_straight_down_with_the_image_top_forward():
    mount = matrix_from_xyz_rpy([0.0, 0.0, 0.3], [math.pi, 0.0, -math.pi / 2])
    rotation = mount[:3, :3]
    assert np.allclose(rotation @ [0, 0, 1], [0, 0, -1])     # optical z (viewing direction): down
    assert np.allclose(rotation @ [1, 0, 0], [0, -1, 0])     # image right: the robot's right
    assert np.allclose(rotation @ [0, -1, 0], [1, 0, 0])     # image up: the robot's front
    # A point 0.3 m in front of the lens (on the ground below it) is at base_link's origin.
    assert np.allclose(mount @ [0, 0, 0.3, 1], [0, 0, 0, 1])


@pytest.mark.parametrize('angle', [0.0, 1e-9, 0.5, math.pi / 2, math.pi - 1e-7, math.pi])
@pytest.mark.parametrize('axis', [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, -2, 0.5)])
def test_quaternion_of_a_known_rotation(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    expected = np.array([*(axis * math.sin(angle / 2)), math.cos(angle / 2)])
    rotation = matrix_from_translation_quaternion([0, 0, 0], expected)[:3, :3]
    q = quaternion_from_rotation(rotation)
    assert q[3] >= 0
    # q and -q are one rotation; at 180 deg (w = 0) either sign is right.
    assert np.allclose(q, expected, atol=1e-12) or (abs(expected[3]) < 1e-7 and np.allclose(q, -expected, atol=1e-7))


def test_matrix_to_translation_quaternion_and_back_round_trips():
    rng = np.random.default_rng(20)
    for _ in range(200):
        matrix = np.eye(4)
        matrix[:3, :3] = random_rotation(rng)
        matrix[:3, 3] = rng.normal(scale=0.5, size=3)
        q = quaternion_from_rotation(matrix[:3, :3])
        assert abs(np.linalg.norm(q) - 1) < 1e-12
        back = matrix_from_translation_quaternion(matrix[:3, 3], q)
        assert np.abs(back - matrix).max() < 1e-12


def test_camera_to_laser_is_the_inverse_of_the_hand_eye_matrix():
    rng = np.random.default_rng(3)
    laser_from_camera = np.eye(4)
    laser_from_camera[:3, :3] = random_rotation(rng)
    laser_from_camera[:3, 3] = [-0.04, 0.002, 0.01]
    hand_eye = HandEye(laser_from_camera, 'laser_link', 'oak_left_camera_optical_frame')
    mount = matrix_from_xyz_rpy([0.1, 0.0, 0.3], [math.pi, 0.0, -math.pi / 2])
    to_camera, to_laser = camera_tree('base_link', mount, hand_eye)
    assert (to_camera.parent_frame, to_camera.child_frame) == ('base_link', 'oak_left_camera_optical_frame')
    assert (to_laser.parent_frame, to_laser.child_frame) == ('oak_left_camera_optical_frame', 'laser_link')
    # tf2: a transform's matrix maps points of its child frame into its parent frame.
    point_laser = np.array([0.01, -0.02, 0.3])
    point_camera = hand_eye.to_camera(point_laser)
    assert np.allclose(to_laser.matrix @ [*point_laser, 1], [*point_camera, 1], atol=1e-15)
    assert np.allclose(invert_rigid(to_laser.matrix), laser_from_camera, atol=1e-15)
    base_from_laser = to_camera.matrix @ to_laser.matrix
    assert np.allclose(base_from_laser @ [*point_laser, 1], mount @ [*point_camera, 1], atol=1e-15)
