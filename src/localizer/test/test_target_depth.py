"""Representative depth and aim point on synthetic disparity maps with known geometry."""
from __future__ import annotations

import numpy as np
import pytest

from localizer.target_depth import (box_median_depth, DepthOptions, DepthWindow, fit_ground_plane, footprint_radius,
                                    GroundPlane, keypoint_aim, measure_target, plane_sample_step)
from weed_common.stereo import RectifiedStereo

CAMERA = RectifiedStereo(width=320, height=200, fx=190.0, fy=190.0, cx=159.5, cy=99.5, baseline_m=0.02)


def plane_depth(normal: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Depth map of a plane: each pixel's ray meets normal . (X - point) = 0."""
    v, u = np.mgrid[0:CAMERA.height, 0:CAMERA.width]
    rays = CAMERA.ray(u, v)
    return (point @ normal) / (rays @ normal)


def to_disparity(depth: np.ndarray) -> np.ndarray:
    return CAMERA.disparity_from_depth(depth).astype(np.float32)


def scene(tilt: float = 0.0, noise_px: float = 0.0, seed: int = 0):
    """A plant on the ground beside a taller neighbour.

    Ground at 0.30 m (optionally tilted about x), a 30 mm-high plant disc at (160, 100) of radius
    12 px (a quarter of its box), and a taller neighbour reaching into the plant's box corner.
    """
    normal = np.array([0.0, -np.sin(tilt), -np.cos(tilt)])   # towards the camera
    ground = plane_depth(normal, np.array([0.0, 0.0, 0.30]))
    depth = ground.copy()
    v, u = np.mgrid[0:CAMERA.height, 0:CAMERA.width]
    plant = (u - 160) ** 2 + (v - 100) ** 2 <= 12 ** 2
    depth[plant] = ground[plant] - 0.03
    neighbour = (u - 184) ** 2 + (v - 76) ** 2 <= 6 ** 2
    depth[neighbour] = ground[neighbour] - 0.06
    disparity = to_disparity(depth)
    if noise_px:
        disparity += np.random.default_rng(seed).normal(0, noise_px, disparity.shape).astype(np.float32)
    return disparity, ground, depth, plant, normal


BOX = (140.0, 80.0, 181.0, 121.0)   # edge coordinates (pixels 140..180): a loose box around the plant


def test_flat_ground_plane_fit_recovers_the_plane():
    _, ground, *_ = scene(tilt=0.2)
    v, u = np.mgrid[0:40, 0:40]
    points = CAMERA.back_project(u, v, ground[:40, :40]).reshape(-1, 3)
    plane = fit_ground_plane(points)
    np.testing.assert_allclose(plane.normal, [0.0, -np.sin(0.2), -np.cos(0.2)], atol=1e-9)
    assert plane.noise_m < 1e-9


@pytest.mark.parametrize('tilt', [0.0, 0.25])
def test_canopy_depth_is_the_plants_median_not_the_boxes(tilt):
    disparity, ground, depth, plant, normal = scene(tilt=tilt)
    result = measure_target(disparity, BOX, CAMERA)
    assert result.method == 'canopy'
    truth = np.median(depth[plant])
    assert result.depth_m == pytest.approx(truth, abs=1e-4)
    # The box median includes soil and neighbour: it is off by millimetres.
    assert abs(box_median_depth(disparity, BOX, CAMERA) - truth) > 0.003
    # The neighbour's pixels are not counted: only the plant disc's.
    assert result.plant_pixels == pytest.approx(plant.sum(), rel=0.02)
    # Aim point: on the ground, under the plant's 3D centroid along the normal.
    v, u = np.nonzero(plant)
    centroid = CAMERA.back_project(u, v, depth[plant]).mean(axis=0)
    expected = centroid - ((centroid - [0, 0, 0.30]) @ normal) * normal
    np.testing.assert_allclose(result.base_camera, expected, atol=2e-4)
    assert abs((result.base_camera - [0, 0, 0.30]) @ normal) < 1e-4


def test_noisy_disparity_still_finds_the_plant():
    disparity, _, depth, plant, _ = scene(noise_px=0.1)
    result = measure_target(disparity, BOX, CAMERA)
    assert result.method == 'canopy'
    assert result.depth_m == pytest.approx(np.median(depth[plant]), abs=0.002)
    assert 0.0 < result.spread_m < 0.005


def test_a_flat_target_is_located_on_the_ground_plane():
    _, ground, *_ = scene(tilt=0.1)
    result = measure_target(to_disparity(ground), (40.0, 30.0, 61.0, 51.0), CAMERA)
    assert result.method == 'flat' and result.plant_pixels == 0
    u, v = 50.0, 40.0   # the box centre in pixel-centre coordinates
    np.testing.assert_allclose(result.base_camera, CAMERA.back_project(u, v, ground[40, 50]), atol=1e-6)
    assert result.depth_m == pytest.approx(ground[40, 50], abs=1e-6)


def test_invalid_surroundings_fall_back_to_the_box_median_and_no_data_gives_none():
    disparity, *_ = scene()
    holes = np.full_like(disparity, np.nan)
    holes[85:116, 145:176] = disparity[85:116, 145:176]   # only inside the box
    result = measure_target(holes, BOX, CAMERA)
    assert result.method == 'box'
    assert measure_target(np.full_like(disparity, np.nan), BOX, CAMERA) is None
    assert measure_target(disparity, (400.0, 10.0, 420.0, 30.0), CAMERA) is None   # off the image


def ground_under(u: float, v: float, normal: np.ndarray, point=(0.0, 0.0, 0.30)) -> np.ndarray:
    """Where the ray through pixel centre (u, v) meets the ground plane normal . (X - point) = 0."""
    ray = CAMERA.ray(u, v)
    return ray * (np.asarray(point) @ normal) / (ray @ normal)


KEYPOINT_UV = (155.3, 103.7)   # pixel-centre coordinates, under the plant disc's leaves
KEYPOINT = (KEYPOINT_UV[0] + 0.5, KEYPOINT_UV[1] + 0.5)   # the same point in edge coordinates, as a detector sends it


@pytest.mark.parametrize('tilt', [0.0, 0.25])
def test_a_confident_keypoint_aims_at_the_ground_under_its_pixel(tilt):
    disparity, ground, depth, plant, normal = scene(tilt=tilt)
    canopy = measure_target(disparity, BOX, CAMERA)
    result = measure_target(disparity, BOX, CAMERA, base=KEYPOINT, base_confidence=0.9)
    assert result.method == 'keypoint'
    # The leaves over the keypoint do not matter: its ray goes on to the ground behind them.
    assert plant[int(KEYPOINT_UV[1]), int(KEYPOINT_UV[0])]
    assert np.linalg.norm(result.base_camera - ground_under(*KEYPOINT_UV, normal)) < 5e-5
    # The representative depth is the plant's, as without the keypoint.
    assert (result.depth_m, result.spread_m, result.plant_pixels) == (canopy.depth_m, canopy.spread_m,
                                                                      canopy.plant_pixels)
    # The footprint is measured around the aim: the keypoint to the farthest plant pixel, plus the pad.
    farthest = farthest_plant_pixel(depth, ground, result.base_camera, normal)
    assert result.radius_m == pytest.approx(farthest + DepthOptions().footprint_pad_m, abs=1e-6)


def farthest_plant_pixel(depth: np.ndarray, ground: np.ndarray, aim: np.ndarray, normal: np.ndarray) -> float:
    """The farthest pixel standing on the ground inside BOX from `aim`, both dropped onto the ground (m)."""
    v, u = np.mgrid[0:CAMERA.height, 0:CAMERA.width]
    in_box = (u >= 140) & (u <= 180) & (v >= 80) & (v <= 120)
    leaves_mask = in_box & (depth < ground - 0.01)
    leaves = CAMERA.back_project(u[leaves_mask], v[leaves_mask], depth[leaves_mask])
    along_ground = (leaves - aim) - np.outer((leaves - aim) @ normal, normal)
    return float(np.linalg.norm(along_ground, axis=1).max())


@pytest.mark.parametrize('tilt', [0.0, 0.25])
def test_the_footprint_reaches_the_farthest_plant_pixel_not_the_box_corner(tilt):
    disparity, ground, depth, plant, normal = scene(tilt=tilt)
    result = measure_target(disparity, BOX, CAMERA, DepthOptions(footprint_pad_m=0.0))
    # Every plant pixel in the box counts, the neighbour's reaching in too: the zone errs on the safe side.
    farthest = farthest_plant_pixel(depth, ground, result.base_camera, normal)
    assert result.radius_m == pytest.approx(farthest, abs=1e-6)
    assert result.radius_m < footprint_radius(BOX, result.base_camera, CAMERA) - 0.005   # the loose box's corner
    padded = measure_target(disparity, BOX, CAMERA, DepthOptions(footprint_pad_m=0.003))
    assert padded.radius_m == pytest.approx(farthest + 0.003, abs=1e-6)


def test_a_plant_cut_by_the_image_border_keeps_the_box_corner_footprint():
    _, ground, *_ = scene()
    depth = ground.copy()
    v, u = np.mgrid[0:CAMERA.height, 0:CAMERA.width]
    depth[(u - 8) ** 2 + (v - 100) ** 2 <= 12 ** 2] -= 0.03   # a plant disc half outside the image
    box = (0.0, 80.0, 31.0, 121.0)
    result = measure_target(to_disparity(depth), box, CAMERA)
    assert result.method == 'canopy'
    assert result.radius_m == pytest.approx(footprint_radius(box, result.base_camera, CAMERA))


def test_a_keypoint_on_noisy_disparity_is_within_a_fraction_of_a_millimetre():
    disparity, _, _, _, normal = scene(noise_px=0.1)
    result = measure_target(disparity, BOX, CAMERA, base=KEYPOINT, base_confidence=0.9)
    assert result.method == 'keypoint'
    # 0.1 px of disparity noise is 2.4 mm of depth noise a pixel here; the ring's plane averages it.
    assert np.linalg.norm(result.base_camera - ground_under(*KEYPOINT_UV, normal)) < 5e-4


@pytest.mark.parametrize('confidence, base', [(0.3, KEYPOINT), (0.9, (float('nan'), 100.0)), (0.9, None)])
def test_a_doubtful_or_missing_keypoint_leaves_the_canopy_aim(confidence, base):
    disparity, *_ = scene()
    canopy = measure_target(disparity, BOX, CAMERA)
    result = measure_target(disparity, BOX, CAMERA, base=base, base_confidence=confidence)
    assert result.method == 'canopy'
    np.testing.assert_array_equal(result.base_camera, canopy.base_camera)


def test_the_confidence_threshold_is_an_option():
    disparity, *_ = scene()
    options = DepthOptions(min_keypoint_confidence=0.2)
    assert measure_target(disparity, BOX, CAMERA, options, base=KEYPOINT, base_confidence=0.3).method == 'keypoint'
    assert measure_target(disparity, BOX, CAMERA, options, base=KEYPOINT, base_confidence=0.1).method == 'canopy'


def test_without_a_ring_a_keypoint_takes_its_own_windows_depth():
    disparity, ground, depth, *_ = scene()
    holes = np.full_like(disparity, np.nan)
    holes[85:116, 145:176] = disparity[85:116, 145:176]   # only inside the box: no ground plane
    box_only = measure_target(holes, BOX, CAMERA)
    assert box_only.method == 'box'
    # A keypoint on bare soil (outside the plant disc): the soil's depth along its ray.
    soil = measure_target(holes, BOX, CAMERA, base=(150.5, 90.5), base_confidence=0.9)
    assert soil.method == 'keypoint'
    np.testing.assert_allclose(soil.base_camera, CAMERA.ray(150.0, 90.0) * 0.30, atol=1e-6)
    assert (soil.depth_m, soil.spread_m) == (box_only.depth_m, box_only.spread_m)
    # A keypoint under leaves: the window sees the leaves (30 mm above the soil), the documented limit.
    leaves = measure_target(holes, BOX, CAMERA, base=KEYPOINT, base_confidence=0.9)
    np.testing.assert_allclose(leaves.base_camera, CAMERA.ray(*KEYPOINT_UV) * 0.27, atol=1e-6)
    # A keypoint whose window holds no valid depth: the method that applies without it.
    empty = measure_target(holes, BOX, CAMERA, base=(142.5, 82.5), base_confidence=0.9)
    assert empty.method == 'box'
    np.testing.assert_array_equal(empty.base_camera, box_only.base_camera)


def test_a_keypoint_ray_that_misses_the_plane_takes_the_windows_depth():
    disparity, *_ = scene()
    behind = GroundPlane(normal=np.array([0.0, 0.0, 1.0]), point=np.array([0.0, 0.0, -0.3]), noise_m=0.0)
    assert behind.intersect(CAMERA.ray(150.0, 90.0)) is None
    np.testing.assert_allclose(keypoint_aim(disparity, (150.5, 90.5), CAMERA, behind),
                               CAMERA.ray(150.0, 90.0) * 0.30, atol=1e-6)
    # The window is keypoint_window_px wide around the keypoint's pixel (column c spans [c, c + 1)):
    # a 1-pixel window at the disc's edge sees the pixel the keypoint lies in, whichever side of its centre.
    one = DepthOptions(keypoint_window_px=1)
    inside, outside = (172.9, 100.2), (173.05, 100.2)   # in row 100, pixel 172 is the disc's last, 173 soil
    assert keypoint_aim(disparity, inside, CAMERA, None, one)[2] == pytest.approx(0.27)
    assert keypoint_aim(disparity, outside, CAMERA, None, one)[2] == pytest.approx(0.30)
    assert keypoint_aim(np.full_like(disparity, np.nan), (150.5, 90.5), CAMERA, None) is None
    assert keypoint_aim(disparity, (-50.0, -50.0), CAMERA, None) is None   # off the image


def test_the_footprint_radius_reaches_the_box_corner_farthest_from_the_aim():
    x_min, y_min, x_max, y_max = BOX
    centre = np.array([(x_min + x_max) / 2 - 0.5, (y_min + y_max) / 2 - 0.5])
    for aim_pixel, corner in ((centre, (x_max, y_max)), (centre + [10.0, 5.0], (x_min, y_min))):
        aim = CAMERA.ray(*aim_pixel) * 0.3
        far_corner = CAMERA.ray(corner[0] - 0.5, corner[1] - 0.5) * 0.3   # on the aim's plane of depth
        assert footprint_radius(BOX, aim, CAMERA) == pytest.approx(np.linalg.norm(far_corner - aim))
    # Centred, it is half the box's diagonal; a base off the centre has leaves farther on one side.
    assert footprint_radius(BOX, CAMERA.ray(*centre) * 0.3, CAMERA) == pytest.approx(
        np.hypot(x_max - x_min, y_max - y_min) / 2 * 0.3 / CAMERA.fx)


@pytest.mark.parametrize('field, value', [('min_keypoint_confidence', 1.5), ('min_keypoint_confidence', -0.1),
                                          ('keypoint_window_px', 0)])
def test_invalid_keypoint_options_are_refused(field, value):
    with pytest.raises(ValueError, match='depth options'):
        DepthOptions(**{field: value})


def test_leaf_disparity_spread_onto_the_soil_does_not_lift_the_ground():
    # Stereo matching carries a leaf's disparity a few pixels past its edge: soil-coloured pixels
    # at leaf height. Around a big plant whose box ring starts right at its leaves, a ground fit
    # through them sits too high (too near); the ring pixels near vegetation are left out.
    normal = np.array([0.0, 0.0, -1.0])
    ground = plane_depth(normal, np.array([0.0, 0.0, 0.30]))
    v, u = np.mgrid[0:CAMERA.height, 0:CAMERA.width]
    leaves = (np.abs(u - 160) <= 30) & (np.abs(v - 100) <= 30)
    fattened = (np.abs(u - 160) <= 33) & (np.abs(v - 100) <= 33)
    noise = np.random.default_rng(2).normal(0, 0.001, ground.shape)   # 1 mm of depth noise: the fit keeps 2 mm lifts
    depth = np.where(leaves, ground - 0.02, np.where(fattened, ground - 0.002, ground + noise))
    guide = np.zeros((CAMERA.height, CAMERA.width, 3), np.uint8)
    guide[...] = (120, 90, 70)                 # soil
    guide[leaves] = (60, 160, 50)              # green where the leaves are, not where their disparity spread
    box = (130.0, 70.0, 191.0, 131.0)          # tight around the leaves
    base = (150.5, 95.5)
    kept = measure_target(to_disparity(depth), box, CAMERA, guide=guide, base=base, base_confidence=0.9)
    naive = measure_target(to_disparity(depth), box, CAMERA, DepthOptions(vegetation_margin_px=-1), guide=guide,
                           base=base, base_confidence=0.9)
    truth = ground_under(base[0] - 0.5, base[1] - 0.5, normal)
    assert abs(kept.base_camera[2] - truth[2]) < 1e-4
    assert truth[2] - naive.base_camera[2] > 2.5e-4   # the fattened band lifts the naive plane


def test_ground_fit_of_the_sampled_ring_is_the_fit_of_the_whole_ring():
    # measure_target back-projects only the ring points the fit keeps: the fit must not change.
    disparity, *_ = scene(tilt=0.1, noise_px=0.2)
    v, u = np.mgrid[0:CAMERA.height, 0:CAMERA.width]
    points = CAMERA.back_project(u, v, CAMERA.depth_from_disparity(disparity)).reshape(-1, 3)
    assert len(points) > DepthOptions().max_plane_points
    sampled = points[::plane_sample_step(len(points))]
    assert len(sampled) <= DepthOptions().max_plane_points
    whole, presampled = fit_ground_plane(points), fit_ground_plane(sampled)
    assert np.array_equal(whole.normal, presampled.normal) and np.array_equal(whole.point, presampled.point)
    assert whole.noise_m == presampled.noise_m


def test_window_points_are_the_back_projected_pixels_of_the_mask():
    depth = CAMERA.depth_from_disparity(scene(noise_px=0.3)[0])[50:90, 100:170]
    mask = np.random.default_rng(4).random(depth.shape) < 0.3
    v, u = np.mgrid[50:90, 100:170]
    expected = CAMERA.back_project(u, v, depth)[mask]
    window = DepthWindow(depth, 50, 100, CAMERA)
    assert np.array_equal(window.points(mask), expected)
    assert np.array_equal(window.points(mask, 3), expected[::3])
