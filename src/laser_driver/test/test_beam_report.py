"""The device simulator's own account of its beam: each transition with the axes' angles, and on ROS.

`laser-device-sim --beam-topic` publishes weed_msgs/LaserBeam per transition, stamped on the system
clock, transient-local so that a subscriber that comes after the shot still gets it.
"""
from __future__ import annotations

import math
import signal
import time

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from laser_driver.device import LaserDevice
from laser_driver.protocol import Command, Frame
from laser_driver.simulator import DeviceLimits, DeviceModel, LaserEvent
from weed_common.ament import find_executable
from weed_common.testing import DiagnosticsPeer, Process
from weed_msgs.msg import LaserBeam

TOPIC = '/test_beam'
BEAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
PAN, TILT = 0.25, -0.125     # rad, exact in float32
SHOT_S = 0.05
# How far a transition's stamp may be from the host's clock when it saw it: the device's tick, the
# pty and thread scheduling on a busy 2-core machine.
LATE_S = 0.01


class Host:
    """Frames to a DeviceModel, as a host would send them."""

    def __init__(self, model: DeviceModel) -> None:
        self.model, self.seq = model, 0

    def send(self, now: float, command: str, *args: str) -> None:
        self.seq += 1
        [*_, reply] = self.model.receive(Frame(self.seq, command, args), now)
        assert reply.command == Command.ACK, reply


def test_the_model_logs_the_angles_of_each_transition():
    model = DeviceModel(DeviceLimits(slew_rate_rad_s=3.0), now=0.0)
    host = Host(model)
    host.send(0.0, Command.ARM)
    host.send(0.0, Command.AIM, '0.3', '-0.2')
    model.tick(0.2)                                   # settled: 0.3 rad at 3 rad/s
    host.send(0.2, Command.FIRE, '50')
    model.tick(0.25)
    host.send(0.3, Command.FIRE, '500')
    host.send(0.4, Command.AIM, '-0.1', '0.1')        # a new aim ends the shot where the beam was
    assert model.laser_log == [LaserEvent(0.2, True, 0.3, -0.2), LaserEvent(0.25, False, 0.3, -0.2, 'duration'),
                               LaserEvent(0.3, True, 0.3, -0.2), LaserEvent(0.4, False, 0.3, -0.2, 'aim')]


def stamp_s(message: LaserBeam) -> float:
    return message.header.stamp.sec + message.header.stamp.nanosec * 1e-9


def start_simulator(env, tmp_path) -> tuple[Process, str]:
    link = str(tmp_path / 'laser0')
    process = Process([find_executable('laser_driver', 'laser-device-sim'), '--link', link, '--beam-topic', TOPIC,
                       '--max-on-time', '1.0'], env)
    process.wait_for_line('laser-device-sim: ready on', timeout=15)
    return process, link


def aim_and_settle(device: LaserDevice) -> None:
    device.handshake()
    device.arm()
    time.sleep(device.aim(PAN, TILT))
    while device.status().moving:
        time.sleep(0.005)


def test_each_transition_is_published_with_its_angles_and_stamp(env, tmp_path):
    process, link = start_simulator(env, tmp_path)
    with DiagnosticsPeer('beam_listener') as peer:
        early: list[LaserBeam] = []
        peer.node.create_subscription(LaserBeam, TOPIC, early.append, BEAM_QOS)
        with LaserDevice(link, timeout_s=0.2) as device:
            aim_and_settle(device)
            asked = time.time()
            assert device.fire(SHOT_S) == SHOT_S
            granted = time.time()
            while device.status().firing:
                time.sleep(0.002)
            seen_off = time.time()
            device.sweep(SHOT_S, 0.2, -0.1)     # a sweep's on carries its rates
            while device.status().firing:
                time.sleep(0.002)
            device.disarm()
        peer.spin_until(lambda: len(early) >= 4, explain=lambda: process.output)
        on, off, sweep_on, sweep_off = early
        assert on.on and not off.on and (on.reason, off.reason) == ('', 'duration')
        assert (on.pan_rate, on.tilt_rate) == (0.0, 0.0)
        assert (sweep_on.pan_rate, sweep_on.tilt_rate) == pytest.approx((0.2, -0.1))
        swept_s = stamp_s(sweep_off) - stamp_s(sweep_on)
        assert (sweep_off.pan, sweep_off.tilt) == pytest.approx((PAN + 0.2 * swept_s, TILT - 0.1 * swept_s), abs=1e-4)
        for message in (on, off):
            assert message.header.frame_id == 'laser_link'
            assert math.isclose(message.pan, PAN, abs_tol=1e-3) and math.isclose(message.tilt, TILT, abs_tol=1e-3)
        assert asked - LATE_S <= stamp_s(on) <= granted + LATE_S
        assert SHOT_S <= stamp_s(off) - stamp_s(on) <= SHOT_S + LATE_S
        assert seen_off - 2 * LATE_S <= stamp_s(off) <= seen_off + 1e-3

        # A subscriber that comes after the shot, as a recorder started late would.
        late: list[LaserBeam] = []
        peer.node.create_subscription(LaserBeam, TOPIC, late.append, BEAM_QOS)
        peer.spin_until(lambda: len(late) >= 4, explain=lambda: process.output)
        assert late == early
    # The printed lines carry the same angles, after the monotonic stamps tools parse.
    on_line = process.wait_for_line('laser on t=')
    off_line = process.wait_for_line('laser off t=')
    assert on_line.endswith(f'pan={PAN:.6f} tilt={TILT:.6f}')
    assert off_line.endswith(f'pan={PAN:.6f} tilt={TILT:.6f} reason=duration')
    assert process.wait_for_line(' pan_rate=').endswith('pan_rate=0.200000 tilt_rate=-0.100000')
    assert process.stop(10) == 0


def test_a_shot_cut_by_sigterm_is_published_before_the_process_ends(env, tmp_path):
    process, link = start_simulator(env, tmp_path)
    with DiagnosticsPeer('beam_listener') as peer:
        beams: list[LaserBeam] = []
        peer.node.create_subscription(LaserBeam, TOPIC, beams.append, BEAM_QOS)
        with LaserDevice(link, timeout_s=0.2) as device:
            aim_and_settle(device)
            device.fire(0.01)           # its report arriving shows the subscriber matched
            peer.spin_until(lambda: len(beams) == 2, explain=lambda: process.output)
            device.fire(1.0)
            process.signal(signal.SIGTERM)
            assert process.wait(10) == 0
        peer.spin_until(lambda: len(beams) >= 4, explain=lambda: process.output)
        assert [(b.on, b.reason) for b in beams[2:]] == [(True, ''), (False, 'shutdown')]
        assert stamp_s(beams[3]) - stamp_s(beams[2]) < 0.5
