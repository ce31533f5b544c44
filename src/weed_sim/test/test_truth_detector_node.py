"""The truth detector node: the simulator's truth as the detector node's detections.

The pairing of images with their truth and the detection of one true plant without ROS; then the node as
a process: the detections of an image whose truth and calibration came after it and of one whose truth
came first (stamps, boxes, labels, crops, base pixels), and an image whose truth never comes, dropped and
counted.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sensor_msgs.msg import CameraInfo, Image
import yaml

from weed_common.ament import find_executable
from weed_common.qos import publisher_qos
from weed_common.sync import stamp_ns
from weed_common.testing import DiagnosticsPeer, Process
from weed_msgs.msg import WeedDetectionArray, WeedTarget, WeedTargetArray
from weed_sim.camera import StereoCamera
from weed_sim.camera_node import LATCHED_QOS
from weed_sim.export import camera_info, DATASET_CLASSES, image_message, LEFT_FRAME
from weed_sim.truth_detector_node import DROPPED, PARAMETERS, truth_detection, TruthMatcher

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'truth_detector.yaml'
CAMERA = StereoCamera().scaled(0.25)
WIDTH, HEIGHT = CAMERA.stereo.width, CAMERA.stereo.height
NODE = '/truth_detector'
CROP = DATASET_CLASSES.index('crop')
T0 = 1_700_000_000 * 10**9
PERIOD = 100_000_000
DROPPED_TOTAL = f'{DROPPED} total'


def target(track_id: int, class_id: int, box, base) -> WeedTarget:
    plant = WeedTarget(track_id=track_id, class_id=class_id, label=DATASET_CLASSES[class_id], score=1.0,
                       x_min=box[0], y_min=box[1], x_max=box[2], y_max=box[3], depth=base[2], aim_method='truth',
                       radius=0.02)
    plant.position_camera.x, plant.position_camera.y, plant.position_camera.z = base
    return plant


def truth(stamp: int, shift_m: float = 0.0) -> WeedTargetArray:
    """Two weeds (one with its base beyond the right edge) and a crop, the bed moved by `shift_m`."""
    msg = WeedTargetArray(laser_frame_id='')
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
    msg.header.frame_id = LEFT_FRAME
    msg.targets = [target(1, 2, (140.0, 70.0, 175.0, 101.0), (0.01 + shift_m, -0.02, 0.30)),
                   target(4, 5, (296.0, 40.0, 320.0, 66.0), (0.32 + shift_m, -0.05, 0.30))]
    msg.crops = [target(3, CROP, (110.0, 100.0, 150.0, 142.0), (-0.03 + shift_m, 0.015, 0.31))]
    return msg


def test_yaml_defaults_match_the_declared_parameters():
    values = yaml.safe_load(CONFIG.read_text())['truth_detector']['ros__parameters']
    assert values == {spec.name: spec.default for spec in PARAMETERS}


def test_images_meet_their_truth_in_either_order_and_wait_only_so_long():
    matcher = TruthMatcher(wait_ns=2 * 10**9, max_pending=2, keep_ns=5 * 10**9)
    matcher.add_image(T0, 'image 0', now_ns=0)                 # before its truth: it waits
    assert matcher.take_ready() == [] and matcher.pending == 1
    matcher.add_truth(T0, 'truth 0')
    matcher.add_truth(T0 + PERIOD, 'truth 1')
    matcher.add_image(T0 + PERIOD, 'image 1', now_ns=10)       # after its truth
    assert matcher.take_ready() == [('image 0', 'truth 0', 0), ('image 1', 'truth 1', 10)]
    assert (matcher.take_ready(), matcher.pending) == ([], 0)
    for k in (2, 3, 4):   # no truth: the oldest waiting is pushed out by a third
        matcher.add_image(T0 + k * PERIOD, f'image {k}', now_ns=100)
    assert (matcher.pending, matcher.take_dropped(), matcher.take_dropped()) == (2, 1, 0)
    matcher.expire(now_ns=100 + 2 * 10**9)
    assert matcher.pending == 2
    matcher.expire(now_ns=101 + 2 * 10**9)
    assert (matcher.pending, matcher.take_dropped()) == (0, 2)
    # Truth is kept for keep_ns behind the newest stamp seen: an old stamp's is forgotten, a late one refused.
    matcher.add_truth(T0 + 60 * PERIOD, 'truth 60')
    assert matcher.truth_stamps == 1
    matcher.add_truth(T0 + 5 * PERIOD, 'truth 5')
    assert matcher.truth_stamps == 1


def test_a_base_beyond_the_image_is_the_box_centre_with_no_confidence():
    inside, outside = truth(T0).targets
    seen = truth_detection(inside, CAMERA.stereo, WIDTH, HEIGHT)
    u, v = CAMERA.stereo.project((0.01, -0.02, 0.30))
    assert (seen.base_x, seen.base_y, seen.base_confidence) == pytest.approx((u + 0.5, v + 0.5, 1.0), abs=1e-4)
    beyond = truth_detection(outside, CAMERA.stereo, WIDTH, HEIGHT)
    assert (beyond.base_x, beyond.base_y, beyond.base_confidence) == (308.0, 53.0, 0.0)


def image(stamp: int) -> Image:
    return image_message(np.zeros((HEIGHT, WIDTH, 3), np.uint8), 'rgb8', stamp, LEFT_FRAME)


def test_the_node_publishes_the_truth_of_each_image_and_drops_one_without(env, ros_domain_id):
    node = Process([find_executable('weed_sim', 'truth_detector_node'), '--ros-args', '-p', 'truth_wait_s:=3.0',
                    '-r', 'image:=/stereo/left/image_rect', '-r', 'camera_info:=/stereo/left/camera_info'], env)
    with DiagnosticsPeer() as peer:
        images = peer.node.create_publisher(Image, '/stereo/left/image_rect', publisher_qos())
        infos = peer.node.create_publisher(CameraInfo, '/stereo/left/camera_info', publisher_qos())
        truths = peer.node.create_publisher(WeedTargetArray, '/ground_truth/targets', LATCHED_QOS)
        received: list[WeedDetectionArray] = []
        peer.node.create_subscription(WeedDetectionArray, '/detections', received.append, publisher_qos(depth=50))
        # Matched both ways before the first image (best effort: one sent before the node's side has matched is lost).
        peer.spin_until(lambda: images.get_subscription_count() and peer.node.count_publishers('/detections')
                        and peer.values(NODE), timeout=20, explain=lambda: node.output)
        first, second, orphan = T0, T0 + PERIOD, T0 + 2 * PERIOD
        images.publish(image(first))   # before its truth and before any camera_info
        peer.spin_until(lambda: int(peer.values(NODE).get('images in total', 0)) >= 1, timeout=5)
        truths.publish(truth(first))
        truths.publish(truth(second, shift_m=0.005))
        peer.executor.spin_once(timeout_sec=0.2)
        assert not received   # no camera_info yet
        peer.publish_until(lambda: infos.publish(camera_info(CAMERA, T0, right=False)), NODE, 'camera infos in')
        peer.spin_until(lambda: received, timeout=5, explain=lambda: node.output)
        images.publish(image(second))   # after its truth
        peer.spin_until(lambda: len(received) == 2, timeout=5, explain=lambda: node.output)
        images.publish(image(orphan))   # no truth ever (a depth-1 subscription: one image at a time)
        peer.spin_until(lambda: int(peer.values(NODE).get(DROPPED_TOTAL, 0)) >= 1,
                        timeout=10, explain=lambda: f'{peer.values(NODE)}\n{node.output}')
        diagnostics = peer.values(NODE)
    assert node.stop() == 0
    assert [stamp_ns(msg.header) for msg in received] == [first, second]   # the orphan has none
    assert int(diagnostics[DROPPED_TOTAL]) == 1
    for msg in received:
        assert (msg.header.frame_id, msg.image_width, msg.image_height) == (LEFT_FRAME, WIDTH, HEIGHT)
        expected = truth(stamp_ns(msg.header), shift_m=0.005 if stamp_ns(msg.header) == second else 0.0)
        plants = [*expected.targets, *expected.crops]
        assert len(msg.detections) == len(plants)
        for detection, plant in zip(msg.detections, plants):
            assert (detection.class_id, detection.label, detection.score) == (plant.class_id, plant.label, 1.0)
            assert ((detection.x_min, detection.y_min, detection.x_max, detection.y_max)
                    == (plant.x_min, plant.y_min, plant.x_max, plant.y_max))
            p = plant.position_camera
            u, v = CAMERA.stereo.project((p.x, p.y, p.z)) + 0.5
            if 0 <= u < WIDTH:
                assert (detection.base_x, detection.base_y) == pytest.approx((u, v), abs=1e-3)
                assert detection.base_confidence == 1.0
            else:   # the base beyond the image's edge: the box centre, as a detector without the keypoint
                assert (detection.base_x, detection.base_y, detection.base_confidence) == (
                    (plant.x_min + plant.x_max) / 2, (plant.y_min + plant.y_max) / 2, 0.0)
        assert [d.label for d in msg.detections if d.class_id == CROP] == ['crop']
