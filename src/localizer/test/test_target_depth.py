"""Representative depth and aim point on synthetic disparity maps with known geometry."""
from __future__ import annotations

import numpy as np
import pytest

from localizer.target_depth import box_median_depth, fit_ground_plane, measure_target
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
def test_plant_depth_is_the_plants_median_not_the_boxes(tilt):
    disparity, ground, depth, plant, normal = scene(tilt=tilt)
    result = measure_target(disparity, BOX, CAMERA)
    assert result.method == 'plant'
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
    assert result.method == 'plant'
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
