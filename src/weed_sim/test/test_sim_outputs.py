"""Laser spot, bags, and datasets from the simulator."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from weed_bag import BagReader
from weed_common.ament import find_executable
from weed_common.classes import CROP_LABEL
from weed_common.testing import Process
from weed_sim import export
from weed_sim.camera import StereoCamera
from weed_sim.cli import main as sim_main
from weed_sim.laser import beam_hit, LaserUnit
from weed_sim.plants import CLASS_NAMES
from weed_sim.render import StereoRenderer
from weed_sim.scene_seeds import dataset_scene, dataset_seeds, evaluation_scene
from weed_sim.sequences import board_sequence, render_sequence, static_sequence

CAMERA = StereoCamera().scaled(0.5)
CROP_CLASS_ID = len(CLASS_NAMES)   # the crop's row in a data set's classes, after the six weeds
BAGS = Path(__file__).resolve().parents[3] / 'bags'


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


@pytest.mark.parametrize('past_last_centre', [0.45, 0.49, 0.55])
def test_a_beam_meeting_the_surface_at_the_images_edge_is_found(renderer, past_last_centre):
    # Aimed at the last column's outer half (its edge is 0.5 px past its centre) and just beyond: the
    # bisection's points may project past the last column, and read the edge pixel's depth.
    spec = board_sequence(4, CAMERA, 0.3, frames=1)
    render = renderer.render(spec.scene)
    stereo = CAMERA.stereo
    u, v = stereo.width - 1 + past_last_centre, stereo.height / 2   # pixel-centre coordinates
    depth = float(render.left.depth[int(v), stereo.width - 1])
    point = np.array([(u - stereo.cx) * depth / stereo.fx, (v - stereo.cy) * depth / stereo.fy, depth])
    laser = LaserUnit()
    hit = beam_hit(laser, *laser.angles_towards(point), CAMERA, render.left)
    assert hit is not None and np.linalg.norm(hit - point) < 0.003


def test_bag_has_images_camera_info_and_truth_and_plays(tmp_path, renderer, env):
    spec = static_sequence(21, CAMERA.scaled(0.5), 0.3, frames=2)   # four weeds and a crop seedling
    frames = list(render_sequence(spec))
    count = export.write_bag(tmp_path / 'bag', frames, spec.camera)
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
    # Weeds in `targets`, crops in `crops`, each with its true base as the aim point.
    plants = frames[0].truth.plants
    assert len(targets.targets) == sum(p.is_weed for p in plants)
    assert len(targets.crops) == sum(not p.is_weed for p in plants) >= 1
    assert all(t.label != CROP_LABEL and t.class_id < CROP_CLASS_ID for t in targets.targets)
    assert all(t.label == CROP_LABEL and t.class_id == CROP_CLASS_ID for t in targets.crops)
    for target in [*targets.targets, *targets.crops]:
        plant = next(p for p in plants if p.instance == target.track_id - 1)
        assert [target.position_camera.x, target.position_camera.y, target.position_camera.z] == \
            pytest.approx(plant.reference_camera.tolist(), abs=1e-6)
        assert target.aim_method == 'truth' and 0 < target.radius < 0.2   # m: a seedling, not the whole view
    stamps = {m.topic: [x.log_time_ns for x in by_topic[m.topic]] for m in reader.messages()}
    assert len({tuple(s) for s in stamps.values()}) == 1  # truth and images share their stamps
    player = Process([find_executable('weed_bag', 'bag'), 'play', tmp_path / 'bag', '--no-progress'], env)
    assert player.wait(60) == 0, player.output
    assert f'published {2 * len(export.TOPICS)} messages' in player.output


@pytest.fixture(scope='module')
def yolo_set(tmp_path_factory):
    root = tmp_path_factory.mktemp('yolo')
    sim_main(['yolo', '--scenes', '6', '--out', str(root), '--scale', '0.25'])
    return root


def test_a_set_from_a_later_first_scene_holds_those_scenes_and_says_so(tmp_path, yolo_set):
    sim_main(['yolo', '--scenes', '2', '--first-scene', '4', '--out', str(tmp_path), '--scale', '0.25'])
    seeds = yaml.safe_load((tmp_path / 'data.yaml').read_text())['scene_seeds']
    assert seeds == dataset_seeds(2, 4) == [10_004, 10_005]
    later = sorted(p.relative_to(tmp_path) for p in (tmp_path / 'labels').rglob('*.txt'))
    assert [p.name for p in later] == ['scene00004_f00.txt', 'scene00005_f00.txt']
    for path in later:   # the same scenes as the set from scene 0 rendered
        assert (tmp_path / path).read_text() == (yolo_set / path).read_text()


def label_rows(root: Path):
    """(split, image width, image height, row fields) of every label row of a YOLO set."""
    for image in sorted((root / 'images').rglob('*.jpg')):
        height, width = cv2.imread(str(image)).shape[:2]
        label = root / 'labels' / image.parent.name / (image.stem + '.txt')
        for line in label.read_text().splitlines():
            yield image.parent.name, width, height, line.split()


def test_yolo_and_stereo_sets_split_by_scene(tmp_path, yolo_set):
    sim_main(['stereo', '--scenes', '3', '--out', str(tmp_path / 'stereo'), '--scale', '0.25'])
    data = yaml.safe_load((yolo_set / 'data.yaml').read_text())
    assert data['names'] == list(export.DATASET_CLASSES) == [*CLASS_NAMES, CROP_LABEL] and data['nc'] == 7
    assert data['kpt_shape'] == [1, 3] and data['flip_idx'] == [0]   # one keypoint (the base), x y visibility
    assert data['scene_seeds'] == dataset_seeds(6) == [10_000, 10_005]
    images = sorted((yolo_set / 'images').rglob('*.jpg'))
    assert len(images) == 6
    scenes_by_split = {}
    for image in images:
        scenes_by_split.setdefault(image.parent.name, set()).add(image.name.split('_')[0])
    classes, visibilities = set(), set()
    for _, _, _, row in label_rows(yolo_set):
        assert len(row) == 8   # class cx cy w h kx ky v
        class_id, cx, cy, w, h, kx, ky, v = int(row[0]), *map(float, row[1:7]), int(row[7])
        assert 0 <= class_id <= CROP_CLASS_ID
        assert all(0 <= x <= 1 for x in (cx, cy, w, h, kx, ky))
        assert v in (0, 1, 2) and (v > 0 or kx == ky == 0)   # outside the image: 0 0 0
        classes.add(class_id)
        visibilities.add(v)
    assert CROP_CLASS_ID in classes and {1, 2} <= visibilities   # crops are labelled; bases seen and covered
    assert not (scenes_by_split.get('train', set()) & scenes_by_split.get('val', set()))
    lefts = sorted((tmp_path / 'stereo').rglob('*_left.png'))
    assert len(lefts) == 3
    disparity = np.load(str(lefts[0]).replace('_left.png', '_disparity.npy'))
    assert disparity.shape == cv2.imread(str(lefts[0])).shape[:2] and disparity.max() > 0


def test_a_labelled_base_lies_in_its_box(yolo_set):
    # The box bounds the plant's visible pixels; its base, where the stem meets the soil, is inside it
    # but for a plant whose leaves lean away from a bare stem: then it sticks out by a pixel or so
    # (measured on 24 scenes at this resolution, 320x200: 97 % inside, 99.5 % within 1 px, at most 3.2 px).
    outside = []
    for _, width, height, row in label_rows(yolo_set):
        cx, cy, w, h, kx, ky = (float(x) * scale for x, scale in zip(row[1:7], (width, height) * 3))
        if int(row[7]) == 0:
            continue
        outside.append(max(cx - w / 2 - kx, kx - cx - w / 2, cy - h / 2 - ky, ky - cy - h / 2, 0.0))
    outside = np.array(outside)
    assert len(outside) > 20
    assert np.mean(outside <= 1.0) >= 0.95
    assert outside.max() <= 4.0


def plant_bases(spec) -> np.ndarray:
    return np.array([plant.reference_world for plant in spec.scene.plants]).reshape(-1, 3)


def test_evaluation_scenes_never_repeat_a_data_set_scene():
    camera = StereoCamera().scaled(0.25)
    # The seeds themselves: another generator stream than any data-set scene's, at any height.
    training_streams = {tuple(np.random.default_rng(dataset_scene(j, camera).seed).random(4)) for j in range(51)}
    assert len(training_streams) == 51
    for seed in range(4):
        for index in range(4):
            for height_m in (0.3, 0.5, 0.8):
                spec = evaluation_scene(seed, index, camera, height_m)
                assert tuple(np.random.default_rng(spec.seed).random(4)) not in training_streams
    # And the scenes, generated (not rendered): no evaluation plant stands where a training plant stood.
    training_bases = np.concatenate([plant_bases(dataset_scene(j, camera)) for j in range(51)])
    for seed in range(4):
        for index in range(4):
            spec = evaluation_scene(seed, index, camera, 0.3)
            bases = plant_bases(spec)
            assert np.array_equal(bases, plant_bases(evaluation_scene(seed, index, camera, 0.3)))   # reproducible
            nearest = np.linalg.norm(bases[:, None, :2] - training_bases[None, :, :2], axis=2).min()
            assert nearest > 1e-6
    assert not np.array_equal(plant_bases(evaluation_scene(0, 0, camera, 0.3)),
                              plant_bases(evaluation_scene(1, 0, camera, 0.3)))


def test_bundled_bags_carry_crops_apart_from_weeds():
    from rclpy.serialization import deserialize_message

    from weed_msgs.msg import WeedTargetArray
    crops = 0
    for name in ('sim_static_300mm', 'sim_conveyor'):
        message = next(m for m in BagReader(BAGS / name).messages() if m.topic == '/ground_truth/targets')
        truth = deserialize_message(message.data, WeedTargetArray)
        assert truth.targets and all(t.label != CROP_LABEL for t in truth.targets)
        assert all(t.label == CROP_LABEL and t.class_id == CROP_CLASS_ID for t in truth.crops)
        assert all(t.aim_method == 'truth' for t in [*truth.targets, *truth.crops])
        crops += len(truth.crops)
    assert crops >= 1


def test_split_is_by_scene_and_stable():
    assert export.split_of(3) == export.split_of(3)
    splits = [export.split_of(i) for i in range(1000)]
    assert 0.15 < splits.count('val') / 1000 < 0.25
