"""The static TF publisher over ROS: a late subscriber gets the tree, and it says what the YAML and parameters say."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from tf2_msgs.msg import TFMessage

from localizer.frames import matrix_from_translation_quaternion, matrix_from_xyz_rpy
from localizer.hand_eye import HandEye
from localizer.tf_publisher import STATIC_TF_QOS
from weed_common.ament import find_executable
from weed_common.testing import Process

MOUNT_XYZ = [0.12, -0.03, 0.41]
MOUNT_RPY = [math.pi - 0.05, 0.02, -math.pi / 2 + 0.1]


def matrix_of(transform) -> np.ndarray:
    t, q = transform.transform.translation, transform.transform.rotation
    return matrix_from_translation_quaternion([t.x, t.y, t.z], [q.x, q.y, q.z, q.w])


def late_static_tf(timeout: float = 15.0) -> TFMessage:
    """The first /tf_static message a subscriber gets that subscribes after it was published."""
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('tf_listener', context=context)
        received: list[TFMessage] = []
        node.create_subscription(TFMessage, '/tf_static', received.append, STATIC_TF_QOS)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + timeout
        while not received:
            assert time.monotonic() < deadline, f'no /tf_static message within {timeout} s'
            executor.spin_once(timeout_sec=0.1)
        node.destroy_node()
        return received[0]
    finally:
        rclpy.shutdown(context=context)


def test_a_late_subscriber_gets_both_transforms_and_they_compose_as_configured(env, tmp_path):
    rotation = matrix_from_xyz_rpy([0, 0, 0], [0.02, -0.03, 0.05])[:3, :3]
    laser_from_camera = np.eye(4)
    laser_from_camera[:3, :3] = rotation
    laser_from_camera[:3, 3] = [-0.041, 0.003, 0.012]
    hand_eye = HandEye(laser_from_camera, 'laser_unit', 'test_camera_optical_frame')
    hand_eye.save(tmp_path / 'hand_eye.yaml')
    node = Process([find_executable('localizer', 'tf_publisher'), '--ros-args',
                    '-p', f'hand_eye_file:={tmp_path / "hand_eye.yaml"}', '-p', 'base_frame:=robot_base',
                    '-p', f'camera_mount.xyz:={MOUNT_XYZ}', '-p', f'camera_mount.rpy:={MOUNT_RPY}'], env)
    node.wait_for_line('published /tf_static')
    time.sleep(0.5)   # well after the publication: only transient-local durability brings it now
    message = late_static_tf()
    node.stop()

    by_child = {t.child_frame_id: t for t in message.transforms}
    assert set(by_child) == {'test_camera_optical_frame', 'laser_unit'}
    to_camera, to_laser = by_child['test_camera_optical_frame'], by_child['laser_unit']
    assert to_camera.header.frame_id == 'robot_base'
    assert to_laser.header.frame_id == 'test_camera_optical_frame'
    mount = matrix_from_xyz_rpy(MOUNT_XYZ, MOUNT_RPY)
    assert np.abs(matrix_of(to_camera) - mount).max() < 1e-9
    assert np.abs(matrix_of(to_laser) @ laser_from_camera - np.eye(4)).max() < 1e-9
    # A point given in the laser frame, looked up in robot_base through the tree, is where the mount and
    # the calibration put it.
    point_laser = np.array([0.02, -0.01, 0.35, 1.0])
    expected = mount @ np.append(hand_eye.to_camera(point_laser[:3]), 1.0)
    assert np.abs(matrix_of(to_camera) @ matrix_of(to_laser) @ point_laser - expected).max() < 1e-9


@pytest.mark.parametrize('value', ['[0.0, 0.3]', '0.3', '[.nan, 0.0, 0.3]'])
def test_a_bad_mount_is_refused_with_its_name(env, value):
    node = Process([find_executable('localizer', 'tf_publisher'), '--ros-args', '-p', f'camera_mount.xyz:={value}'],
                   env)
    assert node.wait() != 0
    assert 'camera_mount.xyz must be three finite numbers' in node.output
