"""The shot controller's rules on a fake clock.

Choice, prediction, settle, stale data, faults, arming, reconnection, and the calibrating mode.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from laser_driver.controller import (Aim, CalibrationAim, CalibrationPulse, CalibrationRefused, ControllerSettings,
                                     DEFAULTS, Fire, MakeSafe, Reconnect, ShotController, StopBeam, Target,
                                     TargetFrame)
from laser_driver.device import DeviceStatus
from laser_driver.geometry import PanTiltGeometry
from laser_driver.protocol import FaultCode, NakReason
from laser_driver.targeting import angular_distance, predict
from weed_common.testing import FakeClock

SLEW_RATE = 3.0                     # rad/s
GEOMETRY = PanTiltGeometry(pan_limits=(-0.6, 0.6), tilt_limits=(-0.6, 0.6))
SEEN = {7: (0.05, -0.02, 0.30), 9: (-0.04, 0.03, 0.32)}   # track id: aim point in the laser frame, m


def status(*, armed: bool = True, moving: bool = False, angles: tuple[float, float] = (0.0, 0.0),
           interlock_closed: bool = True, fault: tuple[int, str] = (FaultCode.NONE, '')) -> DeviceStatus:
    return DeviceStatus(armed=armed, firing=False, moving=moving, interlock_closed=interlock_closed, estop=False,
                        pan=angles[0], tilt=angles[1], fault_code=fault[0], fault_text=fault[1])


def frame(clock: FakeClock, ids=SEEN, *, velocity=(0.0, 0.0, 0.0), score: dict[int, float] | None = None,
          positions: dict[int, tuple[float, float, float]] = SEEN) -> TargetFrame:
    return TargetFrame(clock(), tuple(Target(i, (score or {}).get(i, 0.8), np.array(positions[i]), np.array(velocity))
                                      for i in ids))


def armed_controller(clock: FakeClock, **settings) -> ShotController:
    """A controller connected to a unit with GEOMETRY and SLEW_RATE, and armed.

    Its targets are shot from their first frame (min_sightings 1) unless `settings` say otherwise: these
    tests hand it one frame at a time; the sightings rule has its own test.
    """
    controller = ShotController(dataclasses.replace(DEFAULTS, **{'min_sightings': 1, **settings}), clock=clock)
    controller.connected(GEOMETRY, SLEW_RATE)
    assert controller.may_arm(status(armed=False))
    controller.armed()
    return controller


def shoot_one(controller: ShotController, clock: FakeClock, pointing=(0.0, 0.0)) -> tuple[Aim, Fire]:
    """Steps through one aim, settle and shot; the aim's and the shot's decisions."""
    aim = controller.step(status(angles=pointing))
    assert isinstance(aim, Aim)
    clock.advance(0.1)
    assert controller.step(status(moving=True, angles=pointing)) is None     # no shot while the axes move
    clock.advance(0.1)
    fire = controller.step(status(angles=aim.angles))
    assert isinstance(fire, Fire) and fire.track_id == aim.track_id
    return aim, fire


def test_a_track_is_shot_only_once_seen_in_min_sightings_consecutive_frames():
    clock = FakeClock()
    controller = armed_controller(clock, min_sightings=2)
    first, second = sorted(SEEN)
    controller.receive(frame(clock, (first,)))
    assert controller.step(status()) is None                 # seen once: no velocity yet, not shot
    clock.advance(0.5)
    controller.receive(frame(clock, (second,)))
    assert controller.step(status()) is None                 # the first one is gone: its count starts again
    clock.advance(0.5)
    controller.receive(frame(clock, (first, second)))
    aim = controller.step(status())
    assert isinstance(aim, Aim) and aim.track_id == second   # twice in a row now
    assert DEFAULTS.min_sightings == 3
    with pytest.raises(ValueError, match='min_sightings'):
        dataclasses.replace(DEFAULTS, min_sightings=0)


def test_each_target_is_aimed_at_its_angles_and_shot_once_for_the_dwell():
    clock = FakeClock()
    controller = armed_controller(clock, dwell_s=0.15)
    fired = []
    pointing = (0.0, 0.0)
    for _ in range(2):
        controller.receive(frame(clock))
        aim, fire = shoot_one(controller, clock, pointing)
        assert aim.angles == pytest.approx(GEOMETRY.angles_for(SEEN[aim.track_id]))
        assert fire.duration_s == 0.15
        fired.append(fire.track_id)
        pointing = aim.angles
        clock.advance(0.1)
        controller.receive(frame(clock))
        assert controller.step(status(angles=pointing)) is None            # the shot is still on
        clock.advance(0.06)
    assert sorted(fired) == sorted(SEEN)
    for _ in range(5):                                                     # both stay in view: neither again
        controller.receive(frame(clock))
        assert controller.step(status(angles=pointing)) is None
        clock.advance(0.1)


@pytest.mark.parametrize('policy, pointing, first', [
    ('highest_score', (0.0, 0.0), 9),                # 9 is the more confident
    ('nearest', (0.2, -0.1), 7),                     # 7 is the smaller move from there
    ('shortest_path', (0.2, -0.1), 7),
])
def test_the_policy_chooses_the_first_target(policy, pointing, first):
    clock = FakeClock()
    controller = armed_controller(clock, policy=policy)
    controller.receive(frame(clock, score={7: 0.6, 9: 0.9}))
    assert controller.step(status(angles=pointing)).track_id == first
    assert controller.aiming_at == first


def test_a_moving_target_is_aimed_where_it_will_be_in_the_middle_of_the_shot():
    steady = FakeClock(5.0)
    stamps = FakeClock(1000.0)            # the targets' time base (a ROS clock) is not the steady clock
    velocity = np.array([0.05, 0.0, 0.0])
    # A unit without SWEEP: the beam holds still while the plant slides through it.
    controller = ShotController(dataclasses.replace(DEFAULTS, min_sightings=1, sweep=False), clock=steady,
                                stamp_clock=stamps)
    controller.connected(GEOMETRY, SLEW_RATE)
    controller.armed()
    seen = frame(stamps, [7], velocity=velocity)
    stamps.advance(0.12)                  # the frame is 120 ms old when the controller plans
    controller.receive(seen)
    aim = controller.step(status())
    slew_s = angular_distance((0.0, 0.0), GEOMETRY.angles_for(SEEN[7])) / SLEW_RATE
    middle_ns = seen.stamp_ns + int((0.12 + slew_s + DEFAULTS.step_period_s + DEFAULTS.dwell_s / 2) * 1e9)
    expected = GEOMETRY.angles_for(predict(np.array(SEEN[7]), velocity, seen.stamp_ns, middle_ns))
    assert aim.angles == pytest.approx(expected, abs=1e-6)
    assert abs(aim.angles[0] - GEOMETRY.angles_for(SEEN[7])[0]) > 0.01   # about 20 mm of belt travel

    controller = ShotController(dataclasses.replace(DEFAULTS, predict=False, min_sightings=1), clock=steady,
                                stamp_clock=stamps)
    controller.connected(GEOMETRY, SLEW_RATE)
    controller.armed()
    controller.receive(seen)
    assert controller.step(status()).angles == pytest.approx(GEOMETRY.angles_for(SEEN[7]))


def test_a_moving_target_is_swept_from_where_it_will_be_as_the_shot_starts_to_where_it_will_be_as_it_ends():
    steady = FakeClock(5.0)
    stamps = FakeClock(1000.0)
    velocity = np.array([0.1, 0.0, 0.0])
    controller = ShotController(dataclasses.replace(DEFAULTS, min_sightings=1), clock=steady, stamp_clock=stamps)
    controller.connected(GEOMETRY, SLEW_RATE)
    controller.armed()
    seen = frame(stamps, [7], velocity=velocity)
    controller.receive(seen)
    aim = controller.step(status())
    slew_s = angular_distance((0.0, 0.0), GEOMETRY.angles_for(SEEN[7])) / SLEW_RATE
    start_ns = seen.stamp_ns + int((slew_s + DEFAULTS.step_period_s) * 1e9)
    assert aim.angles == pytest.approx(GEOMETRY.angles_for(predict(np.array(SEEN[7]), velocity, seen.stamp_ns,
                                                                   start_ns)), abs=1e-6)
    late_s = 0.03                         # the shot starts a little after the start it was aimed for
    for clock in (steady, stamps):
        clock.advance(slew_s + DEFAULTS.step_period_s + late_s)
    fire = controller.step(status(angles=aim.angles))
    assert isinstance(fire, Fire) and fire.duration_s == DEFAULTS.dwell_s
    # The rates bring the beam onto the plant where it is when the shot ends, whatever the start.
    end = np.add(aim.angles, np.multiply(fire.rates, fire.duration_s))
    end_ns = stamps() + int(DEFAULTS.dwell_s * 1e9)
    assert end == pytest.approx(GEOMETRY.angles_for(predict(np.array(SEEN[7]), velocity, seen.stamp_ns, end_ns)),
                                abs=1e-9)
    assert fire.rates[0] > 0.05           # 20 mm of bed travel in 0.2 s at 0.3 m


def test_a_unit_without_sweep_gets_fixed_shots_from_then_on():
    clock = FakeClock()
    controller = armed_controller(clock)
    controller.receive(frame(clock, [7, 9], velocity=(0.05, 0.0, 0.0)))
    _, fire = shoot_one(controller, clock)
    assert any(fire.rates)
    controller.refused(fire, 'unknown command SWEEP', NakReason.UNKNOWN_COMMAND)
    assert controller.settings.sweep is False and 'no SWEEP' in controller.report.values['sweep']
    clock.advance(0.1)
    controller.receive(frame(clock, [7, 9], velocity=(0.05, 0.0, 0.0)))
    _, fire = shoot_one(controller, clock)
    assert fire.rates == (0.0, 0.0)


def test_a_sweep_that_would_end_out_of_reach_is_not_aimed_at():
    clock = FakeClock()
    controller = armed_controller(clock)
    edge = (0.30 * np.tan(0.6) - 0.005, 0.0, 0.30)   # 5 mm inside the pan limit, moving out at 0.1 m/s
    controller.receive(frame(clock, [7], velocity=(0.1, 0.0, 0.0), positions={7: edge}))
    assert controller.step(status()) is None
    assert controller.report.counts['targets out of reach'] == 1


def test_a_moving_target_is_fired_at_when_its_shot_is_due_not_as_soon_as_the_axes_settle():
    clock = FakeClock()
    controller = armed_controller(clock)
    controller.receive(frame(clock, [7], velocity=(0.05, 0.0, 0.0)))
    aim = controller.step(status())
    slew_s = angular_distance((0.0, 0.0), GEOMETRY.angles_for(SEEN[7])) / SLEW_RATE
    due_s = slew_s + DEFAULTS.step_period_s     # the start the aim was predicted for
    clock.advance(0.02)
    assert controller.step(status(angles=aim.angles)) is None   # settled already, but the plant is not there yet
    clock.advance(due_s - 0.02 - 0.04)
    fire = controller.step(status(angles=aim.angles))           # due within this step: sent 40 ms from now
    assert isinstance(fire, Fire) and fire.track_id == 7
    assert fire.start_in_s == pytest.approx(0.04, abs=1e-6)


def test_axes_that_do_not_settle_give_the_target_up_and_it_is_chosen_afresh():
    clock = FakeClock()
    controller = armed_controller(clock, settle_timeout_s=0.5)
    controller.receive(frame(clock, [7]))
    assert isinstance(controller.step(status()), Aim)
    for _ in range(4):
        clock.advance(0.1)
        controller.receive(frame(clock, [7]))
        assert controller.step(status(moving=True)) is None and controller.aiming_at == 7
    clock.advance(0.2)
    controller.receive(frame(clock, [7]))
    assert controller.step(status(moving=True)) is None and controller.aiming_at is None
    assert [key for key, _ in controller.report.errors] == ['settle timeout']
    assert isinstance(controller.step(status(moving=True)), Aim)           # not shot: aimed at again


def test_stale_target_data_makes_safe_and_is_never_shot():
    clock = FakeClock()
    controller = armed_controller(clock, stale_after_s=0.4)
    controller.receive(frame(clock, [7]))
    aim = controller.step(status())
    clock.advance(0.3)
    assert controller.step(status(moving=True)) is None                    # still fresh, still moving
    clock.advance(0.2)
    decision = controller.step(status(angles=aim.angles))                 # settled, but the data is 0.5 s old
    assert decision == MakeSafe('target data stale')
    assert controller.aiming_at is None
    # Fresh data arriving at frame rate keeps it going.
    controller = armed_controller(clock, stale_after_s=0.4)
    decisions = []
    for _ in range(20):
        controller.receive(frame(clock))
        decisions.append(controller.step(status()))
        clock.advance(0.1)
    assert not any(isinstance(d, MakeSafe) for d in decisions)


def test_a_lost_link_reconnects_with_a_doubling_back_off_and_clears_its_fault_when_back():
    clock = FakeClock()
    controller = armed_controller(clock, reconnect_max_s=4.0)
    controller.receive(frame(clock))
    controller.step(status())
    controller.link_lost('serial link to /dev/ttyACM0 lost: gone')
    assert controller.fault[0] == FaultCode.LINK_LOST and controller.aiming_at is None
    waits = []
    for _ in range(5):                 # each attempt fails
        waited = 0.0
        while controller.step(None) is None:
            clock.advance(0.05)
            waited += 0.05
        waits.append(round(waited, 2))
        controller.connect_failed()
    assert waits == [0.5, 1.0, 2.0, 4.0, 4.0]
    while not isinstance(controller.step(None), Reconnect):
        clock.advance(0.05)
    controller.connected(GEOMETRY, SLEW_RATE)
    assert controller.fault == (FaultCode.NONE, '')
    controller.link_lost('lost again')
    clock.advance(0.45)
    assert controller.step(None) is None
    clock.advance(0.1)
    assert controller.step(None) == Reconnect()                            # the back-off starts again at 0.5 s


def test_a_device_fault_makes_safe_once_and_nothing_is_shot_until_armed_again():
    clock = FakeClock()
    controller = armed_controller(clock)
    controller.receive(frame(clock))
    timeout = (FaultCode.HEARTBEAT_TIMEOUT, 'heartbeat timeout: no frame for 0.6 s')
    assert controller.step(status(fault=timeout), [timeout]) == MakeSafe(f'device fault {timeout[0]}')
    assert controller.fault == (timeout[0], f'device fault: {timeout[1]}')
    # The device keeps reporting it; even were it still armed (a lost DISARM), nothing is aimed or fired.
    for _ in range(5):
        clock.advance(0.1)
        controller.receive(frame(clock))
        assert controller.step(status(fault=timeout)) is None
    interlock = (FaultCode.INTERLOCK_OPEN, 'interlock open')
    assert controller.step(status(fault=interlock)) == MakeSafe(f'device fault {interlock[0]}')   # a new fault
    assert not controller.may_arm(status(armed=False, interlock_closed=False, fault=interlock))
    assert controller.fault == (FaultCode.INTERLOCK_OPEN, 'cannot arm: the interlock is open')
    assert controller.may_arm(status(armed=False))
    controller.armed()
    assert controller.fault == (FaultCode.NONE, '')
    controller.receive(frame(clock))
    assert isinstance(controller.step(status()), Aim)


def test_a_protocol_error_makes_safe_and_latches_its_fault():
    clock = FakeClock()
    controller = armed_controller(clock)
    controller.receive(frame(clock))
    controller.step(status())
    assert controller.protocol_error('bad reply') == MakeSafe('protocol error')
    assert controller.fault == (FaultCode.PROTOCOL, 'bad reply') and controller.aiming_at is None
    assert controller.step(status()) is None


def test_nothing_is_shot_while_disarmed_or_inactive():
    clock = FakeClock()
    controller = armed_controller(clock)
    for _ in range(5):
        controller.receive(frame(clock))
        assert controller.step(status(armed=False)) is None
        assert controller.step(status(), active=False) is None
        clock.advance(0.1)
    assert controller.aiming_at is None


def test_the_estop_makes_safe_and_arming_waits_for_its_release():
    clock = FakeClock()
    controller = armed_controller(clock)
    controller.receive(frame(clock))
    controller.step(status())
    assert controller.estop(True) == MakeSafe('e-stop pressed')
    assert controller.estop(True) is None                                  # held: once
    assert controller.fault[0] == FaultCode.ESTOP and controller.aiming_at is None
    assert not controller.may_arm(status(armed=False))
    assert controller.fault == (FaultCode.ESTOP, 'cannot arm: the e-stop topic is pressed')
    controller.estop(False)
    assert controller.may_arm(status(armed=False))


def test_arming_needs_the_link_and_starts_afresh():
    clock = FakeClock()
    controller = ShotController(dataclasses.replace(DEFAULTS, min_sightings=1), clock=clock)
    assert not controller.may_arm(None)
    assert controller.fault == (FaultCode.LINK_LOST, 'cannot arm: the laser unit is not connected')
    controller = armed_controller(clock)
    controller.receive(frame(clock, [7]))
    _, fire = shoot_one(controller, clock)
    clock.advance(0.5)
    controller.receive(frame(clock, [7]))
    assert controller.step(status()) is None                               # shot already
    controller.armed()
    assert controller.step(status()) is None                               # targets from before arming do not count
    controller.receive(frame(clock, [7]))
    assert controller.step(status()).track_id == fire.track_id             # after arming, 7 is shot again


def test_a_refused_shot_does_not_count_and_the_target_is_tried_again():
    clock = FakeClock()
    controller = armed_controller(clock)
    controller.receive(frame(clock, [7]))
    _, fire = shoot_one(controller, clock)
    controller.refused(fire, 'FIRE refused (MOVING)')
    assert controller.report.errors[-1][0] == 'refused'
    assert controller.step(status()).track_id == 7


def test_a_new_track_where_a_shot_was_aimed_already_is_not_shot_again():
    clock = FakeClock()
    controller = armed_controller(clock, dwell_s=0.1)
    controller.receive(frame(clock, [7]))
    aim, _ = shoot_one(controller, clock)
    clock.advance(0.5)
    # The same plant under a new track id, 5 mm from where it was measured, and a weed 30 mm beside it.
    again, beside = np.add(SEEN[7], (0.005, 0.0, 0.0)), np.add(SEEN[7], (0.0, 0.03, 0.0))
    controller.receive(frame(clock, [21, 22], positions={21: tuple(again), 22: tuple(beside)}))
    second = controller.step(status(angles=aim.angles))
    assert isinstance(second, Aim) and second.track_id == 22
    assert controller.report.counts['targets where a shot was aimed already'] == 1


def test_targets_out_of_reach_are_counted_and_skipped():
    clock = FakeClock()
    controller = armed_controller(clock)
    far = {7: (0.5, 0.0, 0.3), 9: SEEN[9]}                                 # 7 needs pan 1.03 rad
    controller.receive(frame(clock, positions=far))
    assert controller.step(status()).track_id == 9
    assert controller.report.counts['targets out of reach'] == 1


def test_settings_refuse_an_unknown_policy():
    with pytest.raises(ValueError, match='unknown targeting policy'):
        ControllerSettings(policy='random')


# --- calibrating mode: no target shot in it, and aim and pulse only with a shot's interlocks ---
def calibrating(clock: FakeClock, **settings):
    controller = armed_controller(clock, **settings)
    assert isinstance(controller.enter_calibration(), StopBeam)
    return controller


def test_no_target_is_aimed_at_or_shot_while_calibrating_and_old_targets_do_not_count_after():
    clock = FakeClock()
    controller = calibrating(clock)
    for _ in range(10):
        controller.receive(frame(clock))
        assert controller.step(status()) is None
        clock.advance(0.1)
    clock.advance(5.0)   # no targets for long: in calibrating mode that is no reason to disarm
    assert controller.step(status()) is None
    controller.receive(frame(clock))
    assert isinstance(controller.leave_calibration(), StopBeam)
    assert controller.step(status()) is None      # the frame came while calibrating: it does not count
    controller.receive(frame(clock))
    assert isinstance(controller.step(status()), Aim)


def test_entering_calibrating_mode_ends_the_shot_being_aimed():
    clock = FakeClock()
    controller = armed_controller(clock)
    controller.receive(frame(clock))
    aim = controller.step(status())
    assert isinstance(aim, Aim)
    controller.enter_calibration()
    clock.advance(0.1)
    assert controller.step(status(angles=aim.angles)) is None   # settled, but no Fire
    assert controller.aiming_at is None


def test_aim_and_pulse_are_allowed_with_the_interlocks_of_a_shot():
    clock = FakeClock()
    controller = calibrating(clock, calibration_pulse_max_s=0.25)
    assert controller.calibration_aim(0.1, -0.2, status()) == CalibrationAim((0.1, -0.2))
    assert controller.calibration_pulse(0.25, status(angles=(0.1, -0.2))) == CalibrationPulse(0.25)
    assert isinstance(controller.calibration_off(status()), StopBeam)
    controller.leave_calibration()
    with pytest.raises(CalibrationRefused, match='not in calibrating mode'):
        controller.calibration_off(status())


@pytest.mark.parametrize('case, reason', [
    ('shooting mode', 'not in calibrating mode'),
    ('link down', 'not connected'),
    ('disarmed', 'not armed'),
    ('inactive', 'not active'),
    ('interlock open', 'interlock is open'),
    ('e-stop topic', 'e-stop'),
    ('e-stop on the unit', 'e-stop'),
    ('fault latched', 'fault is latched'),
    ('fault reported', 'reports a fault'),
])
def test_aim_and_pulse_are_refused_without_them(case, reason):
    clock = FakeClock()
    controller = calibrating(clock)
    device = status()
    active = True
    if case == 'shooting mode':
        controller.leave_calibration()
    elif case == 'link down':
        device = None
    elif case == 'disarmed':
        device = status(armed=False)
    elif case == 'inactive':
        active = False
    elif case == 'interlock open':
        device = status(interlock_closed=False)
    elif case == 'e-stop topic':
        controller.estop(True)
    elif case == 'e-stop on the unit':
        device = dataclasses.replace(status(), estop=True)
    elif case == 'fault latched':
        controller.set_fault(FaultCode.HEARTBEAT_TIMEOUT, 'heartbeat timeout')
    elif case == 'fault reported':
        device = status(fault=(FaultCode.ON_TIME_EXCEEDED, 'on-time exceeded'))
    with pytest.raises(CalibrationRefused, match=reason):
        controller.calibration_aim(0.0, 0.0, device, active=active)
    with pytest.raises(CalibrationRefused, match=reason):
        controller.calibration_pulse(0.1, device, active=active)


def test_a_pulse_needs_settled_axes_no_beam_on_and_a_short_duration():
    clock = FakeClock()
    controller = calibrating(clock)
    with pytest.raises(CalibrationRefused, match='still moving'):
        controller.calibration_pulse(0.1, status(moving=True))
    firing = DeviceStatus(**{**dataclasses.asdict(status()), 'firing': True})
    with pytest.raises(CalibrationRefused, match='beam is on'):
        controller.calibration_pulse(0.1, firing)
    for duration in (0.0, DEFAULTS.calibration_pulse_max_s + 0.01, float('nan')):
        with pytest.raises(CalibrationRefused, match='calibration_pulse_max_s'):
            controller.calibration_pulse(duration, status())


def test_aims_beyond_the_units_limits_are_refused():
    clock = FakeClock()
    controller = calibrating(clock)
    for pan, tilt in ((0.7, 0.0), (0.0, -0.61), (float('nan'), 0.0)):
        with pytest.raises(CalibrationRefused, match='outside the unit'):
            controller.calibration_aim(pan, tilt, status())


def test_a_fault_while_calibrating_makes_safe_and_latches():
    clock = FakeClock()
    controller = calibrating(clock)
    decision = controller.step(status(), [(FaultCode.INTERLOCK_OPEN, 'interlock opened')])
    assert isinstance(decision, MakeSafe)
    with pytest.raises(CalibrationRefused, match='fault is latched'):
        controller.calibration_pulse(0.1, status())
