"""The laser driver node against the device simulator over a real pseudo-terminal.

Lifecycle and arming, one shot per target at the right angles, and the laser going off on every way
the node can stop or lose its inputs (SIGINT, SIGTERM, kill -9, e-stop, stale targets, lost port).
"""
from __future__ import annotations

from pathlib import Path
import signal
import time

import numpy as np
import pytest
from std_msgs.msg import Bool
import yaml

from laser_driver.geometry import PanTiltGeometry
from laser_driver.node import PARAMETERS
from laser_driver.simulator import DeviceSimulator
from weed_common.ament import find_executable
from weed_common.testing import DiagnosticsPeer, Process
from weed_msgs.msg import LaserState, WeedTarget, WeedTargetArray

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'laser_driver.yaml'
HEARTBEAT_TIMEOUT_S = 0.5   # the device's default
TARGETS = {7: (0.05, -0.02, 0.30), 9: (-0.04, 0.03, 0.32)}   # track id: aim point in the laser frame, m


def test_yaml_defaults_match_the_declared_parameters():
    values = yaml.safe_load(CONFIG.read_text())['laser_driver']['ros__parameters']
    assert values == {spec.name: spec.default for spec in PARAMETERS}


@pytest.fixture
def device(tmp_path):
    with DeviceSimulator(link=tmp_path / 'laser0', heartbeat_timeout_s=HEARTBEAT_TIMEOUT_S, max_on_time_s=3.0,
                         slew_rate_rad_s=3.0) as simulator:
        yield simulator


def start_driver(env, device: DeviceSimulator, *arguments: str) -> Process:
    parameters = [f'port:={device.link}', 'start_state:=active', *arguments]
    node = Process([find_executable('laser_driver', 'laser_driver_node'), '--ros-args',
                    *[item for argument in parameters for item in ('-p', argument)]], env)
    return node


def targets_message(peer: DiagnosticsPeer, ids=TARGETS) -> WeedTargetArray:
    msg = WeedTargetArray(laser_frame_id='laser_link')
    msg.header.stamp = peer.node.get_clock().now().to_msg()
    for track_id in ids:
        target = WeedTarget(track_id=track_id, score=0.8, label='crabgrass')
        target.position_laser.x, target.position_laser.y, target.position_laser.z = TARGETS[track_id]
        msg.targets.append(target)
    return msg


def test_each_target_is_shot_once_at_its_angles(env, ros_domain_id, device):
    node = start_driver(env, device, 'dwell_s:=0.15', 'policy:=highest_score')
    node.wait_for_line('armed')
    geometry = PanTiltGeometry(pan_limits=(-0.6, 0.6), tilt_limits=(-0.6, 0.6))
    with DiagnosticsPeer() as peer:
        publisher = peer.publisher(WeedTargetArray, '/weeds/targets')
        states = []
        peer.node.create_subscription(LaserState, '/laser/state', states.append, 10)

        def publish_and_watch() -> None:
            publisher.publish(targets_message(peer))
        peer.spin_until(lambda: len([e for e in device.laser_log if e.on]) >= 2, each=publish_and_watch)
        finished = time.monotonic()
        peer.spin_until(lambda: time.monotonic() > finished + 1.0, each=publish_and_watch)
    shots = [e for e in device.laser_log if e.on]
    assert len(shots) == 2   # no target shot twice while it stays in view
    pointing = [(s.pan, s.tilt) for s in states if s.firing]   # where the device reported its axes while firing
    assert pointing
    expected = [geometry.angles_for(TARGETS[i]) for i in TARGETS]
    for angles in pointing:
        assert min(np.hypot(angles[0] - e[0], angles[1] - e[1]) for e in expected) < 2e-3
    nearest = {min(range(2), key=lambda k: np.hypot(a[0] - expected[k][0], a[1] - expected[k][1])) for a in pointing}
    assert nearest == {0, 1}
    assert any(s.armed and s.lifecycle_state == 3 for s in states) and any(s.firing for s in states)
    assert node.stop() == 0
    assert not device.laser_on and not device.armed


def test_a_target_next_to_a_crop_is_not_shot(env, ros_domain_id, device):
    node = start_driver(env, device, 'dwell_s:=0.3', 'crop_margin_m:=0.02')
    node.wait_for_line('armed')
    lettuce = WeedTarget(track_id=101, score=0.9, label='lettuce', radius=0.015)
    lettuce.position_laser.x, lettuce.position_laser.y, lettuce.position_laser.z = np.add(TARGETS[7], (0.03, 0, 0))

    with DiagnosticsPeer() as peer:
        publisher = peer.publisher(WeedTargetArray, '/weeds/targets')
        states = []
        peer.node.create_subscription(LaserState, '/laser/state', states.append, 10)

        def publish() -> None:
            msg = targets_message(peer)
            msg.crops.append(lettuce)   # 15 mm from 7's aim point to its edge
            publisher.publish(msg)
        values = peer.publish_until(publish, '/laser_driver', 'targets skipped near a crop')
        peer.spin_until(lambda: any(e.on for e in device.laser_log), each=publish)
        finished = time.monotonic()
        peer.spin_until(lambda: time.monotonic() > finished + 1.0, each=publish)
    assert len([e for e in device.laser_log if e.on]) == 1
    geometry = PanTiltGeometry(pan_limits=(-0.6, 0.6), tilt_limits=(-0.6, 0.6))
    firing = [(s.pan, s.tilt) for s in states if s.firing]
    assert firing and all(np.hypot(*np.subtract(a, geometry.angles_for(TARGETS[9]))) < 2e-3 for a in firing)
    assert values['last skipped near a crop'].startswith('target 7: ')
    assert node.stop() == 0


@pytest.mark.parametrize('how', ['SIGINT', 'SIGTERM', 'SIGKILL'])
def test_the_laser_goes_off_however_the_node_ends(env, ros_domain_id, device, how):
    node = start_driver(env, device, 'dwell_s:=2.5')
    node.wait_for_line('armed')
    with DiagnosticsPeer() as peer:
        publisher = peer.publisher(WeedTargetArray, '/weeds/targets')
        peer.spin_until(lambda: device.laser_on, each=lambda: publisher.publish(targets_message(peer, [7])),
                        explain=lambda: node.output)
    signalled = time.monotonic()
    node.popen.send_signal(getattr(signal, how))
    node.wait(10)
    while device.laser_on and time.monotonic() < signalled + 2.0:
        time.sleep(0.01)
    off = device.laser_log[-1]
    assert not off.on
    if how == 'SIGKILL':
        # Only the device's watchdog is left: measured 0.486-0.488 s after the kill.
        assert off.reason == 'watchdog' and off.stamp - signalled < HEARTBEAT_TIMEOUT_S + 0.2
    else:
        # The node switches it off itself as it stops: measured 0.000-0.001 s.
        assert off.reason in ('stop', 'disarm') and off.stamp - signalled < 0.5
    assert not device.armed


def test_estop_and_stale_targets_disarm(env, ros_domain_id, device):
    node = start_driver(env, device, 'dwell_s:=0.05', 'stale_after_s:=0.4')
    node.wait_for_line('armed')
    with DiagnosticsPeer() as peer:
        targets = peer.publisher(WeedTargetArray, '/weeds/targets')
        peer.spin_until(lambda: any(e.on for e in device.laser_log),
                        each=lambda: targets.publish(targets_message(peer)))
        peer.spin_until(lambda: not device.armed, timeout=3.0)    # no targets for 0.4 s: disarmed
        node.wait_for_line('laser off and disarmed: target data stale')
    assert node.stop() == 0

    node = start_driver(env, device)
    node.wait_for_line('armed', start=0)
    with DiagnosticsPeer() as peer:
        estop = peer.publisher(Bool, '/estop')
        peer.spin_until(lambda: not device.armed, each=lambda: estop.publish(Bool(data=True)))
    node.wait_for_line('laser off and disarmed: e-stop pressed')
    assert node.stop() == 0


def test_activation_is_refused_while_the_interlock_is_open(env, device):
    device.set_interlock(False)
    node = start_driver(env, device)
    assert node.wait(30) == 2
    assert 'interlock is open' in node.output
    assert not device.armed


def test_a_vanished_port_is_reported_and_the_driver_reconnects_disarmed(env, ros_domain_id, device):
    node = start_driver(env, device, 'reconnect_max_s:=0.5')
    node.wait_for_line('armed')
    with DiagnosticsPeer() as peer:
        states = []
        peer.node.create_subscription(LaserState, '/laser/state', states.append, 10)
        device.disconnect()
        peer.spin_until(lambda: any(s.fault_code == LaserState.FAULT_LINK_LOST for s in states))
        device.reconnect()
        node.wait_for_line('laser unit reconnected')
        states.clear()
        peer.spin_until(lambda: len(states) >= 3)
    assert all(not s.armed and not s.firing for s in states)
    assert node.stop() == 0


def call(peer: DiagnosticsPeer, client, request, timeout: float = 10.0):
    """A service call through the peer's executor; the response."""
    assert client.wait_for_service(timeout_sec=timeout), f'no service {client.srv_name}'
    future = client.call_async(request)
    peer.spin_until(future.done, timeout=timeout)
    return future.result()


def test_the_calibration_services_aim_and_pulse_only_in_calibrating_mode(env, ros_domain_id, device):
    from std_srvs.srv import SetBool

    from weed_msgs.srv import CalibrationBeam

    node = start_driver(env, device, 'calibration_pulse_max_s:=0.2')
    node.wait_for_line('armed')
    Beam = CalibrationBeam.Request
    with DiagnosticsPeer() as peer:
        mode = peer.node.create_client(SetBool, '/laser_driver/calibrating')
        beam = peer.node.create_client(CalibrationBeam, '/laser_driver/calibration_beam')
        refused = call(peer, beam, Beam(command=Beam.AIM, pan=0.1, tilt=-0.1))
        assert not refused.success and 'not in calibrating mode' in refused.message
        assert call(peer, mode, SetBool.Request(data=True)).success
        # Targets in view while calibrating are not shot.
        publisher = peer.publisher(WeedTargetArray, '/weeds/targets')
        began = time.monotonic()
        peer.spin_until(lambda: time.monotonic() > began + 0.6, each=lambda: publisher.publish(targets_message(peer)))
        assert not device.laser_log
        aimed = call(peer, beam, Beam(command=Beam.AIM, pan=0.1, tilt=-0.1))
        assert aimed.success and aimed.settle_s > 0
        too_long = call(peer, beam, Beam(command=Beam.PULSE, duration_s=0.5))
        assert not too_long.success and 'calibration_pulse_max_s' in too_long.message
        time.sleep(aimed.settle_s + 0.05)
        pulse = call(peer, beam, Beam(command=Beam.PULSE, duration_s=0.15))
        assert pulse.success, pulse.message
        on = [event for event in device.laser_log if event.on]
        assert len(on) == 1 and (on[0].pan, on[0].tilt) == pytest.approx((0.1, -0.1), abs=2e-3)
        # The span the driver vouches for lies within the beam's true on-time (the device's own clock).
        span_s = ((pulse.beam_until.sec - pulse.beam_from.sec)
                  + (pulse.beam_until.nanosec - pulse.beam_from.nanosec) / 1e9)
        assert 0.1 < span_s <= 0.15
        assert call(peer, beam, Beam(command=Beam.OFF)).success
        peer.node.create_publisher(Bool, '/estop', 10).publish(Bool(data=True))
        peer.spin_until(lambda: not device.armed)
        after_estop = call(peer, beam, Beam(command=Beam.PULSE, duration_s=0.1))
        assert not after_estop.success and 'e-stop' in after_estop.message
        assert call(peer, mode, SetBool.Request(data=False)).success
    assert len([event for event in device.laser_log if event.on]) == 1
    node.stop()
