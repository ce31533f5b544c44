"""The WLS refiner and localizer nodes together on replayed simulator bags.

One refined disparity and one targets/poses/markers message per frame with the capture stamp, targets
near the truth, the crops apart from them, stable track ids, the belt's velocity; and the refusal of a
bad hand-eye file.
"""
from __future__ import annotations

from pathlib import Path
import time

from geometry_msgs.msg import PoseArray
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CameraInfo, Image
from stereo_msgs.msg import DisparityImage
from visualization_msgs.msg import Marker, MarkerArray
import yaml

from localizer.hand_eye import HandEye
from localizer.node import default_hand_eye_file
from localizer.node import PARAMETERS as LOCALIZER_PARAMETERS
from localizer.target_depth import DepthOptions
from stereo_depth.sgbm import search_window, SgbmConfig, SgbmEstimator
from weed_bag import BagReader
from weed_bag.writer import BagWriter
from weed_common.ament import find_executable
from weed_common.classes import is_crop
from weed_common.images import image_to_numpy, numpy_to_image
from weed_common.testing import DiagnosticsPeer, Process
from weed_msgs.msg import WeedDetection, WeedDetectionArray, WeedTargetArray
from weed_sim.bag_frames import read_frames

BAGS = Path(__file__).resolve().parents[3] / 'bags'
CONFIG = Path(__file__).resolve().parents[1] / 'config'
RELIABLE = [{'history': 1, 'depth': 10, 'reliability': 1, 'durability': 2, 'liveliness': 1}]
OUTPUTS = ['/stereo/disparity_refined', '/weeds/targets', '/weeds/poses', '/weeds/markers']


def flat_yaml(values: dict, prefix: str = '') -> dict:
    flat = {}
    for key, value in values.items():
        if isinstance(value, dict):
            flat.update(flat_yaml(value, f'{prefix}{key}.'))
        else:
            flat[prefix + key] = value
    return flat


def test_yaml_defaults_match_the_declared_parameters():
    values = yaml.safe_load((CONFIG / 'localizer.yaml').read_text())['localizer']['ros__parameters']
    assert flat_yaml(values) == {spec.name: spec.default for spec in LOCALIZER_PARAMETERS}


def input_bag(source: Path, out: Path, base_confidence: float = 0.0) -> list:
    """A bag of what the two nodes consume.

    Left image and camera_info from `source`, SGBM disparity of each pair (as the disparity node
    computes it), and the true weeds and crops as detections (score 0.9), their true bases as the
    keypoints with `base_confidence` (0: the box centre, as a detector without a keypoint head sends).
    """
    frames = list(read_frames(source))
    # SGBM as the disparity node runs it by default: its search window over the working range.
    estimator = SgbmEstimator(SgbmConfig(*search_window(frames[0].stereo)))
    window = estimator.config
    types = {'/stereo/left/image_rect': 'sensor_msgs/msg/Image',
             '/stereo/left/camera_info': 'sensor_msgs/msg/CameraInfo',
             '/stereo/disparity': 'stereo_msgs/msg/DisparityImage',
             '/detections': 'weed_msgs/msg/WeedDetectionArray'}
    with BagWriter(out) as bag:
        for name, type_name in types.items():
            bag.add_topic(name, type_name, RELIABLE)
        for frame in frames:
            left = frame.messages['/stereo/left/image_rect']
            camera = frame.stereo
            disparity = DisparityImage(header=left.header, f=camera.fx, t=camera.baseline_m, delta_d=1 / 16,
                                       image=numpy_to_image(estimator(frame.left, frame.right), '32FC1', left.header),
                                       min_disparity=float(window.min_disparity),
                                       max_disparity=float(window.min_disparity + window.num_disparities - 1))
            detections = WeedDetectionArray(header=left.header, image_width=camera.width, image_height=camera.height)
            truth = frame.messages['/ground_truth/targets']
            for t in (*truth.targets, *truth.crops):
                if base_confidence > 0:   # the base's pixel, in edge coordinates as the box
                    base_x, base_y = camera.project(np.array([t.position_camera.x, t.position_camera.y,
                                                              t.position_camera.z])) + 0.5
                else:
                    base_x, base_y = (t.x_min + t.x_max) / 2, (t.y_min + t.y_max) / 2
                detections.detections.append(WeedDetection(class_id=t.class_id, label=t.label, score=0.9,
                                                           x_min=t.x_min, y_min=t.y_min, x_max=t.x_max, y_max=t.y_max,
                                                           base_x=float(base_x), base_y=float(base_y),
                                                           base_confidence=base_confidence))
            for name, message in (('/stereo/left/image_rect', left),
                                  ('/stereo/left/camera_info', frame.messages['/stereo/left/camera_info']),
                                  ('/stereo/disparity', disparity), ('/detections', detections)):
                bag.write(name, serialize_message(message), frame.stamp_ns)
    return frames


def run_graph(env, tmp_path: Path, bag: Path, *localizer_args: str) -> dict[str, list]:
    """Both nodes, a recorder of their outputs, the player; returns the recorded messages by topic."""
    lossless = [f'qos_overrides./{topic}.subscription.{policy}' for topic in
                ('stereo/disparity', 'stereo/left/image_rect', 'stereo/left/camera_info', 'stereo/disparity_refined')
                for policy in ('reliability:=reliable', 'depth:=10')]
    ros_args = [item for argument in lossless for item in ('-p', argument)]
    wls = Process([find_executable('wls_refiner', 'wls_refiner_node'), '--ros-args', *ros_args], env)
    localizer = Process([find_executable('localizer', 'localizer_node'), '--ros-args', *ros_args,
                         *[item for argument in localizer_args for item in ('-p', argument)]], env)
    wls.wait_for_line('adaptive WLS ready')
    localizer.wait_for_line('waiting for refined disparity')
    tool = find_executable('weed_bag', 'bag')
    recorder = Process([tool, 'record', *OUTPUTS, '-o', tmp_path / 'out', '--no-progress'], env)
    for topic in OUTPUTS:
        recorder.wait_for_line(f'{topic}: publisher connected')
    player = Process([tool, 'play', bag, '--rate', '0.5', '--wait-for-subscribers', '10', '--no-progress'], env)
    assert player.wait(90) == 0, player.output
    time.sleep(2.0)
    assert recorder.stop() == 0
    assert wls.stop() == 0, wls.output
    assert localizer.stop() == 0, localizer.output
    kinds = dict(zip(OUTPUTS, (DisparityImage, WeedTargetArray, PoseArray, MarkerArray)))
    recorded = {topic: [] for topic in OUTPUTS}
    for message in BagReader(tmp_path / 'out').messages():
        recorded[message.topic].append(deserialize_message(message.data, kinds[message.topic]))
    return recorded


def xyz(point) -> np.ndarray:
    return np.array([point.x, point.y, point.z])


# Measured on sim_static_300mm (320x200, fx 190 px: 1 px of disparity is 24 mm of depth at 0.3 m; 6 weeds and
# 2 crops a frame), the true bases as keypoints: all 8 plants a frame, aimed by keypoint; weeds' aim point 3D
# error 3.3-9.8 mm, median 7.7 mm, mostly depth (3-9 mm short: SGBM's ground disparity is too large); the crops
# 13-14 mm and 28 mm (a seedling 11x3 px under two weeds' leaves, whose ring is mostly leaves). Footprint radii
# 84-97 % of the truth's (the truth's is at the base's depth, the localizer's at the plant's nearer one). Before
# keypoints (the canopy aim) the weeds' median error was 11.1 mm, the barnyard grass 50-86 mm off.
# Without keypoints, boxes alone merge this dense scene (a seedling's box lies inside two weeds' boxes) into 2
# crops and 1 weed: the merge.base_distance test is what keeps the plants apart.
def test_static_bag_gives_one_output_per_frame_with_targets_and_crops_near_the_truth(env, tmp_path):
    frames = input_bag(BAGS / 'sim_static_300mm', tmp_path / 'in', base_confidence=0.9)
    recorded = run_graph(env, tmp_path, tmp_path / 'in')
    stamps = [f.messages['/stereo/left/image_rect'].header.stamp for f in frames]
    for topic in OUTPUTS:
        assert len(recorded[topic]) == len(frames) == 3, topic
    for refined, stamp in zip(recorded['/stereo/disparity_refined'], stamps):
        assert refined.header.stamp == stamp
        values = image_to_numpy(refined.image)
        assert values.shape == (200, 320) and np.isfinite(values).mean() > 0.99
    hand_eye = HandEye.load(default_hand_eye_file())
    errors, crop_errors, ids, crop_ids = [], [], [], []
    for frame, targets, poses, markers in zip(frames, *(recorded[t] for t in OUTPUTS[1:])):
        assert targets.header.stamp == poses.header.stamp == frame.messages['/stereo/left/image_rect'].header.stamp
        assert targets.laser_frame_id == poses.header.frame_id == 'laser_link'
        truth = frame.messages['/ground_truth/targets']
        assert len(targets.targets) == len(truth.targets) == 6 and len(targets.crops) == len(truth.crops) == 2
        assert not any(is_crop(t.label) for t in targets.targets) and all(is_crop(c.label) for c in targets.crops)
        ids.append(sorted(t.track_id for t in targets.targets))
        crop_ids.append(sorted(c.track_id for c in targets.crops))
        # Only the weeds are poses: what a subscriber without weed_msgs would shoot at.
        np.testing.assert_array_equal([xyz(p.position) for p in poses.poses],
                                      [xyz(t.position_laser) for t in targets.targets])
        for found, true, found_errors in ((targets.targets, truth.targets, errors),
                                          (targets.crops, truth.crops, crop_errors)):
            for target in found:
                assert target.aim_method == 'keypoint'
                np.testing.assert_allclose(hand_eye.to_laser(xyz(target.position_camera)), xyz(target.position_laser),
                                           atol=1e-6)
                nearest = min(true, key=lambda t: abs(t.x_min - target.x_min) + abs(t.y_min - target.y_min))
                found_errors.append(np.linalg.norm(xyz(target.position_camera) - xyz(nearest.position_camera)))
                # The bag's truth radius is half the true box's diagonal; the localizer's reaches from the aim
                # point to the farthest leaf pixel in the box plus a pad: about half the box's side for a
                # round plant on a centred base, never beyond the box's farthest corner (twice the truth).
                pad = DepthOptions().footprint_pad_m
                assert 0.5 * nearest.radius < target.radius < 2.0 * nearest.radius + pad
                assert target.age.sec > 0 or target.age.nanosec > 0
        assert markers.markers[0].action == Marker.DELETEALL
        namespaces = [m.ns for m in markers.markers[1:]]
        assert sorted(namespaces) == sorted(['weeds', 'weed_labels'] * 6 + ['crops', 'crop_labels'] * 2)
        discs = [m for m in markers.markers if m.ns == 'crops']
        assert sorted(m.scale.x / 2 for m in discs) == pytest.approx(sorted(c.radius for c in targets.crops))
    # A static scene keeps its track ids.
    assert ids[0] == ids[1] == ids[2] and crop_ids[0] == crop_ids[1] == crop_ids[2]
    assert np.median(errors) < 0.012 and np.max(errors) < 0.015
    assert np.max(crop_errors) < 0.035


# Measured on sim_conveyor (belt at 50 mm/s along the camera's x): speed 50-55 mm/s across the belt plane and
# |v_z| up to 16 mm/s on the four tracks seen 3+ times.
def test_conveyor_tracks_get_the_belt_velocity(env, tmp_path):
    input_bag(BAGS / 'sim_conveyor', tmp_path / 'in')
    recorded = run_graph(env, tmp_path, tmp_path / 'in')
    assert len(recorded['/weeds/targets']) == 6
    seen = {}
    for targets in recorded['/weeds/targets']:
        for target in targets.targets:
            # Detections without a keypoint (base_confidence 0): the plant pixels' centroid is the aim.
            assert target.aim_method == 'canopy', target
            seen.setdefault(target.track_id, []).append(target)
    long_tracks = [history for history in seen.values() if len(history) >= 3]
    assert long_tracks
    for history in long_tracks:
        velocity = history[-1].velocity
        # Depth (z) is the noisy axis at this resolution: one disparity pixel is 24 mm.
        assert abs(np.hypot(velocity.x, velocity.y) - 0.05) < 0.015 and abs(velocity.z) < 0.03


def test_an_invalid_hand_eye_file_is_a_clear_start_error(env, tmp_path):
    bad = tmp_path / 'hand_eye.yaml'
    bad.write_text('matrix: [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n')
    node = Process([find_executable('localizer', 'localizer_node'), '--ros-args', '-p', f'hand_eye_file:={bad}'], env)
    assert node.wait(30) == 2
    assert 'not orthonormal' in node.output


@pytest.mark.parametrize('frame_id, disparity_height, error, logged', [
    ('oak_left_camera_optical_frame', 48, 'size mismatch', 'dropped a frame: disparity is 64x48, camera_info 64x40'),
    ('some_other_camera', 40, 'wrong frame', "dropped a frame: it is in 'some_other_camera', the hand-eye "
                                             "transform is from 'oak_left_camera_optical_frame'"),
])
def test_a_frame_the_localizer_cannot_use_is_counted_and_skipped(env, ros_domain_id, frame_id, disparity_height,
                                                                 error, logged):
    node = Process([find_executable('localizer', 'localizer_node')], env)
    node.wait_for_line('waiting for refined disparity')
    with DiagnosticsPeer() as peer:
        publishers = [peer.publisher(kind, topic) for kind, topic in (
            (DisparityImage, '/stereo/disparity_refined'), (WeedDetectionArray, '/detections'),
            (CameraInfo, '/stereo/left/camera_info'), (Image, '/stereo/left/image_rect'))]
        stamp = [0]

        def publish() -> None:
            stamp[0] += 1
            messages = [DisparityImage(image=numpy_to_image(np.full((disparity_height, 64), 10.0, np.float32), '32FC1'),
                                       f=100.0, t=0.02),
                        WeedDetectionArray(detections=[WeedDetection(score=0.8, x_min=10.0, y_min=10.0, x_max=30.0,
                                                                     y_max=30.0)]),
                        CameraInfo(width=64, height=40, p=[100.0, 0, 32, 0, 0, 100, 20, 0, 0, 0, 1, 0]),
                        numpy_to_image(np.zeros((40, 64, 3), np.uint8), 'rgb8')]
            for publisher, message in zip(publishers, messages):
                message.header.stamp.nanosec = stamp[0]
                message.header.frame_id = frame_id
                publisher.publish(message)

        counts = peer.publish_until(publish, '/localizer', error)
        assert counts.get('frames out total', '0') == '0'
    assert node.popen.poll() is None
    assert logged in node.output
    assert node.stop() == 0
