"""The WLS refiner node's refusals.

Bad parameter combinations at start and at run time, and mismatched inputs (counted in /diagnostics
while the node keeps running). Its output on a replayed bag is tested with the localizer
(localizer/test/test_nodes_on_a_bag.py).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from sensor_msgs.msg import Image
from stereo_msgs.msg import DisparityImage
import yaml

from weed_common.ament import find_executable
from weed_common.images import numpy_to_image
from weed_common.testing import DiagnosticsPeer, Process
from weed_msgs.msg import WeedDetection, WeedDetectionArray
from wls_refiner.node import PARAMETERS

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'wls_refiner.yaml'


def start_node(env, *arguments: str) -> Process:
    ros_args = [item for argument in arguments for item in ('-p', argument)]
    return Process([find_executable('wls_refiner', 'wls_refiner_node'), '--ros-args', *ros_args], env)


def test_yaml_defaults_match_the_declared_parameters():
    values = yaml.safe_load(CONFIG.read_text())['wls_refiner']['ros__parameters']
    assert values == {spec.name: spec.default for spec in PARAMETERS}


def test_lambda_target_above_lambda_background_is_refused_at_start(env):
    node = start_node(env, 'lambda_target:=30.0')
    assert node.wait(30) == 2
    assert 'lambda_target=30.0 must not exceed lambda_background=20.0' in node.output


def test_mismatched_inputs_are_counted_and_the_node_keeps_running(env, ros_domain_id):
    node = start_node(env)
    node.wait_for_line('adaptive WLS ready')
    with DiagnosticsPeer() as peer:
        publishers = {name: peer.publisher(kind, topic) for name, kind, topic in (
            ('disparity', DisparityImage, '/stereo/disparity'), ('detections', WeedDetectionArray, '/detections'),
            ('image', Image, '/stereo/left/image_rect'))}
        stamp = [0]

        def publish(image_height: int) -> None:
            stamp[0] += 1
            disparity = DisparityImage(image=numpy_to_image(np.full((48, 64), 10.0, np.float32), '32FC1'),
                                       f=100.0, t=0.02, min_disparity=0.0, max_disparity=63.0)
            detections = WeedDetectionArray(detections=[WeedDetection(score=0.8, x_min=10.0, y_min=10.0,
                                                                      x_max=30.0, y_max=30.0)])
            image = numpy_to_image(np.zeros((image_height, 64, 3), np.uint8), 'rgb8')
            for message in (disparity, detections, image, disparity.image):
                message.header.stamp.nanosec = stamp[0]
            for name, message in (('disparity', disparity), ('detections', detections), ('image', image)):
                publishers[name].publish(message)

        counts = peer.publish_until(lambda: publish(40), '/wls_refiner', 'size mismatch')
        assert counts.get('refined out total', '0') == '0'
        counts = peer.publish_until(lambda: publish(48), '/wls_refiner', 'refined out')   # well-formed input again
        assert int(counts['detections guiding']) == 1
    assert node.popen.poll() is None
    assert 'dropped a frame: disparity (64, 48), image (64, 40)' in node.output
    assert node.stop() == 0
