"""The rectify node as a real process: synthetic raw frames and camera_info in, rectified pairs out."""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
import rclpy
from sensor_msgs.msg import CameraInfo, Image

from stereo_depth.calibration import CameraModel
from stereo_depth.rectification import RectifyMap
from weed_common.ament import find_executable
from weed_common.images import image_to_numpy, numpy_to_image
from weed_common.qos import publisher_qos
from weed_common.testing import Process

WIDTH, HEIGHT, FX, BASELINE_M = 160, 120, 150.0, 0.05
SIDES = ('left', 'right')
LOSSLESS = [arg for topic in ('/left/image_raw', '/right/image_raw') for arg in (
    '-p', f'qos_overrides.{topic}.subscription.reliability:=reliable',
    '-p', f'qos_overrides.{topic}.subscription.depth:=10')]


def raw_cameras() -> dict[str, CameraModel]:
    """A small distorted, slightly rotated pair, right camera BASELINE_M to the right."""
    k = np.array([[FX, 0, 82.0], [0, FX, 58.0], [0, 0, 1]])
    rectified_k = np.array([[140.0, 0, 80.0], [0, 140.0, 60.0], [0, 0, 1]])
    cameras = {}
    for side, angle, tx in (('left', 0.02, 0.0), ('right', -0.015, -140.0 * BASELINE_M)):
        c, s = np.cos(angle), np.sin(angle)
        rotation = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        p = np.hstack([rectified_k, [[tx], [0], [0]]])
        cameras[side] = CameraModel(WIDTH, HEIGHT, k, np.array([-0.12, 0.02, 0.001, 0.0, 0.0]), rotation, p, side)
    return cameras


def frame(seed: int, width: int = WIDTH, height: int = HEIGHT) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 255, (height, width, 3), dtype=np.uint8)


def stamp_s(msg) -> int:
    return msg.header.stamp.sec


class Harness:
    """Publishers of raw frames and camera_info, collectors of everything the node publishes."""

    def __init__(self, context) -> None:
        self.node = rclpy.create_node('fake_camera', context=context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.images = {s: self.node.create_publisher(Image, f'/{s}/image_raw', publisher_qos()) for s in SIDES}
        self.infos = {s: self.node.create_publisher(CameraInfo, f'/{s}/camera_info', publisher_qos()) for s in SIDES}
        self.received: dict[str, dict[int, object]] = {}
        self.subscriptions = []
        for side in SIDES:
            for topic, kind in ((f'/{side}/image_rect', Image), (f'/{side}/camera_info_rect', CameraInfo)):
                self.received[topic] = {}
                self.subscriptions.append(self.node.create_subscription(
                    kind, topic, lambda m, t=topic: self.received[t].__setitem__(stamp_s(m), m), publisher_qos(20)))
        self.counts: dict[str, int] = {}
        self.messages: list[str] = []
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == '/rectify':
                self.messages.append(status.message)
                self.counts.update({v.key: v.value for v in status.values if v.key.endswith(' total')})

    def spin_until(self, done, timeout: float = 20.0, each=None) -> None:
        deadline = time.monotonic() + timeout
        while not done():
            assert time.monotonic() < deadline, f'timed out; diagnostics {self.counts}'
            if each is not None:
                each()
            self.executor.spin_once(timeout_sec=0.1)

    def publish_pair(self, seconds: int, sides=SIDES, width: int = WIDTH, height: int = HEIGHT) -> None:
        for index, side in enumerate(SIDES):
            if side in sides:
                msg = numpy_to_image(frame(seconds * 2 + index, width, height), 'rgb8')
                msg.header.stamp.sec, msg.header.frame_id = seconds, f'oak_{side}_camera_optical_frame'
                self.images[side].publish(msg)

    def publish_infos(self, cameras: dict[str, CameraModel]) -> None:
        for side in SIDES:
            self.infos[side].publish(CameraInfo(**cameras[side].camera_info_fields()))

    def total(self, key: str) -> int:
        return int(self.counts.get(f'{key} total', 0))


@pytest.fixture
def harness(ros_domain_id):
    context = rclpy.Context()
    rclpy.init(context=context)
    harness = Harness(context)
    yield harness
    harness.node.destroy_node()
    rclpy.shutdown(context=context)


def test_rectified_pairs_with_input_headers_and_every_fault_counted(env, harness):
    node = Process([find_executable('stereo_depth', 'rectify_node'), '--ros-args', *LOSSLESS], env)
    node.wait_for_line('rectifying left/image_raw')
    cameras = raw_cameras()
    harness.spin_until(lambda: all(p.get_subscription_count() for p in [*harness.images.values(),
                                                                        *harness.infos.values()])
                       and all(s.get_publisher_count() for s in harness.subscriptions))

    # A pair before any camera_info: dropped and counted.
    harness.publish_pair(1)
    harness.spin_until(lambda: harness.total('pairs without camera_info') >= 1)
    # Calibration from now on; frames only once the node has surely seen it.
    infos_from = time.monotonic()
    harness.spin_until(lambda: time.monotonic() > infos_from + 1.0, each=lambda: harness.publish_infos(cameras))
    for seconds in (10, 11, 12):
        harness.publish_pair(seconds)
    harness.publish_pair(13, sides=('left',))  # its right partner never comes
    harness.publish_pair(14)
    harness.publish_pair(15, width=80, height=60)  # does not match the calibration
    good = {10, 11, 12, 14}
    harness.spin_until(lambda: all(good <= set(r) for r in harness.received.values())
                       and harness.total('unpaired frames dropped') >= 1 and harness.total('bad pairs') >= 1)

    assert all(set(r) == good for r in harness.received.values()), {t: sorted(r) for t, r in harness.received.items()}
    for index, side in enumerate(SIDES):
        expected_map = RectifyMap.for_camera(cameras[side])
        for seconds in good:
            image = harness.received[f'/{side}/image_rect'][seconds]
            assert image.header.frame_id == f'oak_{side}_camera_optical_frame' and image.encoding == 'rgb8'
            np.testing.assert_array_equal(image_to_numpy(image), expected_map.apply(frame(seconds * 2 + index)))
            info = harness.received[f'/{side}/camera_info_rect'][seconds]
            assert info.header.frame_id == image.header.frame_id
            assert (info.width, info.height) == (WIDTH, HEIGHT)
            assert list(info.d) == [0.0] * 5 and list(info.r) == list(np.eye(3).ravel())
            assert list(info.k) == list(cameras[side].p[:, :3].ravel())
            assert list(info.p) == list(cameras[side].p.ravel())
    right_p = harness.received['/right/camera_info_rect'][10].p
    assert harness.received['/left/camera_info_rect'][10].p[3] == 0.0
    assert right_p[3] == pytest.approx(-right_p[0] * BASELINE_M)  # standard layout: right P[3] = -fx * B < 0

    assert node.popen.poll() is None  # every fault was survived
    assert 'no left or right camera_info received yet' in node.output
    # The log throttles errors, /diagnostics names the newest one of each period.
    assert any('left image is 80x60, its calibration is for 160x120' in m for m in harness.messages), harness.messages
    assert node.stop() == 0, node.output
