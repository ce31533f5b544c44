"""The disparity node on a replayed bag, and its refusals.

On a bag: one disparity per stereo pair, the left stamp, close to the ground truth. Refused: unusable
camera_info, mismatched pairs, missing weights.
"""
from __future__ import annotations

from pathlib import Path
import time

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, Image
from stereo_msgs.msg import DisparityImage
import yaml

from stereo_depth.disparity_node import PARAMETERS
from weed_bag import BagReader
from weed_common.ament import find_executable
from weed_common.images import image_to_numpy, numpy_to_image
from weed_common.testing import DiagnosticsPeer, Process

BAG = Path(__file__).resolve().parents[3] / 'bags' / 'sim_static_300mm'
CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'disparity.yaml'
LOSSLESS = [f'qos_overrides./stereo/{side}/{topic}.subscription.{policy}' for side in ('left', 'right')
            for topic in ('image_rect', 'camera_info') for policy in ('reliability:=reliable', 'depth:=10')]


def start_node(env, *arguments: str) -> Process:
    ros_args = [item for argument in arguments for item in ('-p', argument)]
    return Process([find_executable('stereo_depth', 'disparity_node'), '--ros-args', *ros_args], env)


def test_yaml_defaults_match_the_declared_parameters():
    values = yaml.safe_load(CONFIG.read_text())['disparity']['ros__parameters']
    flat = {**{k: v for k, v in values.items() if k != 'sgbm'}, **{f'sgbm.{k}': v for k, v in values['sgbm'].items()}}
    assert flat == {spec.name: spec.default for spec in PARAMETERS}


def replay(env, tmp_path, *arguments: str) -> tuple[list, list, list]:
    """The bundled bag through a disparity node: its left images, true and output disparities.

    The player stays until the node has published the last pair's disparity (its queue is
    lossless here), however slow the machine is.
    """
    node = start_node(env, *LOSSLESS, *arguments)
    node.wait_for_line('waiting for images', timeout=60)
    bag = find_executable('weed_bag', 'bag')
    recorder = Process([bag, 'record', '/stereo/disparity', '-o', tmp_path / 'out', '--no-progress'], env)
    recorder.wait_for_line('/stereo/disparity: publisher connected')
    player = Process([bag, 'play', BAG, '--topics', '/stereo/left/image_rect', '/stereo/right/image_rect',
                      '/stereo/left/camera_info', '/stereo/right/camera_info', '--rate', '0.5',
                      '--wait-for-subscribers', '10', '--hold', '120',
                      '--hold-until', '/stereo/disparity:=/stereo/left/image_rect', '--no-progress'], env)
    assert player.wait(180) == 0, player.output
    time.sleep(0.5)   # the recorder's last receipt
    assert recorder.stop() == 0
    assert node.stop() == 0, node.output
    lefts = [deserialize_message(m.data, Image) for m in BagReader(BAG).messages(['/stereo/left/image_rect'])]
    truths = [deserialize_message(m.data, DisparityImage) for m in BagReader(BAG).messages(['/ground_truth/disparity'])]
    outputs = [deserialize_message(m.data, DisparityImage) for m in BagReader(tmp_path / 'out').messages()]
    return lefts, truths, outputs


# Measured on this bag (320x200, true disparities 12.4-15.7 px): at scale 1 density 0.889 and median error
# 0.23 px; at scale 0.5 (160x100 matched, disparities doubled back) 0.883 and 0.36 px.
# The `half` preset matches at half the resolution.
@pytest.mark.parametrize('argument, scale, median_error_bound', [
    ('processing_scale:=1.0', 1.0, 0.4), ('processing_scale:=0.5', 0.5, 0.6), ('preset:=half', 0.5, 0.6)])
def test_sgbm_on_a_replayed_bag_gives_one_disparity_per_pair_near_the_truth(env, tmp_path, argument, scale,
                                                                            median_error_bound):
    lefts, truths, outputs = replay(env, tmp_path, argument)
    right_info = deserialize_message(next(BagReader(BAG).messages(['/stereo/right/camera_info'])).data, CameraInfo)
    assert len(outputs) == len(lefts) == 3
    for left, truth, out in zip(lefts, truths, outputs):
        assert out.header == left.header  # stamp and frame of the left image
        assert out.f == pytest.approx(right_info.p[0]) and out.t == pytest.approx(-right_info.p[3] / right_info.p[0])
        assert 0 <= out.min_disparity < out.max_disparity and out.delta_d == pytest.approx(1 / 16 / scale)
        disparity, expected = image_to_numpy(out.image), image_to_numpy(truth.image)
        assert disparity.shape == expected.shape == (200, 320)
        known = (expected > 0) & np.isfinite(disparity)
        assert known.sum() / (expected > 0).sum() > 0.8
        assert np.median(np.abs(disparity[known] - expected[known])) < median_error_bound
        assert np.all(disparity[np.isfinite(disparity)] > 0)


def test_raft_with_the_shipped_weights_on_a_replayed_bag(env, tmp_path):
    lefts, truths, outputs = replay(env, tmp_path, 'backend:=raft', 'iterations:=7')
    assert len(outputs) == len(lefts) == 3
    for left, truth, out in zip(lefts, truths, outputs):
        assert out.header == left.header
        disparity, expected = image_to_numpy(out.image), image_to_numpy(truth.image)
        known = expected > 0
        assert np.all(np.isfinite(disparity))   # RAFT-Stereo predicts every pixel
        # Measured: median error 0.239-0.254 px on the three frames (SGBM: 0.23 px on 88.9 % of the pixels).
        assert np.median(np.abs(disparity[known] - expected[known])) < 0.35


class BadCamera:
    """Publishes 64x48 left / 64x40 right pairs (a size mismatch): a rectified left camera_info, a chosen right one."""

    def __init__(self, peer: DiagnosticsPeer) -> None:
        self.peer = peer
        self.images = {s: peer.publisher(Image, f'/stereo/{s}/image_rect') for s in ('left', 'right')}
        self.infos = {s: peer.publisher(CameraInfo, f'/stereo/{s}/camera_info') for s in ('left', 'right')}
        self.stamp = 0

    def publish(self, right_info: CameraInfo) -> None:
        self.stamp += 1
        for side, height in (('left', 48), ('right', 40)):
            info = right_info if side == 'right' else CameraInfo(width=64, height=48,
                                                                 p=[100.0, 0, 32, 0, 0, 100, 24, 0, 0, 0, 1, 0])
            info.header.stamp.nanosec = self.stamp
            self.infos[side].publish(info)
            image = numpy_to_image(np.zeros((height, 64, 3), np.uint8), 'rgb8')
            image.header.stamp.nanosec = self.stamp
            self.images[side].publish(image)

    def publish_until(self, right_info: CameraInfo, counter: str) -> dict[str, str]:
        """Publish sets until the node's /diagnostics count `counter`; returns its last values."""
        return self.peer.publish_until(lambda: self.publish(right_info), '/disparity', counter)


def test_bad_input_is_counted_and_the_node_keeps_running(env, ros_domain_id):
    node = start_node(env)
    node.wait_for_line('waiting for images')
    with DiagnosticsPeer('bad_camera') as peer:
        camera = BadCamera(peer)
        swapped = CameraInfo(width=64, height=48, p=[100.0, 0, 32, 2.0, 0, 100, 24, 0, 0, 0, 1, 0])  # P[3] > 0
        counts = camera.publish_until(swapped, 'bad camera_info')
        assert counts.get('disparities out total', '0') == '0'
        good = CameraInfo(width=64, height=48, p=[100.0, 0, 32, -2.0, 0, 100, 24, 0, 0, 0, 1, 0])
        camera.publish_until(good, 'size mismatch')  # a usable calibration now, but the right image is 64x40
    assert node.popen.poll() is None  # still running
    assert 'must be -fx*B < 0' in node.output and 'dropped a pair: left 64x48, right 64x40' in node.output
    assert node.stop() == 0


def test_raft_with_missing_weights_is_a_clear_start_error(env, tmp_path):
    node = start_node(env, 'backend:=raft', f'weights:={tmp_path / "absent.pth"}')
    assert node.wait(30) == 2
    assert 'cannot load RAFT-Stereo weights' in node.output and 'absent.pth' in node.output


def test_a_preset_of_the_other_backend_is_a_clear_start_error(env):
    node = start_node(env, 'backend:=sgbm', 'preset:=realtime-7')
    assert node.wait(30) == 2
    assert "'realtime-7' is not a sgbm preset" in node.output and 'full' in node.output
