"""The field trial's judge and bed map on synthesised truth and shots, with the simulator's camera and laser unit."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from laser_driver.controller import DEFAULTS, Target, TargetFrame
from weed_eval.field_judge import (BedPlant, DEAD_WEED, IN_CROP_ZONE, judge, JudgeSettings, missed_because,
                                   NEVER_A_TARGET, NOT_SHOT, NOT_TRACKED, plants_from_truth, SeenTargets, Shot,
                                   SHOT_NOT_KILLED, shots_from_beam, SOIL, TRIAL_END, TrialGeometry)
from weed_eval.field_map import plot_bed_map
from weed_sim.camera import StereoCamera

S = 1_000_000_000   # ns per second
CAMERA = StereoCamera()
STATIC = TrialGeometry(CAMERA)
MOVING = TrialGeometry(CAMERA, speed_m_s=0.05)
SPAN = (0, 10 * S)
SETTINGS = JudgeSettings()


def plant(instance: int, x: float, y: float, *, is_weed: bool = True, radius_m: float = 0.01,
          first_seen_ns: int = 0) -> BedPlant:
    """A plant whose base lies on the ground at world (x, y) at the trial's start."""
    position = CAMERA.to_left_optical(np.array([[x, y, 0.0]]))[0]
    return BedPlant(instance, 'weed' if is_weed else 'crop', is_weed, radius_m, position, 0, first_seen_ns)


def aimed(geometry: TrialGeometry, target: BedPlant, on_ns: int, duration_s: float = 0.2, *, at_ns: int | None = None,
          offset_world=(0.0, 0.0, 0.0)) -> Shot:
    """A shot at the target's base where it is at `at_ns` (the shot's middle unless given), moved by a world offset."""
    at_ns = on_ns + round(duration_s * S / 2) if at_ns is None else at_ns
    point = geometry.base_at(target, at_ns) + CAMERA.rotation_world_from_camera().T @ np.asarray(offset_world)
    return Shot(on_ns, on_ns + round(duration_s * S), *geometry.unit.angles_towards(point))


def test_a_shot_aimed_at_the_base_kills_the_weed_once_it_has_its_dose():
    weed = plant(0, 0.02, -0.03)
    verdict = judge([weed], [aimed(STATIC, weed, S)], STATIC, SPAN, target_frames=[(int(0.7 * S), int(0.8 * S))])
    (fate,), (shot,) = verdict.plants, verdict.shots
    assert fate.killed and fate.killed_at_ns == pytest.approx(S + SETTINGS.kill_dose_s * S, abs=1000)
    assert fate.dose_s == pytest.approx(0.2)
    assert shot.served == 0 and shot.miss_mm < 1e-6 and shot.wasted == ''
    assert shot.latency_ms == pytest.approx(300.0)
    assert fate.first_shot == 0 and fate.first_shot_hit and fate.response_ms == pytest.approx(1000.0)
    summary = verdict.summary()
    assert (summary['weeds'], summary['killed'], summary['shots'], summary['wasted_shots']) == (1, 1, 1, 0)
    assert summary['weeds_per_min'] == pytest.approx(6.0)


def swept(geometry: TrialGeometry, target: BedPlant, on_ns: int, duration_s: float = 0.2,
          offset_world=(0.0, 0.0, 0.0)) -> Shot:
    """A sweep from the target's base as the beam comes on to its base as it goes off, moved by a world offset."""
    off_ns = on_ns + round(duration_s * S)
    offset = CAMERA.rotation_world_from_camera().T @ np.asarray(offset_world)
    start, end = (np.array(geometry.unit.angles_towards(geometry.base_at(target, t) + offset)) for t in (on_ns, off_ns))
    return Shot(on_ns, off_ns, *start, 'duration', *((end - start) / duration_s))


@pytest.mark.parametrize('side_mm', [0.0, 3.0])
def test_at_100_mm_s_a_sweep_rides_on_the_base_where_a_fixed_beam_lets_it_slide_through(side_mm):
    bed = TrialGeometry(CAMERA, speed_m_s=0.1)
    weed = plant(0, 0.0, 0.01)
    side = (0.0, side_mm / 1000, 0.0)        # across the bed's motion
    fixed, sweep = aimed(bed, weed, S, offset_world=side), swept(bed, weed, S, offset_world=side)
    assert sweep.sweeping and not fixed.sweeping
    (on_fixed,), (on_sweep,) = (judge([weed], [shot], bed, SPAN).plants for shot in (fixed, sweep))
    # Held still, the beam has the base within 5 mm for 2 sqrt(5² - side²) mm of the bed's 100 mm/s.
    assert on_fixed.dose_s == pytest.approx(2 * math.sqrt(25 - side_mm ** 2) / 100, abs=1e-4)
    assert on_sweep.dose_s == pytest.approx(0.2, abs=1e-6) and on_sweep.killed
    if side_mm:
        assert not on_fixed.killed            # under the 100 ms dose: a fixed beam kills only right on the path
    verdict = judge([weed], [sweep], bed, SPAN)
    # Angles moving at constant rates bend the beam point's path a little off the base's straight one.
    assert verdict.shots[0].miss_mm == pytest.approx(side_mm, abs=0.1)


def test_a_shot_10_mm_off_misses_by_10_mm_and_doses_only_soil():
    weed = plant(0, -0.05, 0.04)
    verdict = judge([weed], [aimed(STATIC, weed, S, offset_world=(0.006, 0.008, 0.0))], STATIC, SPAN)
    (fate,), (shot,) = verdict.plants, verdict.shots
    assert not fate.killed and fate.dose_s == 0.0
    assert shot.miss_mm == pytest.approx(10.0, abs=0.5) and shot.wasted == SOIL
    # Table 12's criterion is 20 mm: this first shot counts as a pointing hit though it killed nothing.
    assert fate.first_shot_hit and verdict.summary()['first_shot_mean_mm'] == pytest.approx(10.0, abs=0.5)


def test_on_a_moving_bed_the_base_slides_through_the_kill_radius():
    weed = plant(0, 0.0, 0.0)
    radius, speed = SETTINGS.kill_radius_m, MOVING.speed_m_s
    at_start = judge([weed], [aimed(MOVING, weed, S, at_ns=S)], MOVING, SPAN)
    # The base starts under the beam and leaves the radius after r / v: less than the shot, no kill.
    assert radius / speed < 0.2
    assert at_start.plants[0].dose_s == pytest.approx(radius / speed, rel=1e-6)
    assert not at_start.plants[0].killed
    through_centre = judge([weed], [aimed(MOVING, weed, S)], MOVING, SPAN)
    fate = through_centre.plants[0]
    assert fate.dose_s == pytest.approx(2 * radius / speed, rel=1e-6)   # less than the shot's 0.2 s, enough to kill
    # Killed once it has had its dose: after entering the radius at the middle less r / v.
    entered_s = 0.1 - radius / speed
    assert fate.killed_at_ns == pytest.approx(S + (entered_s + SETTINGS.kill_dose_s) * S, abs=1000)
    assert through_centre.shots[0].miss_mm < 1e-6


def test_a_second_shot_on_a_killed_weed_is_wasted_on_a_dead_weed():
    weed = plant(0, 0.03, 0.0)
    verdict = judge([weed], [aimed(STATIC, weed, S), aimed(STATIC, weed, 2 * S)], STATIC, SPAN)
    first, second = verdict.shots
    assert first.wasted == '' and second.wasted == DEAD_WEED
    assert second.served is None and second.miss_mm is None   # no live weed left to serve
    assert verdict.summary()['wasted_shots'] == 1 and verdict.plants[0].first_shot == 0


def test_a_weed_is_not_dosed_before_it_appears():
    weed = plant(0, 0.0, 0.02, first_seen_ns=3 * S)
    verdict = judge([weed], [aimed(STATIC, weed, S), aimed(STATIC, weed, 4 * S)], STATIC, SPAN)
    assert [s.wasted for s in verdict.shots] == [SOIL, '']
    assert verdict.plants[0].response_ms == pytest.approx(1000.0)   # from its appearance to the second shot
    # Placed during a shot at it: dosed from then on, and the shot is not wasted.
    verdict = judge([weed], [aimed(STATIC, weed, 3 * S - S // 20)], STATIC, SPAN)
    assert verdict.plants[0].dose_s == pytest.approx(0.15) and verdict.shots[0].wasted == ''


def test_a_shot_within_a_crops_radius_and_margin_hits_it_and_one_just_outside_does_not():
    crop = plant(5, 0.0, 0.0, is_weed=False, radius_m=0.03)
    reach_m = crop.radius_m + SETTINGS.crop_margin_m
    shots = [aimed(STATIC, crop, S, offset_world=(reach_m - 0.001, 0.0, 0.0)),
             aimed(STATIC, crop, 2 * S, offset_world=(0.0, reach_m + 0.001, 0.0))]
    verdict = judge([crop], shots, STATIC, SPAN)
    inside, outside = verdict.shots
    assert inside.crops_hit == (5,) and outside.crops_hit == ()
    assert inside.crop_clearance_mm == pytest.approx(SETTINGS.crop_margin_m * 1000 - 1, abs=0.01)
    assert verdict.plants[0].hit_by == (0,)
    summary = verdict.summary()
    assert (summary['crops'], summary['crop_hits'], summary['crops_hit']) == (1, 1, 1)


def test_only_weeds_within_the_view_and_the_limits_long_enough_are_reachable():
    narrow = TrialGeometry(CAMERA, pan_limits=(-0.2, 0.2))
    # In reach, beyond the pan limit, off the image:
    weeds = [plant(0, 0.0, 0.0), plant(1, 0.15, 0.0), plant(2, 0.0, 0.2)]
    verdict = judge(weeds, [], narrow, SPAN)
    assert [w.reachable for w in verdict.plants] == [True, False, False]
    assert verdict.plants[0].reachable_s == pytest.approx(10.0)
    assert (verdict.summary()['weeds'], verdict.summary()['weeds_seen']) == (1, 3)
    # On the moving bed a weed comes within the pan limit when it reaches the limit's ray from the unit.
    weed = plant(0, -0.2, 0.0)
    limit_x = MOVING.unit.position_camera[0] + CAMERA.height_m * math.tan(MOVING.pan_limits[0])
    enters_s = (limit_x - -0.2) / MOVING.speed_m_s
    for end_s, reachable in ((2.0, False), (3.0, True)):
        fate = judge([weed], [], MOVING, (0, int(end_s * S))).plants[0]
        assert fate.reachable_s == pytest.approx(end_s - enters_s, abs=2 * SETTINGS.step_s)
        assert fate.reachable is reachable


def test_shots_from_beam_pairs_transitions_in_any_order_and_closes_the_last_at_the_end():
    events = [(500, True, 0.3, 0.1, '', 0.5, 0.0), (300, False, 0.1, 0.2, 'duration', 0, 0),
              (50, False, 0.0, 0.0, 'stop', 0, 0), (100, True, 0.1, 0.2, '', 0, 0), (300, True, -0.1, 0.0, '', 0, 0),
              (400, False, -0.1, 0.0, 'aim', 0, 0)]
    assert shots_from_beam(events, end_ns=900) == [
        Shot(100, 300, 0.1, 0.2, 'duration'), Shot(300, 400, -0.1, 0.0, 'aim'),
        Shot(500, 900, 0.3, 0.1, TRIAL_END, 0.5, 0.0)]


def test_plants_from_truth_keeps_each_plants_first_frame():
    frames = [(2 * S, [(3, 'crop', False, 0.04, (0.0, 0.01, 0.3)), (1, 'weed', True, 0.01, (0.1, 0.0, 0.3))]),
              (S, [(1, 'weed', True, 0.01, (0.05, 0.0, 0.3))])]
    weed, crop = plants_from_truth(frames)
    assert (weed.instance, weed.stamp_ns, weed.first_seen_ns, weed.is_weed) == (1, S, S, True)
    np.testing.assert_allclose(weed.position_camera, (0.05, 0.0, 0.3))
    assert (crop.instance, crop.first_seen_ns, crop.radius_m, crop.is_weed) == (3, 2 * S, 0.04, False)


def test_summary_has_the_headline_keys_first():
    summary = judge([plant(0, 0.0, 0.0)], [], STATIC, SPAN).summary()
    assert list(summary) == ['weeds', 'killed', 'crops', 'crop_hits', 'shots', 'wasted_shots', 'mean_miss_mm',
                             'weeds_per_min', 'latency_median_ms', 'weeds_seen', 'weeds_near_crops',
                             'killed_share', 'crops_hit',
                             'first_shot_hits_share', 'first_shot_mean_mm', 'first_shot_max_mm',
                             'response_median_ms', 'duration_s', 'missed_because']
    assert summary['mean_miss_mm'] is None and summary['duration_s'] == 10.0


def test_a_weed_inside_a_crops_no_fire_zone_is_not_reachable_but_counted_apart():
    crop = plant(0, 0.0, 0.0, is_weed=False, radius_m=0.03)
    inside, outside = plant(1, 0.045, 0.0), plant(2, 0.055, 0.0)   # the zone: 30 mm radius + 20 mm margin
    verdict = judge([crop, inside, outside], [], MOVING, SPAN)
    assert [(w.near_crop, w.reachable) for w in verdict.weeds] == [(True, False), (False, True)]
    assert verdict.summary()['weeds_near_crops'] == 1 and verdict.summary()['weeds'] == 1


def test_each_weed_not_killed_says_why_from_what_the_driver_got():
    places = [(-0.06, 0.02), (-0.02, -0.04), (0.02, 0.03), (0.06, -0.02), (0.0, 0.06)]
    weeds = [plant(k, x, y) for k, (x, y) in enumerate(places)]
    shot_off, never, under_crop, not_shot, killed = weeds
    shots = [aimed(STATIC, shot_off, S, offset_world=(0.008, 0.0, 0.0)), aimed(STATIC, killed, 2 * S)]
    verdict = judge(weeds, shots, STATIC, SPAN)

    def target(track_id: int, laser_position, radius: float = 0.0) -> Target:
        return Target(track_id, 0.9, np.asarray(laser_position, float), np.zeros(3), radius=radius)

    def aim(weed: BedPlant) -> np.ndarray:   # the localizer's aim point: 3 mm off the base
        return STATIC.base_at(weed, S // 2) + np.array([0.003, 0.0, 0.0])

    # In the laser frame the crop the frame reports lies 10 mm from the target under it (a 30 mm radius):
    # inside its footprint; the other target is half a metre from it.
    frame = TargetFrame(S // 2, (target(1, [0.0, 0.0, 0.3]), target(2, [0.5, 0.0, 0.3])),
                        crops=(target(9, [0.01, 0.0, 0.3], radius=0.03),))
    # Frames with the same targets: one track held each for the driver's sightings.
    seen = [SeenTargets(frame, (aim(under_crop), aim(not_shot)))] * DEFAULTS.min_sightings
    assert missed_because(verdict, STATIC, seen) == {0: SHOT_NOT_KILLED, 1: NEVER_A_TARGET, 2: IN_CROP_ZONE,
                                                     3: NOT_SHOT}
    judged = judge(weeds, shots, STATIC, SPAN, seen=seen)
    assert [w.missed_because for w in judged.weeds] == [SHOT_NOT_KILLED, NEVER_A_TARGET, IN_CROP_ZONE, NOT_SHOT, '']
    assert judged.summary()['missed_because'] == {SHOT_NOT_KILLED: 1, NEVER_A_TARGET: 1, IN_CROP_ZONE: 1,
                                                  NOT_TRACKED: 0, NOT_SHOT: 1}
    # A new track id in each frame: never the sightings in a row the driver waits for.
    renamed = TargetFrame(frame.stamp_ns, (frame.targets[0], target(3, [0.5, 0.0, 0.3])), frame.crops)
    assert missed_because(verdict, STATIC, [seen[0], SeenTargets(renamed, seen[0].targets_camera)])[3] == NOT_TRACKED
    # A target 60 mm from a weed's base (beyond the serve radius) is not that weed's.
    far = [SeenTargets(frame, (aim(under_crop) + np.array([0.06, 0.0, 0.0]), aim(not_shot)))] * 2
    assert missed_because(verdict, STATIC, far)[2] == NEVER_A_TARGET


def test_the_bed_map_writes_a_png(tmp_path):
    killed, missed, crop = plant(0, -0.05, 0.02), plant(1, 0.08, -0.04), plant(2, 0.02, 0.05, is_weed=False)
    plants = [killed, missed, crop, plant(3, 0.0, 0.3)]
    shots = [aimed(MOVING, killed, S), aimed(MOVING, crop, 2 * S)]
    verdict = judge(plants, shots, MOVING, (0, 4 * S))
    assert [p.killed for p in verdict.plants if p.plant.is_weed] == [True, False, False]
    path = tmp_path / 'bed.png'
    plot_bed_map(verdict, MOVING, path)
    assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert verdict.shots[1].crops_hit == (2,)
    record = json.loads(json.dumps(verdict.as_dict()))
    assert record['plants'][0]['killed_at_ns'] == verdict.plants[0].killed_at_ns
