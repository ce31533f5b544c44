"""The frame gate: admission control at the pipeline's entrance.

Its core (grouping by stamp, frames in flight) without ROS; then the node as a process, fed captures
faster than a fake pipeline (this test) releases them.
"""
from __future__ import annotations

from pathlib import Path
import time

from rclpy.serialization import serialize_message
from sensor_msgs.msg import CameraInfo, Image
from stereo_msgs.msg import DisparityImage
import yaml

from weed_bringup.frame_gate import InFlight, PARAMETERS, STREAMS
from weed_common.ament import find_executable
from weed_common.cdr import header_stamp_ns, same_payload
from weed_common.qos import publisher_qos
from weed_common.testing import DiagnosticsPeer, Process
from weed_msgs.msg import WeedDetectionArray, WeedTargetArray

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'frame_gate.yaml'
GATE = '/frame_gate'
SECOND = 1_000_000_000
RIGHT_IMAGE = 1   # index of camera/right/image_rect in STREAMS


def test_yaml_defaults_match_the_declared_parameters():
    values = yaml.safe_load(CONFIG.read_text())['frame_gate']['ros__parameters']
    flat = {**{k: v for k, v in values.items() if k != 'expect_subscribers'},
            **{f'expect_subscribers.{k}': v for k, v in values['expect_subscribers'].items()}}
    assert flat == {spec.name: spec.default for spec in PARAMETERS}
    # The robot: the next frame goes in while WLS and the localizer finish one, once detector and disparity are free.
    assert values['max_in_flight'] == 2 and values['wait_for_first_stages'] is True


# --- the core -------------------------------------------------------------------------------------
def test_frames_in_flight_are_limited_and_released_by_completion_or_timeout():
    in_flight = InFlight(limit=2, release_after_ns=5 * SECOND)
    assert in_flight.admit(10, now_ns=0) and in_flight.admit(20, now_ns=1 * SECOND)
    assert not in_flight.admit(30, now_ns=2 * SECOND)     # two in flight: the limit
    # The targets of frame 20: it is out, and frame 10 (older) was lost on the way.
    assert in_flight.complete(20) == (True, 1) and len(in_flight) == 0
    assert in_flight.complete(20) == (False, 0)           # a repeat releases nothing
    assert in_flight.admit(40, now_ns=3 * SECOND)
    assert in_flight.expire(now_ns=8 * SECOND - 1) == (0, 0)
    assert in_flight.expire(now_ns=8 * SECOND) == (1, 0) and len(in_flight) == 0


DETECTOR, DISPARITY = 0, 1   # the first stages, in FIRST_STAGE_OUTPUTS order


def pipelined(limit: int = 2) -> InFlight:
    return InFlight(limit, release_after_ns=10 * SECOND, first_stages=2, first_stages_release_after_ns=3 * SECOND)


def test_a_frame_goes_in_once_both_first_stages_put_out_the_one_before_while_the_last_stages_work_on_it():
    in_flight = pipelined()
    assert in_flight.admit(10, now_ns=0)
    assert not in_flight.admit(20, now_ns=1)                  # detector and disparity are on frame 10
    in_flight.first_stage_output(DETECTOR, 10)
    assert not in_flight.admit(20, now_ns=2)                  # the disparity node is still on it
    in_flight.first_stage_output(DISPARITY, 10)
    assert in_flight.in_first_stages == 0
    assert in_flight.admit(20, now_ns=3) and len(in_flight) == 2   # frame 10 in WLS or the localizer
    in_flight.first_stage_output(DISPARITY, 20)
    in_flight.first_stage_output(DETECTOR, 20)
    # Both first stages free, but two frames inside: the limit holds, never a growing queue behind WLS.
    assert not in_flight.admit(30, now_ns=4)
    assert in_flight.complete(10) == (True, 0)
    assert in_flight.admit(30, now_ns=5) and len(in_flight) == 2


def test_a_first_stage_output_of_a_newer_frame_or_its_targets_free_the_first_stages_of_the_older_ones():
    in_flight = pipelined(limit=0)
    assert in_flight.admit(10, now_ns=0)
    in_flight.first_stage_output(DETECTOR, 10)
    in_flight.first_stage_output(DISPARITY, 10)
    assert in_flight.admit(20, now_ns=1)
    in_flight.first_stage_output(DETECTOR, 30)                # a newer frame than any admitted: 20 is done there
    in_flight.first_stage_output(DISPARITY, 20)
    assert in_flight.in_first_stages == 0 and in_flight.admit(40, now_ns=2)
    assert in_flight.complete(40) == (True, 2)                # its targets: every older frame is through too
    assert in_flight.in_first_stages == 0 and len(in_flight) == 0


def test_a_frame_a_first_stage_never_puts_out_holds_the_next_only_until_its_own_timeout():
    in_flight = pipelined()
    assert in_flight.admit(10, now_ns=0)
    in_flight.first_stage_output(DISPARITY, 10)               # the detector dropped frame 10
    assert in_flight.expire(now_ns=3 * SECOND - 1) == (0, 0) and not in_flight.admit(20, now_ns=3 * SECOND - 1)
    assert in_flight.expire(now_ns=3 * SECOND) == (0, 1)
    assert len(in_flight) == 1                                # still in flight: its targets may yet come
    assert in_flight.admit(20, now_ns=3 * SECOND)
    in_flight.first_stage_output(DETECTOR, 20)
    in_flight.first_stage_output(DISPARITY, 20)
    assert in_flight.complete(20) == (True, 1) and len(in_flight) == 0   # frame 10 was lost on the way
    # A frame lost in both first stages and downstream: released from flight, counted once.
    stuck = pipelined()
    assert stuck.admit(50, now_ns=0)
    assert stuck.expire(now_ns=10 * SECOND) == (1, 0) and stuck.in_first_stages == 0 and len(stuck) == 0


def test_one_in_flight_waits_for_the_targets_even_with_the_first_stages_free():
    in_flight = pipelined(limit=1)
    assert in_flight.admit(10, now_ns=0)
    in_flight.first_stage_output(DETECTOR, 10)
    in_flight.first_stage_output(DISPARITY, 10)
    assert not in_flight.admit(20, now_ns=1)
    assert in_flight.complete(10) == (True, 0) and in_flight.admit(20, now_ns=2)


def test_no_limit_admits_every_frame():
    in_flight = InFlight(limit=0, release_after_ns=SECOND)
    assert all(in_flight.admit(stamp, now_ns=0) for stamp in range(1000))


# --- the node ---------------------------------------------------------------------------------------
def capture_messages(stamp_ns: int) -> list[bytes]:
    """One capture's four messages, serialized, in STREAMS order; pixels and calibration differ per capture."""
    sec, nanosec = divmod(stamp_ns, SECOND)
    messages = []
    for index, (_, _, _, kind) in enumerate(STREAMS):
        if kind is Image:
            message = Image(height=2, width=3, encoding='rgb8', step=9,
                            data=bytes((stamp_ns + index + i) % 256 for i in range(18)))
        else:
            message = CameraInfo(height=2, width=3, k=[float(stamp_ns % 1000), 0.0, 1.5, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0])
        message.header.stamp.sec, message.header.stamp.nanosec = sec, nanosec
        message.header.frame_id = 'left_optical_frame' if index % 2 == 0 else 'right_optical_frame'
        messages.append(serialize_message(message))
    return messages


class FakeCameraAndPipeline:
    """Publishes captures to the gate's inputs and completions to weeds/targets; collects what the gate forwards."""

    def __init__(self, peer: DiagnosticsPeer,
                 first_stage_topics: tuple[str, str] = ('/detections', '/stereo/disparity'),
                 targets_topic: str = '/weeds/targets') -> None:
        self.peer = peer
        self.publishers = [peer.publisher(kind, f'/{source}') for _, source, _, kind in STREAMS]
        self.targets = peer.publisher(WeedTargetArray, targets_topic)
        self.first_stages = [peer.publisher(kind, topic)
                             for topic, kind in zip(first_stage_topics, (WeedDetectionArray, DisparityImage))]
        self.published: dict[int, list[bytes]] = {}
        self.forwarded: dict[int, dict[str, bytes]] = {}   # capture stamp -> output topic -> bytes
        self.first_receipt: dict[int, float] = {}           # capture stamp -> monotonic time (s)
        self.subscriptions = [
            peer.node.create_subscription(kind, f'/{output}', lambda data, topic=output: self._on_output(topic, data),
                                          publisher_qos(depth=100), raw=True)
            for _, _, output, kind in STREAMS]

    def _on_output(self, topic: str, data: bytes) -> None:
        stamp = header_stamp_ns(data)
        self.first_receipt.setdefault(stamp, time.monotonic())
        self.forwarded.setdefault(stamp, {})[topic] = data

    def wait_connected(self, gate: Process, first_stages: bool = False) -> None:
        """Both ends of each of the gate's topics matched: nothing published from here on is lost to discovery."""
        for _, source, output, _ in STREAMS:
            gate.wait_for_line(f'/{source}: publisher connected')
            gate.wait_for_line(f'/{output}: subscriber connected')
        inputs = [self.targets, *(self.first_stages if first_stages else ())]
        for publisher in inputs:
            gate.wait_for_line(f'{publisher.topic_name}: publisher connected')
        self.peer.spin_until(lambda: all(p.get_subscription_count() for p in [*self.publishers, *inputs])
                             and all(s.get_publisher_count() for s in self.subscriptions))

    def capture(self, stamp_ns: int, skip: tuple[int, ...] = ()) -> None:
        self.published[stamp_ns] = capture_messages(stamp_ns)
        for index, (publisher, data) in enumerate(zip(self.publishers, self.published[stamp_ns])):
            if index not in skip:
                publisher.publish(data)

    def first_stages_out(self, stamp_ns: int, stages: tuple[int, ...] = (0, 1)) -> None:
        """What the detector and the disparity node publish once done with a frame, with the capture stamp."""
        for stage in stages:
            message = (WeedDetectionArray, DisparityImage)[stage]()
            message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp_ns, SECOND)
            self.first_stages[stage].publish(message)

    def complete(self, stamp_ns: int) -> None:
        """What the localizer publishes once a frame is through: its targets, with the capture stamp."""
        array = WeedTargetArray()
        array.header.stamp.sec, array.header.stamp.nanosec = divmod(stamp_ns, SECOND)
        self.targets.publish(array)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        self.peer.spin_until(lambda: time.monotonic() >= end, timeout=seconds + 5)

    def forwarded_whole(self) -> list[int]:
        """Stamps of the captures forwarded, each checked: all four topics, the bytes as published."""
        for stamp, by_topic in self.forwarded.items():
            assert sorted(by_topic) == sorted(output for _, _, output, _ in STREAMS), stamp
            for (_, _, output, _), published in zip(STREAMS, self.published[stamp]):
                assert same_payload(published, by_topic[output]), (stamp, output)
        return sorted(self.forwarded)


def start_gate(env, *arguments: str, remaps: tuple[str, ...] = ()) -> Process:
    # Reliable inputs (the replay's qos_overrides convention), so that the test counts the gate's decisions,
    # not a loaded machine's losses.
    lossless = [f'qos_overrides./{source}.subscription.reliability:=reliable' for _, source, _, _ in STREAMS]
    ros_args = [item for argument in (*arguments, *lossless) for item in ('-p', argument)]
    ros_args += [item for remap in remaps for item in ('-r', remap)]
    return Process([find_executable('weed_bringup', 'frame_gate'), '--ros-args', *ros_args], env)


def wait_for_counts(peer: DiagnosticsPeer, expected: dict[str, int], timeout: float = 10.0) -> dict[str, str]:
    """Spin until the gate's /diagnostics totals are `expected` (a missing key counts 0); its last values."""
    def counts() -> dict[str, int]:
        values = peer.values(GATE)
        return {key: int(values.get(f'{key} total', 0)) for key in expected}

    peer.spin_until(lambda: counts() == expected, timeout=timeout,
                    explain=lambda: f'{counts()} != {expected}; {peer.values(GATE)}')
    return peer.values(GATE)


def test_one_frame_in_flight_and_no_targets_lets_the_next_through_only_after_the_timeout(env, ros_domain_id):
    gate = start_gate(env, 'max_in_flight:=1', 'release_after_s:=0.5')
    with DiagnosticsPeer() as peer:
        fake = FakeCameraAndPipeline(peer)
        fake.wait_connected(gate)
        stamps = [1000 * SECOND + i * SECOND // 10 for i in range(15)]
        for stamp in stamps:                          # 10 Hz for 1.5 s, three times the release time
            fake.capture(stamp)
            fake.spin_for(0.1)
        fake.spin_for(0.3)
        forwarded = fake.forwarded_whole()
        assert forwarded[0] == stamps[0] and stamps[1] not in forwarded, forwarded
        assert 2 <= len(forwarded) <= 4, forwarded    # one each 0.5 s (and the next capture after it)
        receipts = [fake.first_receipt[stamp] for stamp in forwarded]
        assert all(later - earlier >= 0.4 for earlier, later in zip(receipts, receipts[1:])), receipts
        # Every frame is released by the timeout: none got targets (also the last, by the timer, no capture after it).
        values = wait_for_counts(peer, {'captures in': 15, 'frames forwarded': len(forwarded),
                                        'frames dropped (busy)': 15 - len(forwarded),
                                        'frames released by timeout': len(forwarded), 'frames completed': 0})
        assert values['frames in flight'] == '0' and values['max in flight'] == '1'
    assert gate.stop() == 0, gate.output


def test_the_targets_of_the_frame_in_flight_release_it_at_once(env, ros_domain_id):
    gate = start_gate(env, 'max_in_flight:=1', 'release_after_s:=60.0')   # only the targets release a frame
    with DiagnosticsPeer() as peer:
        fake = FakeCameraAndPipeline(peer)
        fake.wait_connected(gate)
        first = 2000 * SECOND
        fake.capture(first)
        peer.spin_until(lambda: first in fake.forwarded)
        fake.capture(first + 1)                       # the pipeline is busy with the first
        wait_for_counts(peer, {'frames forwarded': 1, 'frames dropped (busy)': 1})
        fake.complete(first)
        released = time.monotonic()
        stamp = first + 1
        while len(fake.forwarded) < 2:                # the camera goes on at 10 Hz: a capture soon passes
            assert time.monotonic() - released < 5.0, 'no capture passed after the targets came'
            stamp += 1
            fake.capture(stamp)
            fake.spin_for(0.1)
        assert len(fake.forwarded_whole()) == 2
        # Captures first .. stamp: two forwarded, the others dropped while a frame was in flight.
        values = wait_for_counts(peer, {'captures in': stamp - first + 1, 'frames forwarded': 2, 'frames completed': 1,
                                        'frames dropped (busy)': stamp - first - 1, 'frames released by timeout': 0})
        assert values['frames in flight'] == '1'
    assert gate.stop() == 0, gate.output


def test_no_limit_passes_every_whole_capture_and_never_a_partial_one(env, ros_domain_id):
    gate = start_gate(env, 'max_in_flight:=0', 'wait_for_first_stages:=false')
    with DiagnosticsPeer() as peer:
        fake = FakeCameraAndPipeline(peer)
        fake.wait_connected(gate)
        stamps = [3000 * SECOND + i * SECOND // 30 for i in range(11)]
        partial = stamps[5]
        for stamp in stamps:                          # faster than any pipeline: 30 Hz
            fake.capture(stamp, skip=(RIGHT_IMAGE,) if stamp == partial else ())
            fake.spin_for(0.02)
        whole = [stamp for stamp in stamps if stamp != partial]
        peer.spin_until(lambda: len(fake.forwarded) >= len(whole), explain=lambda: f'{sorted(fake.forwarded)}')
        fake.spin_for(0.2)
        assert fake.forwarded_whole() == whole        # the partial capture: not one of its messages
        values = wait_for_counts(peer, {'captures in': 10, 'frames forwarded': 10, 'frames dropped (busy)': 0,
                                        'unpaired messages dropped': len(STREAMS) - 1})
        assert values['max in flight'] == 'no limit' and values['frames in flight'] == '10'
    assert gate.stop() == 0, gate.output


def test_a_lossless_gate_holds_the_captures_that_find_the_pipeline_full_and_lets_them_in_as_frames_come_out(
        env, ros_domain_id):
    gate = start_gate(env, 'max_in_flight:=2', 'max_waiting:=100', 'release_after_s:=60.0',
                      'wait_for_first_stages:=false')   # as lossless.yaml
    with DiagnosticsPeer() as peer:
        fake = FakeCameraAndPipeline(peer)
        fake.wait_connected(gate)
        stamps = [4000 * SECOND + i * SECOND // 30 for i in range(8)]
        for stamp in stamps:                          # faster than the pipeline: 30 Hz
            fake.capture(stamp)
            fake.spin_for(0.02)
        values = wait_for_counts(peer, {'captures in': 8, 'frames forwarded': 2})
        assert sorted(fake.forwarded) == stamps[:2] and values['frames waiting'] == '6'
        for stamp in stamps:                          # the pipeline puts out one frame at a time, in order
            peer.spin_until(lambda stamp=stamp: stamp in fake.forwarded, explain=lambda: f'{sorted(fake.forwarded)}')
            fake.complete(stamp)
        values = wait_for_counts(peer, {'frames forwarded': 8, 'frames completed': 8, 'frames dropped (busy)': 0})
        assert fake.forwarded_whole() == stamps
        assert sorted(stamps, key=fake.first_receipt.get) == stamps    # forwarded in capture order
        assert values['frames waiting'] == '0' and values['frames in flight'] == '0'
    assert gate.stop() == 0, gate.output


def test_the_next_frame_goes_in_once_detector_and_disparity_put_out_the_one_before_on_remapped_topics(
        env, ros_domain_id):
    remapped = ('/robot/detections', '/robot/disparity')
    gate = start_gate(env, 'max_in_flight:=2', 'release_after_s:=60.0', 'first_stages_release_after_s:=60.0',
                      remaps=(f'detections:={remapped[0]}', f'stereo/disparity:={remapped[1]}',
                              'weeds/targets:=/robot/targets'))
    with DiagnosticsPeer() as peer:
        fake = FakeCameraAndPipeline(peer, first_stage_topics=remapped, targets_topic='/robot/targets')
        fake.wait_connected(gate, first_stages=True)
        stamp = 5000 * SECOND

        def capture_until_forwarded(count: int) -> None:
            """The camera goes on at 20 Hz until the gate has forwarded `count` frames."""
            nonlocal stamp
            deadline = time.monotonic() + 10.0
            while len(fake.forwarded) < count:
                assert time.monotonic() < deadline, f'only {sorted(fake.forwarded)} forwarded'
                stamp += SECOND // 20
                fake.capture(stamp)
                fake.spin_for(0.05)

        capture_until_forwarded(1)
        first = max(fake.forwarded)
        for _ in range(3):                            # detector and disparity are on the first frame
            stamp += SECOND // 20
            fake.capture(stamp)
            fake.spin_for(0.05)
        fake.first_stages_out(first, stages=(0,))     # the detector is done; the disparity node is not
        fake.spin_for(0.3)
        assert sorted(fake.forwarded) == [first]
        fake.first_stages_out(first, stages=(1,))
        capture_until_forwarded(2)                    # no targets yet: the first frame is in WLS
        second = max(fake.forwarded)
        fake.first_stages_out(second)
        for _ in range(5):                            # two in flight: the limit, first stages free or not
            stamp += SECOND // 20
            fake.capture(stamp)
            fake.spin_for(0.05)
        assert sorted(fake.forwarded) == [first, second]
        values = wait_for_counts(peer, {'frames forwarded': 2, 'frames completed': 0})
        assert values['frames in flight'] == '2' and values['frames in the first stages'] == '0'
        fake.complete(first)
        capture_until_forwarded(3)
        assert len(fake.forwarded_whole()) == 3
        values = wait_for_counts(peer, {'frames forwarded': 3, 'frames completed': 1,
                                        'first stages released by timeout': 0, 'frames released by timeout': 0})
        assert values['waits for first stages'] == 'yes'
    assert gate.stop() == 0, gate.output


def test_an_invalid_limit_is_refused_at_start(env):
    gate = start_gate(env, 'max_in_flight:=-1')
    assert gate.wait(30) == 2
    assert 'invalid parameter' in gate.output and 'max_in_flight' in gate.output
