"""The crops' no-fire zone on a fake clock: the beam never comes within `crop_margin_m` of a crop's extent."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from laser_driver.controller import (Aim, ControllerSettings, crop_clearance_m, DEFAULTS, Fire, ShotController,
                                     Target, TargetFrame)
from laser_driver.device import DeviceStatus
from laser_driver.geometry import PanTiltGeometry
from laser_driver.node import controller_settings, PARAMETERS, target_frame
from laser_driver.protocol import FaultCode
from weed_common.testing import FakeClock
from weed_msgs.msg import WeedTarget, WeedTargetArray

SLEW_RATE = 3.0                     # rad/s
GEOMETRY = PanTiltGeometry(pan_limits=(-0.6, 0.6), tilt_limits=(-0.6, 0.6))
WEEDS = {7: (0.05, -0.02, 0.30), 9: (-0.04, 0.03, 0.32)}   # track id: aim point in the laser frame, m
SKIPPED = 'targets skipped near a crop'


def status(*, moving: bool = False, angles: tuple[float, float] = (0.0, 0.0)) -> DeviceStatus:
    return DeviceStatus(armed=True, firing=False, moving=moving, interlock_closed=True, estop=False,
                        pan=angles[0], tilt=angles[1], fault_code=FaultCode.NONE, fault_text='')


def crop(track_id: int, offset: tuple[float, float, float], radius: float, *, near: int = 7,
         velocity=(0.0, 0.0, 0.0)) -> Target:
    """A crop `offset` (m) from weed `near`'s aim point, seen in the same frame."""
    return Target(track_id, 0.9, np.add(WEEDS[near], offset), np.array(velocity, float), label='lettuce',
                  radius=radius)


def frame(clock: FakeClock, ids=tuple(WEEDS), crops: tuple[Target, ...] = ()) -> TargetFrame:
    return TargetFrame(clock(), tuple(Target(i, 0.8, np.array(WEEDS[i]), np.zeros(3)) for i in ids), crops)


def armed_controller(clock: FakeClock, **settings) -> ShotController:
    """A controller connected to a unit with GEOMETRY and SLEW_RATE, and armed.

    Its targets are shot from their first frame (min_sightings 1) unless `settings` say otherwise: these
    tests hand it one frame at a time; the sightings rule has its own test.
    """
    controller = ShotController(dataclasses.replace(DEFAULTS, **{'min_sightings': 1, **settings}), clock=clock)
    controller.connected(GEOMETRY, SLEW_RATE)
    assert controller.may_arm(status())
    controller.armed()
    return controller


def run(controller: ShotController, clock: FakeClock, frames, steps: int = 20) -> list:
    """Steps `steps` control periods, a new frame (`frames()`) each, the axes settling one period after an aim.

    The decisions, None left out.
    """
    decisions, pointing, settled_at = [], (0.0, 0.0), None
    for _ in range(steps):
        controller.receive(frames())
        moving = settled_at is not None and clock() < settled_at
        decision = controller.step(status(moving=moving, angles=pointing))
        if isinstance(decision, Aim):
            pointing, settled_at = decision.angles, clock() + int(0.1e9)
        if decision is not None:
            decisions.append(decision)
        clock.advance(0.1)
    return decisions


def fired_at(decisions) -> list[int]:
    return [d.track_id for d in decisions if isinstance(d, Fire)]


def test_a_weed_far_from_a_crop_is_shot():
    clock = FakeClock()
    controller = armed_controller(clock)
    lettuce = crop(101, (-0.10, 0.0, 0.0), radius=0.04)        # 60 mm clear of its edge
    decisions = run(controller, clock, lambda: frame(clock, [7], (lettuce,)))
    assert fired_at(decisions) == [7]
    assert controller.report.counts[SKIPPED] == 0


def test_a_weed_within_the_margin_of_a_crop_is_never_fired_at_and_counted_once():
    clock = FakeClock()
    controller = armed_controller(clock, crop_margin_m=0.02)
    lettuce = crop(101, (0.03, 0.0, 0.0), radius=0.015)        # 15 mm from its edge
    decisions = run(controller, clock, lambda: frame(clock, crops=(lettuce,)))
    assert fired_at(decisions) == [9]                          # the other weed is shot
    assert all(d.track_id != 7 for d in decisions)             # 7 is not even aimed at
    assert controller.report.counts[SKIPPED] == 1              # skipped on every frame, counted once
    assert controller.report.values['last skipped near a crop'] == (
        'target 7: the beam would come 15 mm from the edge of crop 101, under the margin of 20 mm')
    # Not marked shot: once the crop is clear of it (here: out of the frames for crop_memory_s), 7 is shot.
    assert fired_at(run(controller, clock, lambda: frame(clock), steps=30)) == [7]
    assert controller.report.counts[SKIPPED] == 1


def test_a_crop_missing_from_the_newest_frames_still_blocks_for_crop_memory_s():
    clock = FakeClock()
    controller = armed_controller(clock, crop_margin_m=0.02, crop_memory_s=1.0)
    lettuce = crop(101, (0.03, 0.0, 0.0), radius=0.015)        # 15 mm from weed 7's edge
    controller.receive(frame(clock, [], (lettuce,)))           # seen once, then missed by the detector
    clock.advance(0.5)
    assert 7 not in fired_at(run(controller, clock, lambda: frame(clock, [7]), steps=4))   # 0.5-0.8 s after
    clock.advance(0.3)
    assert fired_at(run(controller, clock, lambda: frame(clock, [7]), steps=10)) == [7]    # forgotten after 1 s


@pytest.mark.parametrize('towards, shot', [(+1, False), (-1, True)])
def test_a_crop_that_will_pass_under_the_beam_during_the_dwell_blocks_the_shot(towards, shot):
    clock = FakeClock()
    controller = armed_controller(clock, dwell_s=0.5, crop_margin_m=0.02)
    # The weed stands still; the crop, 80 mm behind it, moves at 0.2 m/s. Aimed now, the shot runs from
    # about 0.155 s (slew 0.055 s, one step to see the axes settled) to 0.655 s from now: the crop is then
    # 49 mm behind and 51 mm past the aim point, clear of it by more than radius and margin at both
    # ends, but it passes right under the beam in between. Moving away, it never comes near.
    lettuce = crop(101, (-0.08, 0.0, 0.0), radius=0.01, velocity=(towards * 0.2, 0.0, 0.0))
    seen = frame(clock, [7], (lettuce,))
    controller.receive(seen)
    decision = controller.step(status())
    assert isinstance(decision, Aim) == shot
    assert controller.report.counts[SKIPPED] == (0 if shot else 1)
    for at_s in (0.155, 0.655):                                # clear at the shot's start and end
        clearance, _ = crop_clearance_m(np.array(WEEDS[7]), seen.crops, seen.stamp_ns, clock() + int(at_s * 1e9),
                                        clock() + int(at_s * 1e9))
        assert clearance > 0.02


@pytest.mark.parametrize('offset, shot', [(0.01, False), (0.025, True)])
def test_margin_zero_still_refuses_a_point_inside_the_crop_radius(offset, shot):
    clock = FakeClock()
    controller = armed_controller(clock, crop_margin_m=0.0)
    lettuce = crop(101, (offset, 0.0, 0.0), radius=0.02)       # 10 mm inside its edge, or 5 mm outside
    decisions = run(controller, clock, lambda: frame(clock, [7], (lettuce,)))
    assert fired_at(decisions) == ([7] if shot else [])
    assert controller.report.counts[SKIPPED] == (0 if shot else 1)


def test_crops_that_arrive_after_the_aim_are_checked_again_before_firing():
    clock = FakeClock()
    controller = armed_controller(clock)
    controller.receive(frame(clock, [7]))
    aim = controller.step(status())
    assert isinstance(aim, Aim) and aim.track_id == 7
    clock.advance(0.1)
    controller.receive(frame(clock, [7], (crop(101, (0.01, 0.0, 0.0), radius=0.02),)))   # a crop over it now
    assert controller.step(status(angles=aim.angles)) is None   # settled, but not fired: the plan is given up
    assert controller.aiming_at is None
    assert controller.report.counts[SKIPPED] == 1
    clock.advance(0.1)
    # Not marked shot: fired at once the crop has been gone for crop_memory_s.
    assert fired_at(run(controller, clock, lambda: frame(clock, [7]), steps=30)) == [7]


def test_a_slow_settle_is_checked_again_against_a_moving_crop_before_firing():
    clock = FakeClock()
    controller = armed_controller(clock, dwell_s=0.2, crop_margin_m=0.02)
    # The crop, 120 mm behind the weed at 0.2 m/s, is still 49 mm behind it when the planned shot (0.155 to
    # 0.355 s from now) ends; the axes take 0.4 s to settle instead, and by the end of the later shot
    # (0.6 s) the crop has reached the aim point.
    controller.receive(frame(clock, [7], (crop(101, (-0.12, 0.0, 0.0), radius=0.01, velocity=(0.2, 0.0, 0.0)),)))
    aim = controller.step(status())
    assert isinstance(aim, Aim)
    for _ in range(4):
        clock.advance(0.1)
        assert controller.step(status(moving=True)) is None
    assert controller.step(status(angles=aim.angles)) is None and controller.aiming_at is None
    assert controller.report.counts[SKIPPED] == 1


def test_crop_clearance_is_the_distance_to_the_swept_crop_less_its_radius():
    lettuce = Target(101, 0.9, np.array([0.0, 0.0, 0.3]), np.array([0.1, 0.0, 0.0]), radius=0.01)
    point = np.array([0.05, 0.02, 0.3])
    # Swept from x = 0 to 0.1 over the second: the nearest point passes 20 mm from the aim point.
    clearance, nearest = crop_clearance_m(point, [lettuce], 0, 0, int(1e9))
    assert clearance == pytest.approx(0.01) and nearest is lettuce
    assert crop_clearance_m(point, [lettuce], 0, 0, 0)[0] == pytest.approx(np.hypot(0.05, 0.02) - 0.01)
    assert crop_clearance_m(point, [], 0, 0, 0) == (np.inf, None)
    unusable = dataclasses.replace(lettuce, radius=float('nan'))
    assert crop_clearance_m(point, [unusable], 0, 0, 0)[0] == -np.inf   # refuses rather than fires


def test_a_sweep_riding_with_the_bed_keeps_its_distance_from_a_crop_a_fixed_beam_does_not():
    lettuce = Target(101, 0.9, np.array([-0.03, 0.0, 0.3]), np.array([0.1, 0.0, 0.0]), radius=0.01)
    point = np.array([0.0, 0.0, 0.3])
    # Over half a second the crop moves 50 mm, right under a beam held still; a beam sweeping at the
    # bed's velocity stays 30 mm from its base all along.
    assert crop_clearance_m(point, [lettuce], 0, 0, int(0.5e9))[0] == pytest.approx(-0.01)
    assert crop_clearance_m(point, [lettuce], 0, 0, int(0.5e9), np.array([0.1, 0.0, 0.0]))[0] == pytest.approx(0.02)
    # Started 0.2 s after the crop was seen, the sweep starts with the crop 10 mm behind the point.
    assert crop_clearance_m(point, [lettuce], 0, int(0.2e9), int(0.7e9), np.array([0.1, 0.0, 0.0]))[0] == \
        pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize('margin', [-0.01, float('nan')])
def test_settings_refuse_a_negative_margin(margin):
    with pytest.raises(ValueError, match='crop_margin_m must be a distance of 0 m or more'):
        ControllerSettings(crop_margin_m=margin)
    assert ControllerSettings(crop_margin_m=0.0).crop_margin_m == 0.0
    assert DEFAULTS.crop_margin_m == 0.02


def test_the_node_passes_the_crops_and_the_margin_to_the_controller():
    msg = WeedTargetArray(laser_frame_id='laser_link')
    msg.header.stamp.sec = 12
    msg.targets.append(WeedTarget(track_id=7, score=0.8, label='crabgrass'))
    lettuce = WeedTarget(track_id=101, score=0.9, label='lettuce', radius=0.03)
    lettuce.position_laser.x, lettuce.position_laser.y, lettuce.position_laser.z = 0.05, -0.02, 0.30
    lettuce.velocity.x = 0.1
    msg.crops.append(lettuce)
    parsed = target_frame(msg)
    assert parsed.stamp_ns == 12_000_000_000 and [t.track_id for t in parsed.targets] == [7]
    (seen,) = parsed.crops
    assert (seen.track_id, seen.label, seen.radius) == (101, 'lettuce', pytest.approx(0.03))
    assert seen.position == pytest.approx([0.05, -0.02, 0.30]) and seen.velocity == pytest.approx([0.1, 0, 0])
    assert target_frame(WeedTargetArray()).crops == ()
    params = {spec.name: spec.default for spec in PARAMETERS} | {'crop_margin_m': 0.05}
    assert controller_settings(params).crop_margin_m == 0.05
    margin = next(spec for spec in PARAMETERS if spec.name == 'crop_margin_m')
    assert margin.problem(-0.01) and margin.problem(0.0) is None
