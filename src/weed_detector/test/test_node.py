"""The detector node on a replayed bag, on a malformed image, and without weights."""
from __future__ import annotations

from pathlib import Path
import time

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Image

from weed_bag import BagReader
from weed_common.ament import find_executable
from weed_common.testing import DiagnosticsPeer, Process
from weed_detector import checkpoint
from weed_detector.models import ablation_config, Detector
from weed_msgs.msg import WeedDetectionArray
from weed_sim.export import DATASET_CLASSES
from weed_sim.plants import CLASS_NAMES

BAG = Path(__file__).resolve().parents[3] / 'bags' / 'sim_static_300mm'


@pytest.fixture(scope='module')
def weights(tmp_path_factory):
    path = tmp_path_factory.mktemp('weights') / 'untrained.pt'
    checkpoint.save(Detector(ablation_config('MCS', CLASS_NAMES, 64)), path, trained_on='nothing (test)')
    return path


@pytest.fixture(scope='module')
def keypoint_weights(tmp_path_factory):
    """A checkpoint with the base keypoint head and the crop class (its own name: its own .onnx beside it)."""
    path = tmp_path_factory.mktemp('weights') / 'untrained_keypoints.pt'
    checkpoint.save(Detector(ablation_config('MCS', DATASET_CLASSES, 64, keypoints=1)), path,
                    trained_on='nothing (test)')
    return path


def start_detector(env, weights, backend: str | None = 'torch', *qos: str) -> Process:
    """The node on `weights`; backend None: the default (auto)."""
    backend_parameter = ['-p', f'backend:={backend}'] if backend else []
    return Process([find_executable('weed_detector', 'detector_node'), '--ros-args', '-p', f'weights:={weights}',
                    *backend_parameter, *qos,
                    '-p', 'confidence_threshold:=0.001', '-r', 'image:=/stereo/left/image_rect',
                    '-r', 'detections:=/weedbot/detections'], env)


@pytest.mark.parametrize('backend, keypoints', [('torch', 0), ('onnxruntime', 0), ('torch', 1), ('onnxruntime', 1)])
def test_one_detection_array_per_frame_with_the_images_stamp(env, weights, keypoint_weights, tmp_path, backend,
                                                             keypoints):
    # A lossless image subscription (through the node's QoS overrides), so that this counts frames, not load:
    # by default the node keeps only the newest frame and drops what it cannot keep up with.
    lossless = ['-p', 'qos_overrides./stereo/left/image_rect.subscription.reliability:=reliable',
                '-p', 'qos_overrides./stereo/left/image_rect.subscription.depth:=10']
    detector = start_detector(env, keypoint_weights if keypoints else weights, backend, *lossless)
    detector.wait_for_line(f'mcs-yolov8 on {backend}/cpu', timeout=60)   # onnxruntime: an export first
    bag = find_executable('weed_bag', 'bag')
    recorder = Process([bag, 'record', '/weedbot/detections', '-o', tmp_path / 'out', '--no-progress'], env)
    recorder.wait_for_line('/weedbot/detections: publisher connected')
    # The pause after playing lets the detector finish the last frame before the recorder stops.
    player = Process([bag, 'play', BAG, '--topics', '/stereo/left/image_rect', '--rate', '0.2',
                      '--wait-for-subscribers', '10', '--no-progress'], env)
    assert player.wait(60) == 0, player.output
    time.sleep(2.0)
    assert recorder.stop() == 0
    assert detector.stop() == 0, detector.output
    images = list(BagReader(BAG).messages(['/stereo/left/image_rect']))
    arrays = [deserialize_message(m.data, WeedDetectionArray) for m in BagReader(tmp_path / 'out').messages()]
    assert len(arrays) == len(images) == 3, [a.header.stamp.nanosec for a in arrays]
    for image, array in zip(images, arrays):
        stamp = deserialize_message(image.data, Image).header.stamp
        assert (array.header.stamp.sec, array.header.stamp.nanosec) == (stamp.sec, stamp.nanosec)
        assert array.header.frame_id == 'oak_left_camera_optical_frame'
        assert (array.image_width, array.image_height) == (320, 200)
        for d in array.detections:  # boxes in the image's own pixels, labels from the checkpoint
            assert 0 <= d.x_min <= d.x_max <= 320 and 0 <= d.y_min <= d.y_max <= 200
            assert d.label in (DATASET_CLASSES if keypoints else CLASS_NAMES)
            assert isinstance(d.base_x, float) and isinstance(d.base_y, float)
            assert np.isfinite([d.base_x, d.base_y]).all() and 0.0 <= d.base_confidence <= 1.0
            if not keypoints:  # no keypoint head: no confidence in a base
                assert d.base_confidence == 0.0
    detections = [d for array in arrays for d in array.detections]
    assert detections   # an untrained model still scores above the 0.001 threshold somewhere
    if keypoints:   # the head's own keypoints: not the box centres, with a confidence of their own
        assert any(d.base_confidence > 0.0 for d in detections)
        assert any(abs(d.base_x - (d.x_min + d.x_max) / 2) > 0.01 for d in detections)


def test_a_malformed_image_is_counted_and_skipped(env, weights, ros_domain_id):
    detector = start_detector(env, weights, None)
    detector.wait_for_line('mcs-yolov8 on onnxruntime/cpu (backend auto)', timeout=60)   # the default where installed
    assert weights.with_suffix('.onnx').is_file()   # exported beside the weights at start
    bad = Image(height=10, width=10, encoding='rgb8', step=30, data=bytes(100))  # needs 300 bytes
    with DiagnosticsPeer('bad_camera') as peer:
        publisher = peer.publisher(Image, '/stereo/left/image_rect')
        peer.publish_until(lambda: publisher.publish(bad), '/detector', 'bad images')
    assert detector.popen.poll() is None  # still running
    assert 'data holds 100 bytes' in detector.output
    assert detector.stop() == 0


def test_int8_without_its_graph_is_a_clear_start_error(env, weights):
    node = Process([find_executable('weed_detector', 'detector_node'), '--ros-args', '-p', f'weights:={weights}',
                    '-p', 'int8:=true'], env)
    assert node.wait(60) == 2
    assert 'untrained.int8.onnx is missing' in node.output and 'export' in node.output and '--int8' in node.output


def test_missing_weights_is_a_clear_start_error(env, tmp_path):
    node = Process([find_executable('weed_detector', 'detector_node'), '--ros-args', '-p',
                    f'weights:={tmp_path / "absent.pt"}'], env)
    assert node.wait(30) == 2
    assert 'cannot load weights' in node.output and 'absent.pt' in node.output


def test_shipped_weights_are_chosen_by_short_name(env):
    detector = start_detector(env, 'sesame', 'torch')
    detector.wait_for_line('mcs-yolov8 on torch/cpu', timeout=60)
    assert detector.stop() == 0, detector.output
    assert 'classes crop, weed' in detector.output   # the real-photo weights, not the simulated ones
    misspelt = Process([find_executable('weed_detector', 'detector_node'), '--ros-args', '-p', 'weights:=sesam'], env)
    assert misspelt.wait(30) == 2
    assert "'sesam' is neither a checkpoint file nor a shipped weights name (sim, sesame, sim-base)" in misspelt.output


def test_the_shipped_detector_brings_its_base_refiner_and_a_wrong_checkpoint_is_a_clear_start_error(env):
    # The start-up line names the refiner chosen (the clean stop is the tests' above).
    default = start_detector(env, 'sim', 'torch')
    default.wait_for_line(f"base refiner {checkpoint.shipped_weights('sim-base')}", timeout=60)
    default.stop()
    off = start_detector(env, 'sim', 'torch', '-p', 'base_refiner:=none')
    off.wait_for_line('base refiner none', timeout=60)
    off.stop()
    for weights, refiner, message in (
            ('sim', 'sim', 'mcs_yolov8_sim.pt is a detector checkpoint, not a base refiner'),
            ('sim-base', 'auto', 'base_net_sim.pt is a base refiner checkpoint, not a detector')):
        wrong = Process([find_executable('weed_detector', 'detector_node'), '--ros-args', '-p', f'weights:={weights}',
                         '-p', f'base_refiner:={refiner}'], env)
        assert wrong.wait(30) == 2 and message in wrong.output, wrong.output
