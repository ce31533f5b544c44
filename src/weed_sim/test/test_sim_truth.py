"""The simulator's ground truth is exact and consistent with its images."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from weed_sim.camera import StereoCamera
from weed_sim.ground_truth import frame_truth
from weed_sim.imaging import develop_pair, Sensor
from weed_sim.render import StereoRenderer
from weed_sim.scene import generate_board, generate_scene
from weed_sim.sequences import conveyor_sequence, render_sequence, static_sequence

CAMERA = StereoCamera().scaled(0.5)  # 640x400, fx 380: small enough for quick tests


@pytest.fixture(scope='module')
def renderer():
    return StereoRenderer(CAMERA)


@pytest.fixture(scope='module')
def mixed(renderer):
    scene = generate_scene(7, CAMERA, kind='many', lighting='overcast')
    return scene, renderer.render(scene)


def test_right_view_warped_by_truth_matches_left(mixed):
    scene, render = mixed
    truth = frame_truth(scene, CAMERA, render)
    noiseless = Sensor(noise=False, blur_sigma=0.0)
    left, right = (im.astype(np.float32) for im in develop_pair(render, scene.lighting, noiseless, None))
    h, w = truth.disparity.shape
    cols, rows = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    x_right = cols - truth.disparity
    warped = cv2.remap(right, x_right, rows, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1)
    right_depth = cv2.remap(render.right.depth, x_right, rows, cv2.INTER_NEAREST)
    # Not occluded: the right camera sees the same surface (same depth) at x - d.
    visible = ((truth.disparity > 0) & (x_right > 1) & (np.abs(right_depth - truth.depth) < 0.002)
               & (warped[..., 0] >= 0))
    assert visible.mean() > 0.9
    error = np.abs(warped - left)[visible]
    assert np.median(error) < 2.0  # grey levels of 255; specular highlights differ a little per view
    assert np.mean(error < 8) > 0.97


def test_depth_is_exact_at_known_points(renderer):
    board = generate_board(3, CAMERA)
    render = renderer.render(board)
    truth = frame_truth(board, CAMERA, render)
    for marker in truth.markers_camera:
        u, v = CAMERA.stereo.project(marker)
        assert render.left.depth[int(round(v)), int(round(u))] == pytest.approx(marker[2], abs=2e-4)
        # d = fx * B / Z: the dot's centre in the right image sits d pixels to the left.
        d = truth.disparity[int(round(v)), int(round(u))]
        assert d == pytest.approx(CAMERA.stereo.disparity_from_depth(marker[2]), rel=1e-3)
    ids = np.unique(render.left.instance[render.left.instance >= 2000])
    for instance in ids:
        left_cols = np.nonzero(render.left.instance == instance)[1]
        right_cols = np.nonzero(render.right.instance == instance)[1]
        marker = truth.markers_camera[instance - 2000]
        expected = CAMERA.stereo.disparity_from_depth(marker[2])
        assert left_cols.mean() - right_cols.mean() == pytest.approx(expected, abs=0.15)


def test_boxes_are_tight_around_each_plants_own_pixels(mixed):
    scene, render = mixed
    truth = frame_truth(scene, CAMERA, render)
    assert len(truth.plants) >= 5
    for plant in truth.plants:
        rows, cols = np.nonzero(truth.mask(plant.instance))
        assert len(rows) == plant.visible_pixels
        x0, y0, x1, y1 = plant.box
        assert (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1) == (x0, y0, x1, y1)
        # The mask holds this plant's pixels only, and they are leaves or stems in front of the ground.
        assert np.all(render.left.instance[rows, cols] == plant.instance)
        assert np.all(truth.depth[rows, cols] > 0)


def test_reference_points_are_the_plant_bases_on_the_ground(mixed):
    scene, render = mixed
    truth = frame_truth(scene, CAMERA, render)
    for plant in truth.plants:
        placed = next(p for p in scene.plants if p.instance == plant.instance)
        x, y, z = placed.reference_world
        assert z == pytest.approx(float(scene.ground.height_at(x, y)), abs=1e-9)
        world_again = CAMERA.rotation_world_from_camera() @ plant.reference_camera + CAMERA.position()
        assert np.allclose(world_again, placed.reference_world, atol=1e-9)
        x0, y0, x1, y1 = plant.box
        u, v = plant.reference_pixel
        margin = 0.25 * max(x1 - x0, y1 - y0)
        if plant.visible_pixels > 200 and x0 > 0 and x1 < CAMERA.stereo.width:
            assert x0 - margin <= u <= x1 + margin and y0 - margin <= v <= y1 + margin


def test_same_seed_same_frames_other_seed_other_frames(renderer):
    def first_frame(seed):
        return next(render_sequence(static_sequence(seed, CAMERA, 0.3, frames=1), renderer=renderer))

    a, b, c = first_frame(11), first_frame(11), first_frame(12)
    assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)
    assert np.array_equal(a.truth.disparity, b.truth.disparity)
    assert not np.array_equal(a.left, c.left)


def test_static_frames_differ_only_by_noise(renderer):
    frames = list(render_sequence(static_sequence(5, CAMERA, 0.5, frames=2), renderer=renderer))
    difference = frames[0].left.astype(int) - frames[1].left.astype(int)
    assert np.array_equal(frames[0].truth.depth, frames[1].truth.depth)
    assert 0.5 < difference.std() < 8.0  # fresh sensor noise, same scene


def test_conveyor_moves_plants_and_switches_targets(renderer):
    spec = conveyor_sequence(9, CAMERA, speed=0.1, frames=4, switch_frame=2)
    (_, removed, placed), = spec.switches
    frames = list(render_sequence(spec, renderer=renderer))
    seen = [{p.instance for p in f.truth.plants} for f in frames]
    assert placed not in seen[0] and placed not in seen[1]
    assert removed not in seen[2] and removed not in seen[3]
    common = next(iter(seen[0] & seen[1] - {removed}))
    first = next(p for p in frames[0].truth.plants if p.instance == common).reference_camera
    second = next(p for p in frames[1].truth.plants if p.instance == common).reference_camera
    # 0.1 m/s for 0.1 s along world +x, which is the camera's +x when looking straight down.
    assert second - first == pytest.approx([0.01, 0.0, 0.0], abs=1e-9)


def test_one_renderer_serves_every_pose_of_a_dataset(renderer):
    """Dataset scenes share one renderer but each has its own height: the soil's disparity follows it."""
    base = renderer.camera
    for height in (0.3, 0.6):
        spec = static_sequence(7, base.at(height, 0.0), height, frames=1, kind='single')
        frame = next(iter(render_sequence(spec, renderer=renderer)))
        soil = frame.truth.disparity[frame.truth.instance < 0]
        assert np.median(soil) == pytest.approx(base.stereo.disparity_from_depth(height), rel=0.05)
    with pytest.raises(ValueError, match='this renderer draws'):
        renderer.render(spec.scene, camera=base.scaled(0.5))
