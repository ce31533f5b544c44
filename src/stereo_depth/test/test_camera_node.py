"""The camera node's messages, and the node itself on a machine without an OAK device."""
from __future__ import annotations

from pathlib import Path
import time

import numpy as np
import pytest
from std_msgs.msg import Header
import yaml

from stereo_depth.camera_node import camera_info_msg, device_disparity_bytes, PARAMETERS
from weed_common.ament import find_executable
from weed_common.cdr import decode_disparity
from weed_common.images import image_to_numpy
from weed_common.stereo import RectifiedStereo
from weed_common.testing import Process

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'camera.yaml'
GEOMETRY = RectifiedStereo(width=1280, height=800, fx=762.0, fy=761.0, cx=636.0, cy=398.0, baseline_m=0.020)


def header(frame_id: str) -> Header:
    msg = Header(frame_id=frame_id)
    msg.stamp.sec, msg.stamp.nanosec = 1_700_000_000, 123_456_789
    return msg


def test_yaml_defaults_match_the_declared_parameters_and_colour_is_the_default():
    values = yaml.safe_load(CONFIG.read_text())['oak_camera']['ros__parameters']
    assert values == {parameter.name: parameter.default for parameter in PARAMETERS}
    assert values['colour'] is True  # the detector is trained on the colour pair


def test_camera_info_is_the_standard_rectified_layout_with_a_negative_right_tx():
    left = camera_info_msg(GEOMETRY, 'left', header('oak_left_camera_optical_frame'))
    right = camera_info_msg(GEOMETRY, 'right', header('oak_right_camera_optical_frame'))
    for info in (left, right):
        assert (info.width, info.height) == (1280, 800)
        np.testing.assert_allclose(np.reshape(info.k, (3, 3)), np.reshape(info.p, (3, 4))[:, :3])
        np.testing.assert_allclose(np.reshape(info.k, (3, 3)), [[762.0, 0.0, 636.0], [0.0, 761.0, 398.0], [0, 0, 1]])
        assert list(info.d) == [0.0] * 5 and info.distortion_model == 'plumb_bob'
        np.testing.assert_allclose(np.reshape(info.r, (3, 3)), np.eye(3))
    assert left.p[3] == 0.0
    assert right.p[3] == pytest.approx(-762.0 * 0.020)  # -fx * B, B in metres: -15.24
    # What stereo_image_proc and image_geometry do with it: baseline = -Tx / fx, positive.
    assert -right.p[3] / right.p[0] == pytest.approx(0.020)
    assert right.header.frame_id == 'oak_right_camera_optical_frame'
    assert (right.header.stamp.sec, right.header.stamp.nanosec) == (left.header.stamp.sec, left.header.stamp.nanosec)


def test_device_disparity_message_has_focal_length_baseline_and_range():
    disparity = np.full((800, 1280), 50.5, np.float32)
    disparity[0, 0] = np.nan
    msg = decode_disparity(device_disparity_bytes(disparity, GEOMETRY, max_disparity_px=95.0, delta_d=0.125,
                                                  header=header('oak_left_camera_optical_frame')))
    assert msg.image.encoding == '32FC1' and (msg.image.width, msg.image.height) == (1280, 800)
    assert (msg.f, msg.t) == pytest.approx((762.0, 0.020))
    assert (msg.min_disparity, msg.max_disparity, msg.delta_d) == (0.0, 95.0, 0.125)
    assert msg.header.frame_id == msg.image.header.frame_id == 'oak_left_camera_optical_frame'
    pixels = image_to_numpy(msg.image)
    assert np.isnan(pixels[0, 0]) and pixels[1, 1] == 50.5
    assert msg.f * msg.t / pixels[1, 1] == pytest.approx(0.3018, abs=1e-4)  # Z = f*T/d in metres


def test_without_a_device_the_node_exits_2_naming_the_problem_within_seconds(env):
    env = {**env, 'DEPTHAI_SEARCH_TIMEOUT': '1000'}
    started = time.monotonic()
    node = Process([find_executable('stereo_depth', 'camera_node')], env)
    assert node.wait(30) == 2, node.output
    elapsed = time.monotonic() - started
    assert 'no OAK device found (searched 1.' in node.output, node.output
    assert 'connect one' in node.output and 'DEPTHAI_SEARCH_TIMEOUT' in node.output
    # 1 s of search plus interpreter, rclpy and depthai start-up; measured about 3 s here.
    assert elapsed < 10, f'took {elapsed:.1f} s'


def test_an_invalid_resolution_is_refused_before_any_search(env):
    node = Process([find_executable('stereo_depth', 'camera_node'), '--ros-args', '-p', 'resolution:=1920x1080'],
                   env)
    assert node.wait(30) == 2, node.output
    assert "resolution='1920x1080' is not one of" in node.output
