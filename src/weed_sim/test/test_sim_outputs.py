"""Laser spot, bags, and datasets from the simulator."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from weed_bag import BagReader
from weed_common.ament import find_executable
from weed_common.testing import Process
from weed_sim import export
from weed_sim.camera import StereoCamera
from weed_sim.cli import main as sim_main
from weed_sim.laser import beam_hit, LaserUnit
from weed_sim.plants import CLASS_NAMES
from weed_sim.render import StereoRenderer
from weed_sim.sequences import board_sequence, render_sequence, static_sequence

CAMERA = StereoCamera().scaled(0.5)


@pytest.fixture(scope='module')
def renderer():
    return StereoRenderer(CAMERA)


def test_laser_aimed_at_a_marker_hits_it_and_shows_in_both_views(renderer):
    spec = board_sequence(4, CAMERA, 0.3, frames=2)
    laser = LaserUnit(position_camera=np.array([0.05, -0.02, 0.0]))
    target = {}

    def aim(index, previous_truth):
        if previous_truth is None:
            return None  # laser off in the first frame
        target['marker'] = previous_truth.markers_camera[7]
        return laser.angles_towards(target['marker'])

    dark, lit = list(render_sequence(spec, renderer=renderer, laser=laser, command=aim))
    assert dark.laser_point_camera is None
    # The beam meets the board at the dot it was aimed at (the dot is 0.2 mm proud of it).
    assert np.linalg.norm(lit.laser_point_camera - target['marker']) < 0.001
    u, v = CAMERA.stereo.project(target['marker'])
    redness = lit.left[..., 0].astype(int) - lit.left[..., 1].astype(int)
    assert redness[int(round(v)), int(round(u))] > 100
    ur = u - CAMERA.stereo.disparity_from_depth(target['marker'][2])
    red_right = lit.right[..., 0].astype(int) - lit.right[..., 1].astype(int)
    assert red_right[int(round(v)), int(round(ur))] > 100
    assert (redness > 100).sum() < 200  # a spot, not a flood


def test_beam_blocked_by_nothing_misses(renderer):
    spec = board_sequence(4, CAMERA, 0.3, frames=1)
    render = renderer.render(spec.scene)
    assert beam_hit(LaserUnit(), 0.0, 1.5, CAMERA, render.left) is None  # aimed out of the view


def test_bag_has_images_camera_info_and_truth_and_plays(tmp_path, renderer, env):
    spec = static_sequence(21, CAMERA.scaled(0.5), 0.3, frames=2)
    count = export.write_bag(tmp_path / 'bag', render_sequence(spec), spec.camera)
    assert count == 2
    reader = BagReader(tmp_path / 'bag')
    assert set(reader.topics) == set(export.TOPICS)
    assert all(topic.message_count == 2 for topic in reader.topics.values())
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CameraInfo

    from weed_msgs.msg import WeedTargetArray
    by_topic = {}
    for message in reader.messages():
        by_topic.setdefault(message.topic, []).append(message)
    info = deserialize_message(by_topic['/stereo/right/camera_info'][0].data, CameraInfo)
    assert info.p[3] == pytest.approx(-spec.camera.stereo.fx * spec.camera.stereo.baseline_m)  # right: P[3] = -fx * B
    left_info = deserialize_message(by_topic['/stereo/left/camera_info'][0].data, CameraInfo)
    assert left_info.p[3] == 0.0
    targets = deserialize_message(by_topic['/ground_truth/targets'][0].data, WeedTargetArray)
    assert targets.targets and all(t.position_camera.z > 0.25 for t in targets.targets)
    stamps = {m.topic: [x.log_time_ns for x in by_topic[m.topic]] for m in reader.messages()}
    assert len({tuple(s) for s in stamps.values()}) == 1  # truth and images share their stamps
    player = Process([find_executable('weed_bag', 'bag'), 'play', tmp_path / 'bag', '--no-progress'], env)
    assert player.wait(60) == 0, player.output
    assert f'published {2 * len(export.TOPICS)} messages' in player.output


def test_yolo_and_stereo_sets_split_by_scene(tmp_path):
    sim_main(['yolo', '--scenes', '6', '--out', str(tmp_path / 'yolo'), '--scale', '0.25'])
    sim_main(['stereo', '--scenes', '3', '--out', str(tmp_path / 'stereo'), '--scale', '0.25'])
    data = yaml.safe_load((tmp_path / 'yolo' / 'data.yaml').read_text())
    assert data['names'] == list(CLASS_NAMES) and data['nc'] == 6
    images = sorted((tmp_path / 'yolo' / 'images').rglob('*.jpg'))
    assert len(images) == 6
    scenes_by_split = {}
    for image in images:
        scenes_by_split.setdefault(image.parent.name, set()).add(image.name.split('_')[0])
        label = tmp_path / 'yolo' / 'labels' / image.parent.name / (image.stem + '.txt')
        for line in label.read_text().splitlines():
            class_id, cx, cy, w, h = line.split()
            assert 0 <= int(class_id) < 6
            assert all(0 <= float(x) <= 1 for x in (cx, cy, w, h))
    assert not (scenes_by_split.get('train', set()) & scenes_by_split.get('val', set()))
    lefts = sorted((tmp_path / 'stereo').rglob('*_left.png'))
    assert len(lefts) == 3
    disparity = np.load(str(lefts[0]).replace('_left.png', '_disparity.npy'))
    assert disparity.shape == cv2.imread(str(lefts[0])).shape[:2] and disparity.max() > 0


def test_split_is_by_scene_and_stable():
    assert export.split_of(3) == export.split_of(3)
    splits = [export.split_of(i) for i in range(1000)]
    assert 0.15 < splits.count('val') / 1000 < 0.25
