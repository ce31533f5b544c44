"""The host client against the simulated unit over a real pseudo-terminal (pyserial on the pty slave).

Short device timeouts (0.2 s heartbeat, 0.1 s max on-time) keep each test well under a second.
Times are measured with time.monotonic(), the clock the simulator stamps its laser log with.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
import signal
import time

import pytest

from laser_driver.device import DeviceRefused, DeviceTimeout, LaserDevice, LinkLost
from laser_driver.protocol import FaultCode, NakReason
from laser_driver.simulator import DeviceSimulator
from weed_common.ament import find_executable
from weed_common.testing import Process

TICK_S = 0.002
# How late a timed device action (shot end, watchdog) may come: one tick plus thread scheduling on a
# busy 2-core machine. Measured lateness over 10 runs: at most 2.1 ms.
LATE_S = 0.01


@pytest.fixture
def sim():
    with DeviceSimulator(heartbeat_timeout_s=0.2, max_on_time_s=0.1, slew_rate_rad_s=3.0, tick_s=TICK_S) as simulator:
        yield simulator


@pytest.fixture
def device(sim):
    with LaserDevice(sim.port, timeout_s=0.1) as client:
        client.handshake()
        yield client


def wait_until(condition, timeout_s: float = 1.0, heartbeat: LaserDevice | None = None) -> float:
    """Poll `condition` every 2 ms (heartbeating if asked); the seconds it took."""
    start = time.monotonic()
    while not condition():
        assert time.monotonic() - start < timeout_s, 'condition not met in time'
        if heartbeat is not None:
            heartbeat.heartbeat()
        time.sleep(0.002)
    return time.monotonic() - start


def on_times(sim: DeviceSimulator) -> list[float]:
    """Durations of the completed shots in the laser log (s)."""
    log = sim.laser_log
    return [off.stamp - on.stamp for on, off in zip(log[::2], log[1::2])]


def test_handshake_reports_the_device_limits(sim):
    with LaserDevice(sim.port) as device:
        info = device.handshake()
    assert (info.protocol_version, info.firmware) == (1, 'laser-device-sim 1.0')
    assert (info.max_on_time_s, info.heartbeat_timeout_s, info.slew_rate_rad_s) == (0.1, 0.2, 3.0)
    assert info.pan_limits == (-0.6, 0.6) and info.tilt_limits == (-0.6, 0.6)
    assert device.info == info and not device.is_open


def test_aim_moves_at_the_slew_rate_then_settles(device):
    started = time.monotonic()   # before the AIM: the axes start moving when the device receives it
    assert device.aim(0.3, -0.15) == pytest.approx(0.1)          # 0.3 rad at 3 rad/s
    assert device.status().moving
    wait_until(lambda: not device.status().moving)
    settle_s = time.monotonic() - started
    # 0.3 rad at 3 rad/s is 0.1 s (less 1 mrad of tolerance), seen by 2 ms polls; measured 100.3-102.0 ms.
    # (Timed from after the AIM's reply instead, a loaded machine once measured 94.3 ms.)
    assert 0.095 <= settle_s <= 0.1 + LATE_S
    status = device.status()
    assert status.pan == pytest.approx(0.3, abs=1e-3) and status.tilt == pytest.approx(-0.15, abs=1e-3)  # settled
    time.sleep(0.01)
    assert (device.status().pan, device.status().tilt) == (0.3, -0.15)                               # arrived


def test_fire_is_refused_while_disarmed_or_moving(sim, device):
    with pytest.raises(DeviceRefused, match='NOT_ARMED') as refused:
        device.fire(0.05)
    assert refused.value.code == NakReason.NOT_ARMED
    device.arm()
    device.aim(0.5, 0.0)
    with pytest.raises(DeviceRefused, match='MOVING'):
        device.fire(0.05)
    assert sim.laser_log == [] and not device.status().firing


def test_a_shot_lasts_its_duration_then_the_laser_goes_off(sim, device):
    device.arm()
    assert device.fire(0.05) == 0.05
    assert device.status().firing and sim.laser_on
    with pytest.raises(DeviceRefused, match='FIRING'):           # one shot at a time
        device.fire(0.05)
    wait_until(lambda: not sim.laser_on)
    assert [e.reason for e in sim.laser_log] == ['', 'duration']
    # Ends at the first device tick after 50 ms; measured 50.5-52.1 ms.
    assert 0.050 <= on_times(sim)[0] <= 0.050 + LATE_S
    assert not device.status().firing and device.status().armed


def test_the_max_on_time_caps_a_longer_shot(sim, device):
    device.arm()
    assert device.fire(2.0) == 0.1                              # asked 2 s, the device grants its 0.1 s
    wait_until(lambda: not sim.laser_on)
    assert 0.100 <= on_times(sim)[0] <= 0.100 + LATE_S           # measured 100.0-101.8 ms


def test_a_sweep_moves_the_beam_at_its_rates_while_on_and_stops_where_it_ends(sim, device):
    device.arm()
    device.aim(0.1, -0.05)
    wait_until(lambda: not device.status().moving)
    assert device.sweep(0.08, 0.5, -0.25) == 0.08
    status = device.status()
    assert status.firing and not status.moving                  # the axes are where the sweep puts them
    wait_until(lambda: not sim.laser_on)
    on, off = sim.laser_log
    assert (on.pan, on.tilt, on.pan_rate, on.tilt_rate) == pytest.approx((0.1, -0.05, 0.5, -0.25))
    elapsed = off.stamp - on.stamp
    assert 0.08 <= elapsed <= 0.08 + LATE_S
    assert (off.pan, off.tilt) == pytest.approx((0.1 + 0.5 * elapsed, -0.05 - 0.25 * elapsed), abs=1e-9)
    stopped = device.status()                                    # its angles on the line have 6 decimals
    assert (stopped.pan, stopped.tilt) == pytest.approx((off.pan, off.tilt), abs=1e-6)
    with pytest.raises(DeviceRefused, match='OUT_OF_RANGE'):      # faster than the 3 rad/s slew rate
        device.sweep(0.05, 4.0, 0.0)
    device.aim(0.5, 0.0)
    wait_until(lambda: not device.status().moving, heartbeat=device)
    with pytest.raises(DeviceRefused, match='OUT_OF_RANGE'):      # it would leave the 0.6 rad pan limit
        device.sweep(0.1, 3.0, 0.0)
    assert len(sim.laser_log) == 2


def test_stop_ends_a_shot_and_aim_does_too(sim, device):
    device.arm()
    device.fire(0.1)
    device.stop()
    device.fire(0.1)
    device.aim(0.1, 0.0)                                         # the beam must not sweep
    assert [e.reason for e in sim.laser_log] == ['', 'stop', '', 'aim']
    assert device.status().armed


def test_the_watchdog_disarms_when_the_host_falls_silent():
    with DeviceSimulator(heartbeat_timeout_s=0.2, max_on_time_s=1.0, tick_s=TICK_S) as sim, \
            LaserDevice(sim.port, timeout_s=0.1) as device:
        device.arm()
        sent = time.monotonic()
        device.fire(0.8)                                         # the last frame the device hears
        wait_until(lambda: not sim.laser_on)
        off = sim.laser_log[-1]
        assert off.reason == 'watchdog'
        # 0.2 s of silence, then the next tick; measured 200.4-201.9 ms after the FIRE was sent.
        assert 0.2 <= off.stamp - sent <= 0.2 + LATE_S
        time.sleep(0.01)
        faults = device.pending_faults()
        assert [code for code, _ in faults] == [FaultCode.HEARTBEAT_TIMEOUT]
        assert 'heartbeat timeout' in faults[0].text
        status = device.status()
        assert not status.armed and status.fault_code == FaultCode.HEARTBEAT_TIMEOUT
        device.arm()                                             # arming acknowledges the fault
        assert device.status().fault_code == FaultCode.NONE


def test_heartbeats_keep_the_device_armed(sim, device):
    device.arm()
    deadline = time.monotonic() + 0.5                            # 2.5 heartbeat timeouts
    while time.monotonic() < deadline:
        device.heartbeat()
        time.sleep(0.05)
    assert device.status().armed and device.pending_faults() == []


def test_interlock_and_estop_cut_the_laser_at_once(sim, device):
    device.arm()
    device.fire(0.1)
    called = time.monotonic()
    sim.set_interlock(False)
    assert not sim.laser_on                                      # off before set_interlock returned
    assert sim.laser_log[-1].reason == 'interlock' and sim.laser_log[-1].stamp - called < TICK_S  # measured 4-29 us
    with pytest.raises(DeviceRefused, match='INTERLOCK_OPEN'):
        device.arm()
    sim.set_interlock(True)
    device.arm()
    device.fire(0.1)
    sim.press_estop()
    assert not sim.laser_on and sim.laser_log[-1].reason == 'estop'
    status = device.status()
    assert (status.estop, status.armed, status.fault_code) == (True, False, FaultCode.ESTOP)
    with pytest.raises(DeviceRefused, match='ESTOP'):
        device.arm()
    with pytest.raises(DeviceRefused, match='ESTOP'):
        device.fire(0.1)
    sim.release_estop()
    device.arm()
    assert [code for code, _ in device.pending_faults()] == [FaultCode.INTERLOCK_OPEN, FaultCode.ESTOP]


def test_out_of_range_and_invalid_requests(device):
    with pytest.raises(DeviceRefused, match='OUT_OF_RANGE'):
        device.aim(0.7, 0.0)                                     # pan limit 0.6 rad
    with pytest.raises(ValueError, match='pan must be a finite angle'):
        device.aim(math.nan, 0.0)
    with pytest.raises(ValueError, match='duration_s must be within'):
        device.fire(0.0001)
    assert device.status().pan == 0.0


def test_a_vanished_port_is_link_lost(sim, device):
    sim.disconnect()
    with pytest.raises(LinkLost, match='lost'):
        device.heartbeat()
    assert not device.is_open
    with pytest.raises(LinkLost, match='not open'):
        device.status()


def test_a_vanished_port_is_noticed_while_only_listening(sim, device):
    sim.disconnect()
    # The kernel hangs the pty's slave up shortly after its master closes, not at once.
    deadline = time.monotonic() + 0.5
    with pytest.raises(LinkLost, match='Input/output error'):
        while time.monotonic() < deadline:
            device.pending_faults()
            time.sleep(0.002)
    assert not device.is_open


def test_the_link_path_finds_the_device_again_after_a_reconnect(tmp_path):
    link = tmp_path / 'laser0'
    with DeviceSimulator(link=link, heartbeat_timeout_s=0.2, tick_s=TICK_S) as sim:
        device = LaserDevice(str(link), timeout_s=0.1)
        device.open()
        device.arm()
        sim.disconnect()
        assert not link.exists()
        with pytest.raises(LinkLost):
            device.heartbeat()
        with pytest.raises(LinkLost, match='cannot open'):
            device.open()
        wait_until(lambda: not sim.armed)                        # the watchdog, while unplugged
        sim.reconnect()
        assert link.resolve() == Path(sim.port)                  # a new pty (the kernel may reuse its number)
        device.open()
        assert device.handshake().protocol_version == 1
        status = device.status()
        assert not status.armed and status.fault_code == FaultCode.HEARTBEAT_TIMEOUT
        device.close()


def test_a_corrupted_fire_is_never_executed(sim):
    with LaserDevice(sim.port, timeout_s=0.03) as device:
        device.arm()
        sim.corrupt_probability = 1.0                            # every frame, both ways, one bit flipped
        outcomes = []
        for _ in range(10):
            try:
                device.fire(0.05)
                outcomes.append('fired')
            except (DeviceRefused, DeviceTimeout) as exc:
                outcomes.append(type(exc).__name__)
        sim.corrupt_probability = 0.0
        assert sim.laser_log == [] and 'fired' not in outcomes
        assert device.stats.rejected_frames >= 10                # the damaged NAKs came back, and were refused too
        # Damaged frames are no heartbeats either: 10 x 30 ms of them let the 0.2 s watchdog trip.
        assert device.status().fault_code == FaultCode.HEARTBEAT_TIMEOUT


def test_idempotent_requests_are_retried_and_fire_is_sent_once(sim):
    with LaserDevice(sim.port, timeout_s=0.05, retries=2) as device:
        device.arm()
        sim.drop_probability = 1.0                               # the line goes dead
        start = time.monotonic()
        with pytest.raises(DeviceTimeout, match='in 3 attempts'):
            device.status()
        status_s, start = time.monotonic() - start, time.monotonic()
        with pytest.raises(DeviceTimeout) as timed_out:
            device.fire(0.05)
        fire_s = time.monotonic() - start
        assert 'attempts' not in str(timed_out.value)
        # 3 waits of 50 ms against 1; measured 0.151 s and 0.050 s.
        assert 0.15 <= status_s < 0.2 and 0.05 <= fire_s < 0.1
        assert (device.stats.retries, device.stats.timeouts) == (2, 2)


def test_a_lossy_line_is_survived_by_retries():
    # 10 % of frames lost each way: an attempt fails 19 % of the time, all three 0.7 %.
    with DeviceSimulator(drop_probability=0.1, seed=3, tick_s=TICK_S) as sim, \
            LaserDevice(sim.port, timeout_s=0.03) as device:
        for _ in range(40):
            assert device.status().interlock_closed
        assert device.stats.retries >= 4 and device.stats.timeouts == 0


def test_a_late_reply_to_a_resent_request_still_counts():
    with DeviceSimulator(latency_s=0.07, tick_s=TICK_S) as sim, LaserDevice(sim.port, timeout_s=0.05) as device:
        start = time.monotonic()
        device.heartbeat()                                       # answered 70 ms late, during the retry
        assert 0.07 <= time.monotonic() - start < 0.1 and device.stats.retries == 1
        device.status()
        assert device.stats.stale_replies == 1                   # the answer to the re-sent copy, ignored
        # ARM is not retried: it times out, and yet the device carried it out. So a timed-out
        # FIRE may have fired: the client's advice is a STOP after it.
        with pytest.raises(DeviceTimeout):
            device.arm()
        wait_until(lambda: sim.armed, timeout_s=0.1)


def test_laser_device_sim_command(tmp_path):
    link = tmp_path / 'laser0'
    process = Process([find_executable('laser_driver', 'laser-device-sim'), '--link', link,
                       '--heartbeat-timeout', '0.2', '--max-on-time', '0.3'], {**os.environ, 'PYTHONUNBUFFERED': '1'})
    assert process.wait_for_line('laser-device-sim: ready on', timeout=10) == f'laser-device-sim: ready on {link}'
    with LaserDevice(str(link), timeout_s=0.1) as device:
        assert device.handshake().max_on_time_s == 0.3
        device.arm()
        device.fire(0.3)
        fired = time.monotonic()
    on_line = process.wait_for_line('laser on', timeout=2)
    off_line = process.wait_for_line('laser off', timeout=2)
    # The client went away 0 ms into the 300 ms shot: the watchdog ends it after 0.2 s.
    assert off_line.endswith('reason=watchdog')
    on_t, off_t = (float(line.split('t=')[1].split()[0]) for line in (on_line, off_line))
    assert 0.2 <= off_t - on_t <= 0.2 + LATE_S and abs(on_t - fired) < 0.01
    process.signal(signal.SIGTERM)
    assert process.wait(5) == 0 and not link.exists()


def test_laser_device_sim_cable_signals(tmp_path):
    link = tmp_path / 'laser0'
    process = Process([find_executable('laser_driver', 'laser-device-sim'), '--link', link],
                      {**os.environ, 'PYTHONUNBUFFERED': '1'})
    process.wait_for_line('laser-device-sim: ready on', timeout=10)
    process.signal(signal.SIGUSR1)
    process.wait_for_line('laser-device-sim: unplugged t=', timeout=5)
    assert not os.path.lexists(link)
    process.signal(signal.SIGUSR2)
    assert process.wait_for_line('laser-device-sim: plugged in t=', timeout=5).endswith(os.path.realpath(link))
    with LaserDevice(str(link), timeout_s=0.2) as device:
        assert device.handshake().protocol_version == 1
    process.signal(signal.SIGTERM)
    assert process.wait(5) == 0 and not link.exists()


def test_invalid_simulator_settings_are_refused(tmp_path):
    (tmp_path / 'ttyACM0').write_text('')
    with pytest.raises(ValueError, match='is not a symlink; refusing to replace it'):
        DeviceSimulator(link=tmp_path / 'ttyACM0')
    with pytest.raises(ValueError, match='max_on_time_s must be within'):
        DeviceSimulator(max_on_time_s=0.0)
    with pytest.raises(ValueError, match='pan_limits must be'):
        DeviceSimulator(pan_limits=(0.6, -0.6))
    with pytest.raises(ValueError, match='drop_probability must be within'):
        DeviceSimulator(drop_probability=1.5)
    with pytest.raises(ValueError, match='firmware name'):
        DeviceSimulator(firmware='unit, rev 2')
