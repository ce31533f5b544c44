"""Full-graph system tests: the main command replays the simulated bags through every node.

Each node is its own process, and what the graph recorded is held against the bags' exact ground truth.

Each replay runs once for the module; the tests read its recorded
bag. The simulated bags carry, with each left image's stamp (its capture time), `/ground_truth/targets`:
per weed (crops apart, in `crops`) its class, the tight box of its visible pixels and its base in the left
optical frame at that instant (on the belt of sim_conveyor, where the plant was when the frame was taken).
The ground truth has no laser-frame position: it is the camera one through the hand-eye calibration the
localizer runs with.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Image
from stereo_msgs.msg import DisparityImage

from localizer.hand_eye import HandEye
from localizer.node import default_hand_eye_file
from weed_bag.testing import BUNDLED_BAGS, messages_by_topic
from weed_bringup.pipeline import DEFAULT_BAG
from weed_common.ament import find_executable
from weed_common.cdr import same_payload
from weed_common.stereo import box_iou
from weed_common.sync import stamp_ns
from weed_common.testing import Process, reserved_domain_id, ros_env
from weed_msgs.msg import LaserState, WeedDetectionArray, WeedTarget, WeedTargetArray

CONVEYOR_BAG = BUNDLED_BAGS / 'sim_conveyor'
# The detection convention of the project's evaluation (weed_eval.accuracy): a weed is found when a
# target's box overlaps its true box at IoU >= 0.5.
MIN_IOU = 0.5
# Generous: a loaded machine (another test run beside this one) slows every node, and no test asserts timing.
REPLAY_TIMEOUT_S = 240.0
# What each stage publishes per frame, with the frame's capture stamp.
STAGE_OUTPUTS = {'/detections': WeedDetectionArray, '/stereo/disparity': DisparityImage,
                 '/stereo/disparity_refined': DisparityImage, '/weeds/targets': WeedTargetArray}
# Busy processes beside the loaded replay: one per core of the 2-core machines this runs on.
BUSY_PROCESSES = 2


@dataclass
class Replay:
    """One run of the main command: its output folder, what it printed, and the played and recorded bags."""

    output: Path
    printed: str = field(repr=False)                    # kept out of failure reports: thousands of lines
    played: dict[str, list[bytes]] = field(repr=False)
    recorded: dict[str, list[bytes]] = field(repr=False)

    def recorded_as(self, topic: str, kind) -> list:
        return [deserialize_message(data, kind) for data in self.recorded.get(topic, [])]

    def frame_stamps(self) -> list[int]:
        return [stamp_ns(deserialize_message(data, Image).header) for data in self.played['/stereo/left/image_rect']]

    def target_arrays(self) -> dict[int, WeedTargetArray]:
        """The pipeline's target arrays by capture stamp (ns)."""
        return {stamp_ns(array.header): array for array in self.recorded_as('/weeds/targets', WeedTargetArray)}

    def true_weeds(self) -> dict[int, list[WeedTarget]]:
        """The ground truth's weeds (its `targets`; crops are its `crops`) by capture stamp (ns)."""
        truth = (deserialize_message(data, WeedTargetArray) for data in self.played['/ground_truth/targets'])
        return {stamp_ns(array.header): list(array.targets) for array in truth}

    def diagnostics(self, node: str) -> dict[str, str]:
        """The newest value of each key that `node` (e.g. '/wls_refiner') reported on /diagnostics."""
        return {value.key: value.value for array in self.recorded_as('/diagnostics', DiagnosticArray)
                for status in array.status if status.name == node for value in status.values}

    def stage_stamps(self, topic: str) -> list[int]:
        """The capture stamps of what a stage published on `topic`, in the order the recorder got them."""
        return [stamp_ns(message.header) for message in self.recorded_as(topic, STAGE_OUTPUTS[topic])]

    def frame_losses(self) -> str:
        """Where frames went missing, for a failure message.

        A synchroniser's drops, the gate's, or the graph stopping before the detector was done (its
        /diagnostics lag up to a second behind).
        """
        counters = {'/frame_gate': 'frames dropped (busy) total', '/detector': 'detection arrays out total',
                    '/disparity': 'unpaired frames dropped total', '/wls_refiner': 'unpaired inputs dropped total',
                    '/localizer': 'unpaired inputs dropped total'}
        return ', '.join(f'{node} {key}: {self.diagnostics(node).get(key, 0)}' for node, key in counters.items())


def replay(output: Path, bag: Path | None = None) -> Replay:
    """The main command on `bag` (None: its default) in a ROS domain of its own; fails with main's output."""
    # The conftest's env fixture is per test; a module's replay reserves its domain the same way, loopback only.
    with reserved_domain_id() as domain_id:
        main = Process([find_executable('weed_bringup', 'main'), *(['--bag', bag] if bag else []), '--output', output],
                       ros_env(domain_id))
        assert main.wait(REPLAY_TIMEOUT_S) == 0, main.output
    played = bag or BUNDLED_BAGS.parent / DEFAULT_BAG
    return Replay(output, main.output, messages_by_topic(played), messages_by_topic(output / 'bag'))


@pytest.fixture(scope='module')
def static_replay(tmp_path_factory) -> Replay:
    # The README's command as it stands: with no --bag, main replays the bundled sim_static_300mm.
    assert Path(DEFAULT_BAG).name == 'sim_static_300mm'
    return replay(tmp_path_factory.mktemp('static'))


@pytest.fixture(scope='module')
def conveyor_replay(tmp_path_factory) -> Replay:
    return replay(tmp_path_factory.mktemp('conveyor'), CONVEYOR_BAG)


@pytest.fixture(scope='module')
def conveyor_replay_under_load(tmp_path_factory) -> Replay:
    """The conveyor replay again, with a busy process per core beside it (as another test run would be)."""
    busy = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(BUSY_PROCESSES)]
    try:
        return replay(tmp_path_factory.mktemp('conveyor_loaded'), CONVEYOR_BAG)
    finally:
        for process in busy:
            process.kill()
            process.wait()


@pytest.fixture(scope='module')
def hand_eye() -> HandEye:
    # The replay graph leaves the localizer's hand_eye_file empty: the package's example calibration.
    return HandEye.load(default_hand_eye_file())


def box_of(target: WeedTarget) -> tuple[float, float, float, float]:
    return target.x_min, target.y_min, target.x_max, target.y_max


def xyz(point) -> np.ndarray:
    return np.array([point.x, point.y, point.z])


@dataclass(frozen=True)
class Match:
    stamp_ns: int
    found: WeedTarget
    truth: WeedTarget


def match_by_box(stamp: int, found: list[WeedTarget], weeds: list[WeedTarget]) -> list[Match]:
    """One-to-one pairs of a frame's targets and true weeds, the highest box IoU first, at IoU >= MIN_IOU.

    By box, not by nearest 3D position: a user judges "found" by the box drawn around the weed, and the 3D
    error of a found weed then measures the localisation alone. Nearest-position matching mixes the two:
    some bases here stand 16-40 mm apart, and in each frame of sim_static_300mm 2 or 3 of the 6 matched
    targets (the crabgrass, a Canada thistle, once the barnyard grass) lie nearer another plant's base than
    their own (measured), so they would be paired with the wrong plant and their error hidden.
    """
    pairs = sorted(((box_iou(box_of(f), box_of(w)), i, j) for i, f in enumerate(found) for j, w in enumerate(weeds)),
                   key=lambda pair: pair[0], reverse=True)
    used_found: set[int] = set()
    used_weeds: set[int] = set()
    matches = []
    for iou, i, j in pairs:
        if iou < MIN_IOU:
            break
        if i not in used_found and j not in used_weeds:
            used_found.add(i)
            used_weeds.add(j)
            matches.append(Match(stamp, found[i], weeds[j]))
    return matches


@dataclass
class FrameAccuracy:
    """One published frame's targets against the ground truth of the same frame."""

    stamp_ns: int
    weeds: int                 # true weeds in the frame
    matches: list[Match] = field(repr=False)
    camera_errors_mm: np.ndarray
    laser_errors_mm: np.ndarray

    @property
    def found(self) -> int:
        return len(self.matches)

    @property
    def wrong_classes(self) -> int:
        return sum((m.found.class_id, m.found.label) != (m.truth.class_id, m.truth.label) for m in self.matches)


def frame_accuracies(replay: Replay, hand_eye: HandEye) -> list[FrameAccuracy]:
    """Per published frame (every frame of the bag: a replay is lossless), in stamp order."""
    truth = replay.true_weeds()
    frames = []
    for stamp, array in sorted(replay.target_arrays().items()):
        assert stamp in truth, f'a target array stamped {stamp} ns, which is no frame of the bag'
        matches = match_by_box(stamp, list(array.targets), truth[stamp])
        camera = [np.linalg.norm(xyz(m.found.position_camera) - xyz(m.truth.position_camera)) for m in matches]
        laser = [np.linalg.norm(xyz(m.found.position_laser) - hand_eye.to_laser(xyz(m.truth.position_camera)))
                 for m in matches]
        frames.append(FrameAccuracy(stamp, len(truth[stamp]), matches, np.array(camera) * 1000,
                                    np.array(laser) * 1000))
    assert frames, f'no target array came out; {replay.frame_losses()}'
    return frames


def assert_frames_of_the_bag(replay: Replay, hand_eye: HandEye) -> None:
    """Each target array names the left image's frame and the calibration's laser frame."""
    left_frame = deserialize_message(replay.played['/stereo/left/image_rect'][0], Image).header.frame_id
    for array in replay.target_arrays().values():
        assert (array.header.frame_id, array.laser_frame_id) == (left_frame, hand_eye.parent_frame)


def test_main_replays_the_bundled_bag_through_the_graph(static_replay):
    summary = (static_replay.output / 'summary.md').read_text()
    played, recorded = static_replay.played, static_replay.recorded
    for topic, payloads in played.items():
        assert f'| {topic} |' in summary
        assert len(recorded[topic]) == len(payloads), topic
        assert all(map(same_payload, payloads, recorded[topic])), topic
    assert 'topic_monitor' in static_replay.printed and '/stereo/left/image_rect: ' in static_replay.printed
    assert 'all nodes stopped (status 0)' in static_replay.printed
    # The graph started without waiting out a timeout: the frame gate found every subscriber it expects
    # (the topic monitor's among them) and the player its subscribers.
    assert 'fewer subscribers than expected' not in static_replay.printed
    assert 'playing although nobody subscribes' not in static_replay.printed
    # Every frame went through detector, disparity, WLS and localizer, with the capture stamp.
    stamps = static_replay.frame_stamps()
    for topic in ('/detections', '/stereo/disparity', '/stereo/disparity_refined', '/weeds/targets', '/weeds/poses'):
        assert len(recorded[topic]) == len(stamps), f'{topic}; {static_replay.frame_losses()}'
    arrays = static_replay.recorded_as('/weeds/targets', WeedTargetArray)
    assert [stamp_ns(a.header) for a in arrays] == stamps
    # The printed targets, one line each, the pictures, and the laser: it fired, and is off at the end.
    assert static_replay.printed.count(' mm in laser_link ') == sum(len(a.targets) for a in arrays)
    assert len(list((static_replay.output / 'annotated').glob('frame_*.png'))) == len(stamps)
    states = static_replay.recorded_as('/laser/state', LaserState)
    assert any(s.firing for s in states) and not states[-1].firing
    assert '- laser: ' in summary and 'laser off at the end' in summary


# Measured on sim_static_300mm (320x200, fx 190 px: one pixel of disparity is 24 mm of depth at 0.3 m;
# 6 weeds and 2 crops a frame, 3 frames), identical in two runs: all 6 weeds found in each frame, 4 extra
# targets in all (a Canada thistle's box split in two, a second box on the barnyard grass), all 18 classes
# right. 3D error, the same in the camera and laser frames (the hand-eye transform is rigid): median 11.9 mm
# over the 3 frames, 11.8, 17.4 and 16.9 mm per frame; 16 of 18 within 25.0 mm, the other two the barnyard
# grass (its box spans half the image and holds other plants), 38.3 and 85.4 mm off in frames 1 and 2
# (8.7 mm in frame 0). Depth is the biased axis: 5-6 mm short (SGBM's disparity of the ground is 0.23 px
# too large).
def test_static_replay_finds_the_weeds_where_they_are(static_replay, hand_eye):
    assert_frames_of_the_bag(static_replay, hand_eye)
    for frame in frame_accuracies(static_replay, hand_eye):
        assert frame.found >= frame.weeds - 1, frame
        assert frame.wrong_classes <= 1, frame
        for errors in (frame.camera_errors_mm, frame.laser_errors_mm):
            assert np.median(errors) <= 20.0, frame
            assert np.sum(errors > 30.0) <= 1, frame


# Measured on sim_conveyor (belt at 50 mm/s along the camera's x, 6 frames at 10 Hz, 3 weeds a frame, one
# plant swapped at frame 3), all 6 frames out: weeds found 3, 2, 2, 3, 2, 3 a frame (a small Canada thistle
# is missed), one class wrong (frame 0: the thistle taken for a shepherd's purse). 3D error, the same in
# the camera and laser frames: median 7.8 mm over the 6 frames, 11.8, 15.8, 17.4, 7.4, 6.3 and 7.4 mm per
# frame, max 21.0 mm (a shepherd's purse cut by the image's top edge).
def test_conveyor_replay_finds_the_moving_weeds_where_they_were_at_capture(conveyor_replay, hand_eye):
    assert_frames_of_the_bag(conveyor_replay, hand_eye)
    for frame in frame_accuracies(conveyor_replay, hand_eye):
        assert frame.found >= frame.weeds - 1, frame
        assert frame.wrong_classes <= 1 and 2 * frame.wrong_classes < frame.found, frame
        for errors in (frame.camera_errors_mm, frame.laser_errors_mm):
            assert np.median(errors) <= 20.0, frame
            assert np.max(errors) <= 30.0, frame


def test_conveyor_tracks_keep_their_ids_and_move_with_the_belt(conveyor_replay, hand_eye):
    frames = frame_accuracies(conveyor_replay, hand_eye)
    losses = f'{len(frames)} frames came out; {conveyor_replay.frame_losses()}'
    by_weed: dict[int, list[WeedTarget]] = {}
    by_track: dict[int, list[WeedTarget]] = {}
    for match in (m for frame in frames for m in frame.matches):
        by_weed.setdefault(match.truth.track_id, []).append(match.found)
        by_track.setdefault(match.found.track_id, []).append(match.found)
    resightings = [(a.track_id, b.track_id) for history in by_weed.values() for a, b in zip(history, history[1:])]
    assert resightings, f'no weed found in two frames; {losses}'
    assert sum(a == b for a, b in resightings) >= 0.75 * len(resightings), resightings
    long_tracks = [history[-1] for history in by_track.values() if len(history) >= 3]
    assert long_tracks, f'no track seen in three frames; {losses}'
    belt = hand_eye.rotate_to_laser(belt_velocity(conveyor_replay))
    for target in long_tracks:
        # Along the belt only: depth (z) is the noisy axis at this resolution. A pixel is 1.6 mm on the
        # belt and frames are 0.1 s apart: a base keypoint that jitters by 2 px between two frames moves
        # the velocity by 32 mm/s, which the tracker's filter damps only over several frames.
        assert abs(target.velocity.x - belt[0]) <= 0.04, (target.velocity, belt)


def belt_velocity(replay: Replay) -> np.ndarray:
    """The belt's velocity (m/s, camera frame) from the ground truth.

    It is measured on the bases of the plants in the bag's first and last frames.
    """
    frames = sorted(replay.true_weeds().items())
    (first_ns, first), (last_ns, last) = frames[0], frames[-1]
    start = {t.track_id: xyz(t.position_camera) for t in first}
    return np.mean([(xyz(t.position_camera) - start[t.track_id]) / ((last_ns - first_ns) / 1e9)
                    for t in last if t.track_id in start], axis=0)


def targets_of(array: WeedTargetArray) -> dict[str, np.ndarray]:
    """What a frame's targets say about the frame alone (not what tracking made of the frames before)."""
    targets = list(array.targets)
    return {
        'classes': np.array([t.class_id for t in targets]),
        'scores': np.array([t.score for t in targets]),
        'boxes': np.array([box_of(t) for t in targets]).reshape(-1, 4),
        'camera': np.array([xyz(t.position_camera) for t in targets]).reshape(-1, 3),
        'laser': np.array([xyz(t.position_laser) for t in targets]).reshape(-1, 3),
        'depths': np.array([(t.depth, t.depth_spread) for t in targets]).reshape(-1, 2),
    }


# Measured: the frames both runs published were bit-identical (detector and SGBM on the CPU, WLS and the
# localizer are deterministic); tolerances of 1 um and 1e-3 px only allow for a platform's rounding.
def test_a_loaded_machine_changes_no_target_of_the_conveyor_replay(conveyor_replay, conveyor_replay_under_load):
    first, second = conveyor_replay.target_arrays(), conveyor_replay_under_load.target_arrays()
    assert sorted(first) == sorted(second) == conveyor_replay.frame_stamps(), 'the runs published different frames'
    tolerances = {'classes': 0, 'scores': 1e-6, 'boxes': 1e-3, 'camera': 1e-6, 'laser': 1e-6, 'depths': 1e-6}
    for stamp in first:
        a, b = targets_of(first[stamp]), targets_of(second[stamp])
        for key, tolerance in tolerances.items():
            assert a[key].shape == b[key].shape, (stamp, key)
            np.testing.assert_allclose(a[key], b[key], rtol=0, atol=tolerance, err_msg=f'{key} at {stamp} ns')


def test_a_loaded_machine_changes_no_track_of_the_conveyor_replay(conveyor_replay, conveyor_replay_under_load):
    # Track ids and velocities depend on every frame before: the same only if both runs saw the same frames.
    first, second = conveyor_replay.target_arrays(), conveyor_replay_under_load.target_arrays()
    assert sorted(first) == sorted(second), 'the runs published different frames'
    for stamp, array in first.items():
        assert [t.track_id for t in array.targets] == [t.track_id for t in second[stamp].targets], stamp
        np.testing.assert_allclose([xyz(t.velocity) for t in array.targets],
                                   [xyz(t.velocity) for t in second[stamp].targets], rtol=0, atol=1e-6)


def test_a_loaded_machine_loses_no_frame_at_any_stage(conveyor_replay, conveyor_replay_under_load):
    # Lossless means lossless: each stage publishes every frame once, in capture order, with busy processes
    # beside the graph as without them; no synchroniser and not the gate dropped a message.
    frames = conveyor_replay.frame_stamps()
    drop_counters = {'/frame_gate': ('unpaired messages dropped total', 'frames dropped (busy) total'),
                     '/disparity': ('unpaired frames dropped total',),
                     '/wls_refiner': ('unpaired inputs dropped total',),
                     '/localizer': ('unpaired inputs dropped total',)}
    for run in (conveyor_replay, conveyor_replay_under_load):
        for topic in STAGE_OUTPUTS:
            assert run.stage_stamps(topic) == frames, f'{run.output}: {topic}; {run.frame_losses()}'
        for node, keys in drop_counters.items():
            diagnostics = run.diagnostics(node)
            assert all(int(diagnostics.get(key, 0)) == 0 for key in keys), (run.output, node, diagnostics)
