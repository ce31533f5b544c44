"""The things set for learned stereo: exact geometry, disparity that aligns the two views, `sim stereo --mix`."""
from __future__ import annotations

import argparse

import cv2
import numpy as np
import pytest

from weed_sim.cli import is_things_scene, main as sim_main, parse_mix
from weed_sim.scene_seeds import things_scene_seed
from weed_sim.things import cast, MAX_DISPARITY_WIDTHS, procedural_texture, render_things, Thing

WIDTH, HEIGHT = 192, 120


@pytest.fixture(scope='module')
def frame():
    return render_things(things_scene_seed(3), WIDTH, HEIGHT)


def rays_through(columns: list[float], rows: list[float], fx: float) -> np.ndarray:
    """The grid of rays through those pixel columns and rows (increasing) of a WIDTH x HEIGHT view."""
    x, y = np.meshgrid((np.array(columns) - WIDTH / 2) / fx, (np.array(rows) - HEIGHT / 2) / fx)
    return np.stack([x, y, np.ones_like(x)], -1)


@pytest.mark.parametrize('shape, size, nearest', [('sphere', [0.5, 0.5, 0.5], 4.5), ('box', [0.3, 0.4, 0.25], 4.75),
                                                  ('cylinder', [0.2, 0.0, 0.6], 4.4), ('leaf', [1.0, 0.5, 0.0], 5.0)])
def test_a_ray_through_a_things_centre_meets_its_near_surface(shape, size, nearest):
    texture = procedural_texture(np.random.default_rng(0))
    # Cylinder and leaf: their axes (local z) turned to face the camera, so the ray meets the cap / plate.
    thing = Thing(shape, np.array([0.0, 0.0, 5.0]), np.eye(3), np.array(size, float), texture, 100.0)
    rays = rays_through([0.0, WIDTH / 2], [0.0, HEIGHT / 2], fx=100.0)
    depth, colour = cast([thing], np.zeros(3), rays, light=np.array([0.0, 0.0, -1.0]), ambient=0.2)
    assert depth[1, 1] == pytest.approx(nearest) and np.isinf(depth[0, 0])   # the corner ray passes beside it
    assert colour[1, 1].max() > 0 and not colour[0, 0].any()


def test_the_right_views_ray_meets_the_same_point_one_disparity_to_the_left():
    thing = Thing('sphere', np.array([0.3, -0.2, 8.0]), np.eye(3), np.array([1.0, 1.0, 1.0]),
                  procedural_texture(np.random.default_rng(1)), 50.0)
    fx = 150.0
    left_ray = rays_through([100.0], [58.0], fx)
    depth, _ = cast([thing], np.zeros(3), left_ray, np.array([0, 0, -1.0]), 0.2)
    point = depth[0, 0] * left_ray[0, 0]
    disparity = fx / depth[0, 0]      # the baseline is the unit
    right_ray = rays_through([100.0 - disparity], [58.0], fx)
    right_depth, _ = cast([thing], np.array([1.0, 0, 0]), right_ray, np.array([0, 0, -1.0]), 0.2)
    right_point = np.array([1.0, 0, 0]) + right_depth[0, 0] * right_ray[0, 0]
    assert np.linalg.norm(right_point - point) < 1e-9


def test_a_scene_is_the_same_for_its_seed_and_another_for_another(frame):
    again = render_things(things_scene_seed(3), WIDTH, HEIGHT)
    other = render_things(things_scene_seed(4), WIDTH, HEIGHT)
    assert np.array_equal(frame.left, again.left) and np.array_equal(frame.disparity, again.disparity)
    assert not np.array_equal(frame.left, other.left)


def test_every_pixel_has_a_disparity_in_range_and_the_right_view_warps_onto_the_left(frame):
    assert frame.left.shape == frame.right.shape == (HEIGHT, WIDTH, 3) and frame.disparity.shape == (HEIGHT, WIDTH)
    assert frame.disparity.min() >= 0.5                              # the background plate is everywhere
    assert frame.disparity.std() > 2                                  # things in front of it
    # Things' centres reach a quarter of the width; a surface nearer than its centre goes somewhat beyond.
    assert frame.disparity.max() < 2 * MAX_DISPARITY_WIDTHS * WIDTH

    def matching(disparity: np.ndarray) -> float:
        x = np.arange(WIDTH, dtype=np.float32)[None, :] - disparity
        y = np.repeat(np.arange(HEIGHT, dtype=np.float32)[:, None], WIDTH, 1)
        warped = cv2.remap(frame.right.astype(np.float32), x, y, cv2.INTER_LINEAR)
        error = np.abs(warped - frame.left.astype(np.float32)).mean(-1)
        return float((error[x >= 0] < 10).mean())

    # Occluded pixels, shading and sensor noise aside, the truth lines the views up, and it does so better
    # than the truth 3 px off or 5 % too large or small. Measured on this scene: 0.82 of the pixels within
    # 10 grey levels, 0.72 at 3 px off, 0.77 and 0.78 at 5 % too large and too small.
    truth = matching(frame.disparity)
    assert truth > 0.75 and truth - matching(frame.disparity + 3.0) > 0.05
    assert truth - max(matching(frame.disparity * 1.05), matching(frame.disparity * 0.95)) > 0.025


def test_mix_shares_are_parsed_and_spread_evenly():
    assert parse_mix('things:0.7,weeds:0.3') == pytest.approx(0.7) and parse_mix('weeds:1') == 0.0
    for bad in ('things:0.7', 'stones:0.5,weeds:0.5', 'things:x,weeds:1'):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_mix(bad)
    assert sum(is_things_scene(k, 0.7) for k in range(100)) == 70
    assert [is_things_scene(k, 0.5) for k in range(4)] == [False, True, False, True]


def test_sim_stereo_mix_writes_both_kinds_in_the_export_layout(tmp_path):
    sim_main(['stereo', '--scenes', '4', '--out', str(tmp_path), '--scale', '0.15', '--mix', 'things:0.5,weeds:0.5',
              '--workers', '2'])
    names = sorted(p.name for p in tmp_path.rglob('*_left.png'))
    assert names == ['scene00000_f00_left.png', 'scene00002_f00_left.png', 'things00001_f00_left.png',
                     'things00003_f00_left.png']
    for left in tmp_path.rglob('things*_left.png'):
        disparity = np.load(str(left).replace('_left.png', '_disparity.npy'))
        right = cv2.imread(str(left).replace('_left.png', '_right.png'))
        assert cv2.imread(str(left)).shape == right.shape == (120, 192, 3) and disparity.shape == (120, 192)
        assert disparity.dtype == np.float32 and disparity.min() > 0     # 0 would be unknown: none here
    # Rendered by two processes, the same pairs as by one.
    for left in tmp_path.rglob('things*_left.png'):
        index = int(left.name[len('things'):].split('_')[0])
        frame = render_things(things_scene_seed(index), 192, 120)
        assert np.array_equal(cv2.imread(str(left))[..., ::-1], frame.left)
