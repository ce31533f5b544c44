"""A frame through the Localizer: one target per plant, crops apart from weeds, each tracked."""
from __future__ import annotations

import numpy as np
import pytest

from localizer.hand_eye import HandEye
from localizer.localize import Detection, Localizer
from localizer.merge import MergeOptions
from localizer.target_depth import DepthOptions
from weed_common.classes import CROP_LABEL
from weed_common.stereo import RectifiedStereo

CAMERA = RectifiedStereo(width=320, height=200, fx=190.0, fy=190.0, cx=159.5, cy=99.5, baseline_m=0.02)
GROUND_M = 0.30
PERIOD_NS = 100_000_000
WEED_CENTRE, CROP_CENTRE = (90.0, 100.0), (220.0, 100.0)   # pixel centres of the two plants' discs


def hand_eye() -> HandEye:
    matrix = np.eye(4)
    matrix[:3, 3] = [0.04, 0.0, -0.01]
    return HandEye(matrix)


def frame(shift_px: float = 0.0) -> np.ndarray:
    """Disparity of flat ground at GROUND_M with two 30 mm-high plant discs of radius 12 px, moved by shift_px in u."""
    depth = np.full((CAMERA.height, CAMERA.width), GROUND_M)
    v, u = np.mgrid[0:CAMERA.height, 0:CAMERA.width]
    for cu, cv in (WEED_CENTRE, CROP_CENTRE):
        depth[(u - cu - shift_px) ** 2 + (v - cv) ** 2 <= 12 ** 2] = GROUND_M - 0.03
    return CAMERA.disparity_from_depth(depth).astype(np.float32)


def plant_detections(shift_px: float = 0.0) -> list[Detection]:
    """Per plant two boxes: the weed boxed as two classes, the crop also boxed (higher) as a weed."""
    def box(centre, grow=0.0):
        u, v = centre[0] + shift_px + 0.5, centre[1] + 0.5   # edge coordinates
        return (u - 16 - grow, v - 16 - grow, u + 16 + grow, v + 16 + grow)

    def base(centre):
        return (centre[0] + shift_px + 3.5, centre[1] + 2.5)   # off the disc's centre, under its leaves

    return [Detection(0, 'crabgrass', 0.6, box(WEED_CENTRE, 2), base(WEED_CENTRE), 0.2),
            Detection(3, 'purslane', 0.8, box(WEED_CENTRE), base(WEED_CENTRE), 0.9),
            Detection(1, 'barnyard_grass', 0.95, box(CROP_CENTRE, 3), base(CROP_CENTRE), 0.9),
            Detection(6, CROP_LABEL, 0.5, box(CROP_CENTRE), base(CROP_CENTRE), 0.9)]


def ground_under(base) -> np.ndarray:
    return CAMERA.ray(base[0] - 0.5, base[1] - 0.5) * GROUND_M


def test_one_target_per_plant_and_the_crop_apart():
    localizer = Localizer(hand_eye())
    detections = plant_detections()
    result = localizer.process(0, frame(), CAMERA, detections)
    assert [t.detection for t in result.targets] == [detections[1]]   # the higher-scoring of the weed's boxes
    assert [c.detection for c in result.crops] == [detections[3]]     # never a weed, though a weed box scored higher
    assert set(result.merged) == {detections[0], detections[2]} and result.unmeasured == []
    for plant in (*result.targets, *result.crops):
        # Located alike: the keypoint's ground point, in both frames, with the plant's depth and footprint.
        assert plant.depth.method == 'keypoint'
        np.testing.assert_allclose(plant.position_camera, ground_under(plant.detection.base), atol=1e-6)
        np.testing.assert_allclose(plant.position_laser, plant.position_camera + [0.04, 0.0, -0.01], atol=1e-12)
        assert plant.depth.depth_m == pytest.approx(GROUND_M - 0.03, abs=1e-4)
        # The footprint reaches the farthest leaf of the disc (dropped onto the ground), plus the pad.
        centre = WEED_CENTRE if plant.detection.label != CROP_LABEL else CROP_CENTRE
        v, u = np.mgrid[0:CAMERA.height, 0:CAMERA.width]
        disc = (u - centre[0]) ** 2 + (v - centre[1]) ** 2 <= 12 ** 2
        leaves = CAMERA.back_project(u[disc], v[disc], np.full(disc.sum(), GROUND_M - 0.03))
        farthest = np.hypot(*(leaves[:, :2] - plant.position_camera[:2]).T).max()
        assert plant.depth.radius_m == pytest.approx(farthest + DepthOptions().footprint_pad_m, abs=1e-6)


def test_crops_and_weeds_are_tracked_apart_with_ids_and_velocities():
    localizer = Localizer(hand_eye())
    first = localizer.process(0, frame(), CAMERA, plant_detections())
    second = localizer.process(PERIOD_NS, frame(2.0), CAMERA, plant_detections(2.0))
    # Each has its own tracker: ids count from 1 in both lists.
    assert [t.track_id for t in first.targets] == [t.track_id for t in second.targets] == [1]
    assert [c.track_id for c in first.crops] == [c.track_id for c in second.crops] == [1]
    assert len(localizer.tracker.tracks) == len(localizer.crop_tracker.tracks) == 1
    speed = 2.0 * GROUND_M / CAMERA.fx / (PERIOD_NS / 1e9)   # 2 px a frame on the ground
    for plant in (*second.targets, *second.crops):
        np.testing.assert_allclose(plant.velocity_laser, [speed, 0.0, 0.0], atol=1e-6)


def test_merging_follows_its_options():
    detections = plant_detections()
    # Each plant's smaller box lies inside its larger one: merged by cover even at a threshold of 0.99.
    nested = Localizer(hand_eye(), merge_options=MergeOptions(iou=0.99, cover=0.99))
    result = nested.process(0, frame(), CAMERA, detections)
    assert len(result.targets) == 1 and len(result.crops) == 1
    # The larger boxes moved 5 px right stick out of the smaller: at thresholds of 1 nothing merges, and the
    # weed box drawn over the crop becomes a weed target beside it (what merging prevents).
    moved = [Detection(d.class_id, d.label, d.score, (d.box[0] + 5, d.box[1], d.box[2] + 5, d.box[3]), d.base,
                       d.base_confidence) if i % 2 == 0 else d for i, d in enumerate(detections)]
    result = Localizer(hand_eye(), merge_options=MergeOptions(iou=1.0, cover=1.0)).process(0, frame(), CAMERA, moved)
    assert sorted(t.detection.label for t in result.targets) == ['barnyard_grass', 'crabgrass', 'purslane']
    assert [c.detection.label for c in result.crops] == [CROP_LABEL] and result.merged == []


def test_a_plant_without_depth_is_unmeasured_whatever_it_is():
    localizer = Localizer(hand_eye())
    crop = Detection(6, CROP_LABEL, 0.9, (10.0, 10.0, 30.0, 30.0))
    result = localizer.process(0, np.full((CAMERA.height, CAMERA.width), np.nan, np.float32), CAMERA, [crop])
    assert result.unmeasured == [crop] and result.crops == [] and result.targets == []


def test_a_weed_cut_by_the_border_without_a_confident_base_is_held_back():
    # The weed disc at u = 90 px boxed so that its box reaches the left edge: its base may be outside the image.
    cut = (0.0, 84.5, 107.0, 117.0)
    localizer = Localizer(hand_eye())
    held = localizer.process(0, frame(), CAMERA, [Detection(0, 'crabgrass', 0.8, cut)])
    assert held.targets == [] and held.partial == [Detection(0, 'crabgrass', 0.8, cut)]
    # With a confident keypoint its base is known: a target. A crop cut by the border still counts as a crop.
    keypoint = localizer.process(PERIOD_NS, frame(), CAMERA, [Detection(0, 'crabgrass', 0.8, cut, (93.5, 102.5), 0.9)])
    assert len(keypoint.targets) == 1 and keypoint.partial == []
    crop = localizer.process(2 * PERIOD_NS, frame(), CAMERA, [Detection(6, CROP_LABEL, 0.8, cut)])
    assert len(crop.crops) == 1 and crop.partial == []


def test_crops_move_with_the_weeds_velocity_when_their_own_track_is_wrong():
    # In a crop row a crop's track may continue on its neighbour; the weeds, scattered, give the bed's motion.
    localizer = Localizer(hand_eye())
    localizer.process(0, frame(), CAMERA, plant_detections())
    weed_moved, crop_aliased = plant_detections(2.0)[:2], plant_detections(-2.0)[2:]
    second = localizer.process(PERIOD_NS, frame(2.0), CAMERA, weed_moved + crop_aliased)
    speed = 2.0 * GROUND_M / CAMERA.fx / (PERIOD_NS / 1e9)
    assert localizer.crop_tracker.tracks[0].velocity[0] == pytest.approx(-speed, rel=0.05)   # its own: wrong
    np.testing.assert_allclose(second.crops[0].velocity_laser, second.targets[0].velocity_laser)
    np.testing.assert_allclose(second.crops[0].velocity_laser, [speed, 0.0, 0.0], atol=1e-6)


def test_by_default_every_weed_carries_the_beds_velocity_not_its_own_tracks():
    # Three weeds on flat ground, located by their base keypoints; between two frames the bed moves 2 px,
    # but the third weed's measurement comes 2 px the other way (a noisy aim point).
    ground = np.full((CAMERA.height, CAMERA.width), CAMERA.disparity_from_depth(GROUND_M), np.float32)

    def weeds(*shifts_px):
        return [Detection(0, 'crabgrass', 0.8, (u + s - 16, 84.0, u + s + 16, 116.0), (u + s, 100.0), 0.9)
                for u, s in zip((60.0, 160.0, 260.0), shifts_px)]

    localizer = Localizer(hand_eye())
    localizer.process(0, ground, CAMERA, weeds(0.0, 0.0, 0.0))
    second = localizer.process(PERIOD_NS, ground, CAMERA, weeds(2.0, 2.0, -2.0))
    speed = 2.0 * GROUND_M / CAMERA.fx / (PERIOD_NS / 1e9)
    assert localizer.tracker.tracks[2].velocity[0] == pytest.approx(-speed, rel=1e-3)   # its own: wrong
    for target in second.targets:
        np.testing.assert_allclose(target.velocity_laser, [speed, 0.0, 0.0], atol=1e-6)
