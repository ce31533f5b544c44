"""The field bed: reproducible from its seed, weeds at their density, crops on their rows, true footprint radii.

And its frames: they draw only the tiles in view, yet every plant there; the switching weed comes in on time.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from weed_sim.camera import StereoCamera
from weed_sim.field import capture, field_trial_entropy, generate_bed, MIN_BASE_SPACING_M
from weed_sim.ground_truth import frame_truth
from weed_sim.imaging import Sensor
from weed_sim.render import StereoRenderer
from weed_sim.scene import pixel_to_ground

CAMERA = StereoCamera().scaled(0.25)   # 320x200: quick renders
NOISELESS = Sensor(noise=False)


@pytest.fixture(scope='module')
def renderer():
    return StereoRenderer(CAMERA)


@pytest.fixture(scope='module')
def long_bed():
    """30 s at 0.1 m/s: 3 m of bed upstream of the view."""
    return generate_bed(field_trial_entropy(5), CAMERA, speed_m_s=0.1, duration_s=30.0)


def _layout(bed):
    return [(p.instance, p.class_id, tuple(p.reference_world), p.radius_m) for p in bed.plants]


def _in_image(bed, plant, offset_x: float) -> bool:
    base = CAMERA.to_left_optical((plant.reference_world + (offset_x, 0.0, 0.0))[None])[0]
    u, v = CAMERA.stereo.project(base)
    return 0 <= u < CAMERA.stereo.width and 0 <= v < CAMERA.stereo.height


def test_the_same_seed_gives_the_same_bed():
    first, again = (generate_bed(21, CAMERA, speed_m_s=0.05, duration_s=10.0) for _ in range(2))
    assert _layout(first) == _layout(again)
    assert all(np.array_equal(a.vertices, b.vertices) and np.array_equal(a.indices, b.indices)
               for a, b in zip(first.tiles, again.tiles, strict=True))
    assert first.texture_seed == again.texture_seed
    other = generate_bed(22, CAMERA, speed_m_s=0.05, duration_s=10.0)
    assert _layout(other) != _layout(first)


def test_the_bed_is_as_long_as_the_run_and_as_wide_as_the_view(long_bed):
    view_x0, view_x1, view_y0, view_y1 = CAMERA.ground_footprint()
    ground = long_bed.ground
    assert (ground.x0, ground.x1) == pytest.approx((view_x0 - 3.0, view_x1))
    assert (ground.y0, ground.y1) == pytest.approx((view_y0, view_y1))
    assert len(long_bed.tiles) > 3


def test_weeds_come_at_their_density(long_bed):
    ground = long_bed.ground
    expected = 20.0 * (ground.x1 - ground.x0) * (ground.y1 - ground.y0)
    weeds = [p for p in long_bed.plants if p.is_weed]
    assert abs(len(weeds) - expected) < 4 * math.sqrt(expected)   # a Poisson count
    assert {p.class_id for p in weeds} == set(range(6))
    bases = np.array([p.reference_world[:2] for p in long_bed.plants])
    for weed in weeds:
        distances = np.hypot(*(bases - weed.reference_world[:2]).T)
        assert np.sort(distances)[1] >= MIN_BASE_SPACING_M
    # Uniform along the bed: each half holds about half of them.
    upstream = sum(p.reference_world[0] < (ground.x0 + ground.x1) / 2 for p in weeds)
    assert abs(upstream - len(weeds) / 2) < 3 * math.sqrt(len(weeds) / 4)


def test_crops_lie_on_their_rows(long_bed):
    centre = pixel_to_ground(CAMERA, CAMERA.stereo.width / 2, CAMERA.stereo.height / 2)[1]
    rows = np.array([centre - 0.075, centre + 0.075])
    crops = [p for p in long_bed.plants if not p.is_weed]
    ys = np.array([p.reference_world[1] for p in crops])
    row_of = np.argmin(np.abs(ys[:, None] - rows[None]), axis=1)
    assert np.abs(ys - rows[row_of]).max() < 0.015
    for row in range(2):
        xs = np.sort([p.reference_world[0] for p, r in zip(crops, row_of) if r == row])
        gaps = np.diff(xs)
        assert np.median(gaps) == pytest.approx(0.10, rel=0.1)
        assert gaps.max() < 0.125 and xs[0] - long_bed.ground.x0 < 0.1 and long_bed.ground.x1 - xs[-1] < 0.125


def test_a_footprint_radius_covers_the_plant(long_bed, renderer):
    radii = np.array([p.radius_m for p in long_bed.plants])
    assert (radii > 0.005).all() and (radii < 0.15).all()
    frame = capture(long_bed, renderer, 0.0, sensor=NOISELESS)
    width, height = CAMERA.stereo.width, CAMERA.stereo.height
    crops = [p for p in frame.truth.plants   # whole in the image: not cut by its border
             if not p.is_weed and p.box[0] > 0 and p.box[1] > 0 and p.box[2] < width and p.box[3] < height]
    assert len(crops) >= 3
    rotation, origin = CAMERA.rotation_world_from_camera(), CAMERA.position()
    for crop in crops:
        x0, y0, x1, y1 = crop.box
        rows, cols = np.nonzero(frame.truth.mask(crop.instance)[y0:y1, x0:x1])
        points = CAMERA.stereo.back_project(cols + x0, rows + y0, frame.truth.depth[rows + y0, cols + x0])
        world = points @ rotation.T + origin
        base = long_bed.plants[crop.instance].reference_world
        reach = np.hypot(world[:, 0] - base[0], world[:, 1] - base[1])
        radius = long_bed.plants[crop.instance].radius_m
        assert reach.max() <= radius + 0.001   # a millimetre: pixels are about 1.6 mm across here
        assert reach.max() > 0.5 * radius


def test_a_frame_draws_the_tiles_in_view_and_every_plant_there(long_bed, renderer):
    every_tile = tuple(range(len(long_bed.tiles)))
    for elapsed in (0.0, 11.3, 29.9):
        offset_x = long_bed.offset_at(elapsed)
        offset = (offset_x, 0.0, 0.0)
        scene = long_bed.visible_scene(offset_x)
        tiled = renderer.render(scene, camera=CAMERA, offset=offset)
        truth = frame_truth(scene, CAMERA, tiled, offset=offset)
        in_view = {p.instance for p in long_bed.plants if _in_image(long_bed, p, offset_x)}
        assert in_view and in_view <= {p.instance for p in scene.plants}
        seen = {p.instance for p in truth.plants}
        assert len(in_view & seen) >= 0.9 * len(in_view)   # a seedling under a big weed's leaves may hide
        # The whole bed drawn at the same offset shows the same plants, pixel for pixel.
        whole = long_bed.scene(every_tile, offset_x)
        everything = renderer.render(whole, camera=CAMERA, offset=offset)
        assert {p.instance for p in frame_truth(whole, CAMERA, everything, offset=offset).plants} == seen
        assert (everything.left.instance == tiled.left.instance).mean() > 0.999
        assert np.abs(everything.left.depth - tiled.left.depth).max() < 1e-5


def test_a_longer_bed_costs_no_more_triangles_a_frame(long_bed):
    short = generate_bed(field_trial_entropy(5), CAMERA, speed_m_s=0.1, duration_s=7.0)
    per_frame = {
        name: max(bed.visible_scene(bed.offset_at(t)).triangle_count for t in np.linspace(0, bed.duration_s, 9))
        for name, bed in (('short', short), ('long', long_bed))}
    assert per_frame['long'] < 1.3 * per_frame['short']
    whole = sum(len(tile.indices) for tile in long_bed.tiles)
    assert whole > 2 * per_frame['long']


def test_the_switching_weed_appears_at_its_time(renderer):
    bed = generate_bed(field_trial_entropy(9), CAMERA, speed_m_s=0.05, duration_s=6.0, switch_after_s=3.0)
    late = [p for p in bed.plants if p.appears_after_s is not None]
    assert len(late) == 1 and late[0].is_weed and late[0].appears_after_s == 3.0
    assert bed.hidden_at(2.95) == (late[0].instance,) and bed.hidden_at(3.0) == ()
    before, after = (capture(bed, renderer, t, sensor=NOISELESS) for t in (2.9, 3.1))
    assert late[0].instance not in {p.instance for p in before.truth.plants}
    assert late[0].instance not in np.unique(before.truth.instance)
    shown = [p for p in after.truth.plants if p.instance == late[0].instance]
    assert shown and shown[0].reference_pixel[0] < CAMERA.stereo.width / 2   # upstream: it crosses the view next


def test_the_soil_moves_with_the_bed(renderer):
    bed = generate_bed(field_trial_entropy(2), CAMERA, speed_m_s=0.02, duration_s=2.0, weeds_per_m2=0.0, crop_rows=0)
    first, second = (capture(bed, renderer, t, sensor=NOISELESS) for t in (0.0, 1.0))
    grey = [frame.left.astype(float).mean(axis=2) for frame in (first, second)]
    width = CAMERA.stereo.width

    def difference(shift: int) -> float:   # the second image against the first moved `shift` pixels right
        soil = (first.truth.instance[:, :width - shift] == -1) & (second.truth.instance[:, shift:] == -1)
        return float(np.abs(grey[0][:, :width - shift] - grey[1][:, shift:])[soil].mean())

    moved = int(round(0.02 * CAMERA.stereo.fx / CAMERA.height_m))   # 2 cm at the ground's depth
    assert min(difference(k) for k in (moved - 1, moved, moved + 1)) < 0.5 * difference(0)
