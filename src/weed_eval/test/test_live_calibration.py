"""`laser-calibrate --live` end to end over ROS: the simulator camera, the device simulator on a pty, the driver.

The camera films a static bed with a laser unit at a known pose (offset and rotated) drawn in; the
client drives the real driver through its calibrating mode and must recover that pose. And it must
refuse when the camera never shows the spot. The ROS-free pieces (frame pairs, the acceptance rules)
are tested without ROS.
"""
from __future__ import annotations

from collections.abc import Callable
import os
from pathlib import Path
import signal
import subprocess
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
import yaml

from laser_driver.calibration import SpotObservation
from localizer.hand_eye import HandEye
from weed_common.ament import find_executable
from weed_common.testing import Process
from weed_eval.laser_calibration import Acceptance, calibrate, CalibrationFailed, SpotTally, transform_errors
from weed_eval.live_calibration import FramePairs, LiveSettings, pulse_for

TRUE_POSITION = (0.05, -0.01, 0.02)        # laser origin in the left optical frame, m
TRUE_ROTATION_DEG = (1.5, -1.0, 1.2)       # laser axes in the camera frame, xyz Euler angles
BEAM_TOPIC = '/laser_sim/beam'
# The simulator renders as fast as it can (a few frames a second on a shared 2-core CPU); the client's pulses
# span a frame at whatever rate it reaches, so the device and driver allow long ones here.
CAMERA_RATE_HZ = 10.0
MAX_PULSE_S = 3.0
HEIGHTS_M = (0.26, 0.40)   # the camera over the bed in each pass: one surface alone pins the unit down less well


def ros_parameters(**values) -> list[str]:
    return ['--ros-args', *[item for name, value in values.items() for item in ('-p', f'{name}:={value}')]]


def start_camera(env, height_m: float, beam_topic: str = BEAM_TOPIC) -> Process:
    """The simulator camera over a static bed at `height_m`, the true unit's spot drawn in."""
    camera = Process([find_executable('weed_sim', 'sim_camera_node'), *ros_parameters(
        speed_m_s=0.0, duration_s=600.0, hold_s=0.0, scale=0.25, rate_hz=CAMERA_RATE_HZ, start_delay_s=0.0,
        height_m=height_m, laser_position=list(TRUE_POSITION), laser_rotation_deg=list(TRUE_ROTATION_DEG),
        beam_topic=beam_topic)], env)
    camera.wait_for_line('sim camera: bed', timeout=60.0)
    return camera


def start_laser(env, tmp_path: Path) -> None:
    """Device simulator on a pty and the laser driver, armed."""
    link = tmp_path / 'laser0'
    device = Process([find_executable('laser_driver', 'laser-device-sim'), '--link', link,
                      '--beam-topic', BEAM_TOPIC, '--max-on-time', str(MAX_PULSE_S)], env)
    device.wait_for_line('ready on')
    driver = Process([find_executable('laser_driver', 'laser_driver_node'), *ros_parameters(
        port=str(link), start_state='active', calibration_pulse_max_s=MAX_PULSE_S)], env)
    driver.wait_for_line('armed')


def calibrate_live(env, output: Path, *arguments: str,
                   between_passes: Callable[[], None] = lambda: None) -> tuple[int, str]:
    """laser-calibrate --live as a process; `between_passes` runs at each prompt, then Enter is pressed."""
    client = subprocess.Popen([find_executable('weed_eval', 'laser-calibrate'), '--live', '--output', output,
                               *arguments], env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines = []
    try:
        deadline = time.monotonic() + 150.0
        for line in client.stdout:
            lines.append(line)
            if line.startswith('pass ') and 'press Enter' in line:
                between_passes()
                client.stdin.write('\n')
                client.stdin.flush()
            assert time.monotonic() < deadline, 'laser-calibrate did not finish in 150 s:\n' + ''.join(lines)
        return client.wait(timeout=10.0), ''.join(lines)
    finally:
        if client.poll() is None:
            os.killpg(client.pid, signal.SIGKILL)


def test_the_live_procedure_recovers_a_rotated_and_offset_unit(env, tmp_path):
    start_laser(env, tmp_path)
    cameras = [start_camera(env, HEIGHTS_M[0])]

    def move_the_camera() -> None:   # what the user does at the prompt
        assert cameras[-1].stop() == 0
        cameras.append(start_camera(env, HEIGHTS_M[len(cameras)]))

    output = tmp_path / 'hand_eye.yaml'
    status, text = calibrate_live(env, output, '--grid', '5', '--range', '0.4', '--passes', str(len(HEIGHTS_M)),
                                  between_passes=move_the_camera)
    assert status == 0, text
    assert len(cameras) == len(HEIGHTS_M)
    result = HandEye.load(output)                     # the localizer's loader reads it as ever
    figures = yaml.safe_load(output.read_text())['calibration']
    rotation = Rotation.from_euler('xyz', TRUE_ROTATION_DEG, degrees=True).as_matrix()
    origin_error = np.linalg.norm(result.to_camera(np.zeros(3)) - TRUE_POSITION)
    rotation_error = np.degrees(Rotation.from_matrix(result.matrix[:3, :3] @ rotation).magnitude())
    print(f'live calibration: laser origin {origin_error * 1000:.3f} mm, rotation {rotation_error:.4f} deg from the '
          f"truth; {figures['spots_used']} spots, rms {figures['rms_mm']} mm; sigma {figures['origin_sigma_mm']} mm, "
          f"{figures['rotation_sigma_deg']} deg")
    assert origin_error < 0.001 and rotation_error < 0.2
    assert figures['spots_used'] >= 40 and figures['rms_mm'] < 1.0 and figures['angles_aimed'] == 50
    assert abs(figures['tilt_offset_rad']) < np.radians(0.2)   # the simulated servo has none


def test_it_refuses_when_the_camera_never_shows_the_spot(env, tmp_path):
    start_laser(env, tmp_path)
    start_camera(env, HEIGHTS_M[0], beam_topic='/nowhere/beam')
    output = tmp_path / 'hand_eye.yaml'
    status, text = calibrate_live(env, output, '--grid', '3')
    assert status == 1, text
    assert 'refused: the laser spot was not seen at 9 of 9 aimed angles' in text
    assert not output.exists()


def test_frame_pairs_match_left_and_right_by_stamp_within_a_span():
    pairs = FramePairs(kept=4)
    image = np.zeros((2, 2, 3), np.uint8)
    pairs.add('left', 100, image)
    pairs.add('left', 200, image + 1)
    pairs.add('right', 200, image + 2)
    left, right = pairs.wait_pair(50, 250, timeout_s=0.0)
    assert left[0, 0, 0] == 1 and right[0, 0, 0] == 2     # 100 has no right view: not a pair
    pairs.add('left', 300, image)
    assert pairs.wait_pair(250, 280, timeout_s=5.0) is None   # a frame after the span is in: none can come
    assert pairs.stamps() == [200]


def test_the_pulse_spans_a_camera_frame():
    stamps = [0, 100_000_000, 200_000_000, 300_000_000]   # 10 Hz
    assert 0.1 + 2 * 0.04 < pulse_for(stamps, LiveSettings(pulse_s=0.0, frame_margin_s=0.04)) < 0.25
    assert pulse_for(stamps, LiveSettings(pulse_s=0.2, frame_margin_s=0.04)) == 0.2
    with pytest.raises(CalibrationFailed, match='raise --pulse_s'):
        pulse_for(stamps, LiveSettings(pulse_s=0.15, frame_margin_s=0.04))
    with pytest.raises(CalibrationFailed, match='is the camera publishing'):
        pulse_for(stamps[:2], LiveSettings())


def test_spots_without_depth_and_a_poor_fit_are_refused():
    # Every spot seen, none with depth: no surface.
    with pytest.raises(CalibrationFailed, match='no common surface'):
        calibrate([], SpotTally(aimed=20, no_depth=20), Acceptance())
    # Spots on their beams from a unit at the origin, some moved 5 mm off: the fit cannot explain them.
    rng = np.random.default_rng(3)
    observations = []
    for k, (pan, tilt) in enumerate(rng.uniform(-0.3, 0.3, (20, 2))):
        direction = np.array([np.sin(pan) * np.cos(tilt), -np.sin(tilt), np.cos(pan) * np.cos(tilt)])
        point = direction * rng.uniform(0.28, 0.4) + (0.005 * rng.standard_normal(3) if k % 2 else 0.0)
        observations.append(SpotObservation(pan, tilt, point))
    with pytest.raises(CalibrationFailed, match='the fit is poor'):
        calibrate(observations, SpotTally(aimed=20, used=20), Acceptance())
    exact = [SpotObservation(o.pan, o.tilt, o.point_camera) for o in observations[::2]]
    result = calibrate(exact, SpotTally(aimed=10, used=10), Acceptance())
    assert transform_errors(result, np.zeros(3), np.eye(3))[0] < 1e-6
