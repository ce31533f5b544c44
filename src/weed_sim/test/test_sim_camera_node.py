"""The simulator camera node: the OAK-D-SR's topics and the bed's truth in real time, and the laser spot.

The beam's time line without ROS; then the node as a process: what a subscriber receives (sizes,
calibration, stamps on the capture grid, the bed moving between them), its exit after the run, and
the spot of a reported beam in the images.
"""
from __future__ import annotations

from collections import defaultdict
from pathlib import Path
import time

import numpy as np
import pytest
from sensor_msgs.msg import CameraInfo, Image
import yaml

from weed_common.ament import find_executable
from weed_common.images import image_to_numpy
from weed_common.qos import publisher_qos
from weed_common.sync import stamp_ns
from weed_common.testing import DiagnosticsPeer, Process
from weed_msgs.msg import LaserBeam, WeedTargetArray
from weed_sim.camera import StereoCamera
from weed_sim.camera_node import BeamTimeline, LATCHED_QOS, next_capture, PARAMETERS
from weed_sim.laser import LaserUnit

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'sim_camera.yaml'
CAMERA = StereoCamera().scaled(0.25)
RATE_HZ = 5.0
PERIOD_NS = 200_000_000
SPEED_M_S = 0.05
TOPICS = {
    '/stereo/left/image_rect': Image, '/stereo/right/image_rect': Image,
    '/stereo/left/camera_info': CameraInfo, '/stereo/right/camera_info': CameraInfo,
    '/ground_truth/targets': WeedTargetArray,
}


def test_yaml_defaults_match_the_declared_parameters():
    values = yaml.safe_load(CONFIG.read_text())['sim_camera']['ros__parameters']
    assert values == {spec.name: spec.default for spec in PARAMETERS}


def test_the_beam_time_line_answers_for_any_instant():
    beam = BeamTimeline()
    beam.add(300, False, 0.1, 0.2)
    beam.add(100, True, 0.1, 0.2)     # reports may come out of order
    beam.add(500, True, -0.3, 0.05)
    assert beam.angles_at(99) is None
    assert beam.angles_at(100) == (0.1, 0.2) and beam.angles_at(299) == (0.1, 0.2)
    assert beam.angles_at(300) is None
    beam.forget_before(400)
    assert beam.angles_at(450) is None and beam.angles_at(10_000) == (-0.3, 0.05)
    beam.add(20_000, False, -0.3, 0.05)
    beam.add(30_000_000, True, 0.1, 0.0, 0.5, -0.2)          # a sweep: the angles move on at its rates
    assert beam.angles_at(130_000_000) == pytest.approx((0.15, -0.02))


def test_a_late_camera_skips_the_instants_that_have_passed():
    t0, frames = 1_000 * PERIOD_NS, 10
    assert next_capture(3, t0 + 2 * PERIOD_NS, t0, PERIOD_NS, frames) == (3, 0)       # early: wait for it
    assert next_capture(3, t0 + 3 * PERIOD_NS, t0, PERIOD_NS, frames) == (3, 0)       # on time
    assert next_capture(3, t0 + 6 * PERIOD_NS - 1, t0, PERIOD_NS, frames) == (5, 2)   # late: the newest passed
    assert next_capture(9, t0 + 10 * PERIOD_NS, t0, PERIOD_NS, frames) == (None, 1)   # the run is over
    assert next_capture(10, t0 + 10 * PERIOD_NS, t0, PERIOD_NS, frames) == (None, 0)


def start_camera(env, *parameters: str) -> Process:
    defaults = ['scale:=0.25', f'rate_hz:={RATE_HZ}', 'wait_for_subscribers:=1', 'start_delay_s:=0.3']
    arguments = [item for parameter in (*defaults, *parameters) for item in ('-p', parameter)]
    return Process([find_executable('weed_sim', 'sim_camera_node'), '--ros-args', *arguments], env)


def subscribe(peer: DiagnosticsPeer) -> dict[str, list]:
    received = defaultdict(list)
    for topic, kind in TOPICS.items():
        peer.node.create_subscription(kind, topic, received[topic].append, publisher_qos(depth=50))
    return received


def test_the_node_publishes_the_cameras_topics_and_the_moving_beds_truth(env, ros_domain_id):
    node = start_camera(env, 'duration_s:=2.0', 'hold_s:=1.5', f'speed_m_s:={SPEED_M_S}', 'seed:=3')
    with DiagnosticsPeer() as peer:
        received = subscribe(peer)
        peer.spin_until(lambda: node.popen.poll() is not None, timeout=40, explain=lambda: node.output)
        ended_ns = time.time_ns()
        diagnostics = peer.values('/sim_camera')
    assert node.wait() == 0
    lefts, rights = received['/stereo/left/image_rect'], received['/stereo/right/image_rect']
    assert lefts and all((m.width, m.height, m.encoding) == (320, 200, 'rgb8') for m in lefts + rights)
    assert {m.header.frame_id for m in lefts} == {'oak_left_camera_optical_frame'}
    info_left, info_right = received['/stereo/left/camera_info'][0], received['/stereo/right/camera_info'][0]
    fx = info_left.p[0]
    assert fx == pytest.approx(CAMERA.stereo.fx) and info_left.p[3] == 0.0
    assert info_right.p[3] == pytest.approx(-fx * CAMERA.stereo.baseline_m)   # ROS layout: right P[3] = -fx*B
    stamps = [stamp_ns(m.header) for m in lefts]
    for topic in TOPICS:
        assert [stamp_ns(m.header) for m in received[topic]] == stamps, topic
    steps = np.diff(stamps)
    assert (steps > 0).all() and (steps % PERIOD_NS == 0).all()   # on the capture grid; a late frame skips
    assert len(stamps) >= 8 and stamps[-1] - stamps[0] <= 9 * PERIOD_NS   # 2 s at 5 Hz: captures 0 to 9
    assert ended_ns - stamps[-1] > 1.5e9   # it held on after the last capture, then exited 0
    # The bed moves along the camera's +x (straight down: world +x) by speed * dt between captures.
    truths = received['/ground_truth/targets']
    assert all(t.laser_frame_id == '' and t.header.frame_id == 'oak_left_camera_optical_frame' for t in truths)
    positions = [{t.track_id: t.position_camera for t in msg.targets + msg.crops} for msg in truths]
    moved = 0
    for (earlier, later), dt_ns in zip(zip(positions, positions[1:]), steps):
        for track, p in earlier.items():
            if track in later:
                q = later[track]
                assert q.x - p.x == pytest.approx(SPEED_M_S * dt_ns / 1e9, abs=1e-9)
                assert (q.y, q.z) == pytest.approx((p.y, p.z), abs=1e-9)
                moved += 1
    assert moved > 10
    weeds = [t for msg in truths for t in msg.targets]
    assert weeds and all(t.aim_method == 'truth' and 0.005 < t.radius < 0.15 for t in weeds)
    assert int(diagnostics['frames published total']) >= 1 and 'render median (ms)' in diagnostics


def _redness(image: Image, point_camera) -> int:
    """The strongest red over green in a small window around a point's pixel in the left image."""
    u, v = np.round(CAMERA.stereo.project(point_camera)).astype(int)
    window = image_to_numpy(image)[v - 3:v + 4, u - 6:u + 7].astype(int)
    return int((window[..., 0] - window[..., 1]).max())


def test_a_reported_beam_shows_its_spot_while_it_is_on(env, ros_domain_id):
    node = start_camera(env, 'duration_s:=4.0', 'hold_s:=0.5', 'speed_m_s:=0.0', 'seed:=4')
    aim = np.array([0.0, 0.0, CAMERA.height_m])   # the soil straight below the camera
    pan, tilt = LaserUnit().angles_towards(aim)
    with DiagnosticsPeer() as peer:
        received = subscribe(peer)
        beam = peer.node.create_publisher(LaserBeam, '/laser_sim/beam', LATCHED_QOS)
        lefts = received['/stereo/left/image_rect']

        def report(on: bool, reason: str = '') -> int:
            msg = LaserBeam(on=on, pan=pan, tilt=tilt, reason=reason)
            msg.header.frame_id = 'laser_link'
            msg.header.stamp = peer.node.get_clock().now().to_msg()
            beam.publish(msg)
            return stamp_ns(msg.header)

        peer.spin_until(lambda: len(lefts) >= 2, timeout=30, explain=lambda: node.output)
        on_ns = report(True)
        peer.spin_until(lambda: stamp_ns(lefts[-1].header) > on_ns + 1.1e9, timeout=10)
        off_ns = report(False, 'stop')
        peer.spin_until(lambda: node.popen.poll() is not None, timeout=20, explain=lambda: node.output)
    assert node.wait() == 0
    before = [m for m in lefts if stamp_ns(m.header) < on_ns]
    during = [m for m in lefts if on_ns + PERIOD_NS < stamp_ns(m.header) < off_ns]
    after = [m for m in lefts if stamp_ns(m.header) > off_ns + PERIOD_NS]
    assert before and len(during) >= 3 and after
    assert all(_redness(m, aim) > 70 for m in during)
    assert all(_redness(m, aim) < 50 for m in before + after)
