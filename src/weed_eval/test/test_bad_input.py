"""Bad input through a bag: the bags the bad-input tool makes, and the graphs replaying them.

The bags: each case malformed as it says, the same every time. The graphs: every node keeps running,
the nodes meant to drop each case count it on /diagnostics (exactly: no bad input gets through, nothing
else is dropped), and the good frames give the clean replay's targets.

Each system test prints its summary table (`pytest -s` shows it; a failure shows it too).
"""
from __future__ import annotations

from pathlib import Path
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from weed_bag import BagError, BagReader, BagWriter
from weed_bag.testing import BUNDLED_BAGS, messages_by_topic
from weed_bag.types import message_class
from weed_common.ament import find_executable
from weed_common.cdr import header_stamp_ns
from weed_common.images import image_to_numpy, ImageError, to_rgb
from weed_common.stereo import box_pixel_slices, RectifiedStereo
from weed_common.testing import Process
from weed_eval.bad_input import (CAMERA_CASES, CAMERA_TOPICS, DETECTIONS, DISPARITY, DOWNSTREAM, DOWNSTREAM_CASES,
                                 DOWNSTREAM_TOPICS, judge_replay, LEFT, LEFT_INFO, load_frames, OVERSIZED_DETECTIONS,
                                 place_cases, RIGHT, RIGHT_INFO, Run, summary_markdown, TARGETS, TYPES, UNKNOWN_TOPIC,
                                 UNKNOWN_TYPE, write_bag, write_truncated_copy, write_unknown_type_bag)
from weed_eval.bad_input_cli import BadInputRun
from weed_msgs.msg import WeedTarget, WeedTargetArray

SOURCE = BUNDLED_BAGS / 'sim_static_300mm'
# A replay pair of the camera graph took 48-57 s here; a more loaded machine may take several times that.
SYSTEM_TIMEOUT_S = 300.0


@pytest.fixture(scope='module')
def frames():
    return load_frames(SOURCE)


def by_stamp(bag: Path) -> dict[int, dict[str, list]]:
    """The bag's messages, deserialised, by header stamp and topic, in the order played."""
    found: dict[int, dict[str, list]] = {}
    for message in BagReader(bag).messages():
        found.setdefault(header_stamp_ns(message.data), {}).setdefault(message.topic, []).append(
            deserialize_message(message.data, TYPES[message.topic]))
    return found


def image_problem(image) -> str:
    """What the nodes' image check (weed_common.images, which detector and disparity node use) says."""
    try:
        to_rgb(image)
    except ImageError as exc:
        return str(exc)
    return ''


# --- the bags ---------------------------------------------------------------------------------------------
def test_camera_cases_are_malformed_as_they_say(frames, tmp_path):
    placed = {p.case.name: p for p in write_bag(SOURCE, frames, CAMERA_CASES, CAMERA_TOPICS, tmp_path / 'bad')}
    played = by_stamp(tmp_path / 'bad')

    def one(case: str, topic: str):
        return played[placed[case].stamp_ns][topic][0]

    assert 'unsupported encoding' in image_problem(one('yuv422_left', LEFT))
    assert 'step 320 is shorter than a row' in image_problem(one('rgb8_label_on_mono_data', LEFT))
    assert "'32FC1' is not a colour" in image_problem(one('float_right', RIGHT))
    assert 'empty image (0x0)' in image_problem(one('zero_size_left', LEFT))
    assert 'data holds 96000 bytes' in image_problem(one('short_data_right', RIGHT))
    left, right = one('left_right_size_mismatch', LEFT), one('left_right_size_mismatch', RIGHT)
    assert image_to_numpy(right).shape != image_to_numpy(left).shape and not image_problem(right)
    # A calibration the disparity node accepts, for images twice the size of the ones that come with it.
    camera = RectifiedStereo.from_camera_info(one('camera_info_mismatch', LEFT_INFO),
                                              one('camera_info_mismatch', RIGHT_INFO))
    image = one('camera_info_mismatch', LEFT)
    assert (camera.width, camera.height) == (2 * image.width, 2 * image.height)
    assert set(played[placed['unpaired_left'].stamp_ns]) == {LEFT, LEFT_INFO}
    # Out of order: older than the good frame played before it, played after it.
    late = placed['stamp_out_of_order']
    assert late.stamp_ns < late.previous.stamp_ns and set(played[late.stamp_ns]) == set(CAMERA_TOPICS)
    order = [header_stamp_ns(m.data) for m in BagReader(tmp_path / 'bad').messages([LEFT])]
    assert order.index(late.stamp_ns) > order.index(late.previous.stamp_ns)
    # Duplicated: the good frame before it again, byte for byte.
    copy = placed['stamp_duplicated']
    assert copy.messages == [(topic, copy.previous.data[topic]) for topic in CAMERA_TOPICS]
    assert all(len(played[copy.stamp_ns][topic]) == 2 for topic in CAMERA_TOPICS)


def test_downstream_cases_are_malformed_as_they_say(frames, tmp_path):
    placed = {p.case.name: p for p in write_bag(SOURCE, frames, DOWNSTREAM_CASES, DOWNSTREAM_TOPICS,
                                                tmp_path / 'bad')}
    played = by_stamp(tmp_path / 'bad')

    def one(case: str, topic: str):
        return played[placed[case].stamp_ns][topic][0]

    def disparity(case: str) -> np.ndarray:
        return image_to_numpy(one(case, DISPARITY).image)

    assert np.all(np.isnan(disparity('nan_disparity')))
    infinite = disparity('inf_disparity')
    assert np.any(infinite == np.inf) and np.any(infinite == -np.inf) and np.any(np.isfinite(infinite))
    assert one('empty_detections', DETECTIONS).detections == []
    assert len(one('oversized_detections', DETECTIONS).detections) == OVERSIZED_DETECTIONS
    outside = one('boxes_outside_image', DETECTIONS)
    for d in outside.detections:   # the localizer's pixel rule: no pixel of the image is in any of them
        rows, cols = box_pixel_slices((d.x_min, d.y_min, d.x_max, d.y_max), outside.image_width, outside.image_height)
        assert rows.start >= rows.stop or cols.start >= cols.stop, d
    boxes = [(d.x_min, d.y_min, d.x_max, d.y_max) for d in one('non_finite_box', DETECTIONS).detections]
    assert not np.all(np.isfinite(boxes)) and np.isfinite(boxes[0]).all()
    assert disparity('disparity_size_mismatch').shape != image_to_numpy(one('disparity_size_mismatch', LEFT)).shape
    assert set(played[placed['detections_without_disparity'].stamp_ns]) == {LEFT, LEFT_INFO, DETECTIONS}
    late = placed['stamp_out_of_order']
    assert late.stamp_ns < late.previous.stamp_ns and set(played[late.stamp_ns]) == set(DOWNSTREAM_TOPICS)
    copy = placed['stamp_duplicated']
    assert copy.messages == [(topic, copy.previous.data[topic]) for topic in (DISPARITY, DETECTIONS)]
    # The good frames' detections are the ground truth's weeds; its disparity is the exact one.
    assert placed['nan_disparity'].drops[0].count == frames[0].detection_count() > 0


MAKE_BAGS = """
import sys
from pathlib import Path
from weed_eval.bad_input import *
source, output = Path(sys.argv[1]), Path(sys.argv[2])
frames = load_frames(source)
write_bag(source, frames, CAMERA_CASES, CAMERA_TOPICS, output / 'camera')
write_bag(source, frames, DOWNSTREAM_CASES, DOWNSTREAM_TOPICS, output / 'downstream')
write_unknown_type_bag(source, frames, output / 'unknown')
"""


def test_bags_are_the_same_every_time(tmp_path):
    # In two processes: rclpy's uninitialised padding bytes differ between processes, not within one.
    for run in ('first', 'second'):
        subprocess.run([sys.executable, '-c', MAKE_BAGS, SOURCE, tmp_path / run], check=True)
    files = sorted(path.relative_to(tmp_path / 'first') for path in (tmp_path / 'first').rglob('*') if path.is_file())
    assert len(files) == 6
    for name in files:
        assert (tmp_path / 'first' / name).read_bytes() == (tmp_path / 'second' / name).read_bytes(), name


def test_bags_hold_the_good_frames_byte_for_byte(frames, tmp_path):
    source = messages_by_topic(SOURCE)
    for cases, topics in ((CAMERA_CASES, CAMERA_TOPICS), (DOWNSTREAM_CASES, DOWNSTREAM_TOPICS)):
        write_bag(SOURCE, frames, (), topics, tmp_path / f'{topics[-1][1:]}_clean')
        write_bag(SOURCE, frames, cases, topics, tmp_path / f'{topics[-1][1:]}_bad')
        clean = messages_by_topic(tmp_path / f'{topics[-1][1:]}_clean')
        bad = messages_by_topic(tmp_path / f'{topics[-1][1:]}_bad')
        assert sorted(clean) == sorted(topics)
        for topic in topics:
            assert clean[topic] == [frame.data[topic] for frame in frames]
            assert all(data in bad[topic] for data in clean[topic]), topic
    for topic in CAMERA_TOPICS:
        assert [frame.data[topic] for frame in frames] == source[topic]
    assert [frame.data[DISPARITY] for frame in frames] == source['/ground_truth/disparity']


def test_cases_go_between_the_good_frames_and_never_after_the_last(frames):
    for cases in (CAMERA_CASES, DOWNSTREAM_CASES):
        placed = place_cases(frames, cases)
        assert {p.previous.stamp_ns for p in placed} == {f.stamp_ns for f in frames[:-1]}
        assert all(p.stamp_ns < frames[-1].stamp_ns for p in placed)
    with pytest.raises(ValueError, match='too close together'):
        place_cases(frames[:2], CAMERA_CASES * 20)


def test_truncated_copy_reads_up_to_the_cut_only_when_asked(frames, tmp_path):
    complete = write_truncated_copy(SOURCE, frames, tmp_path / 'cut')
    with pytest.raises(BagError, match='truncated'):
        BagReader(tmp_path / 'cut')
    reader = BagReader(tmp_path / 'cut', salvage=True)
    assert len(reader.skipped) == 1 and 'cut_0.mcap' in reader.skipped[0] and 'are lost' in reader.skipped[0]
    played: dict[str, list[bytes]] = {}
    for message in reader.messages():
        played.setdefault(message.topic, []).append(message.data)
    whole = messages_by_topic(complete)
    assert 0 < sum(map(len, played.values())) < sum(map(len, whole.values()))
    for topic, data in played.items():
        assert data == whole[topic][:len(data)], topic   # what is read is each topic's beginning
    assert reader.metadata.message_count == sum(map(len, played.values()))


def test_unknown_type_bag_opens_but_its_type_is_unknown(frames, tmp_path):
    write_unknown_type_bag(SOURCE, frames, tmp_path / 'alien')
    reader = BagReader(tmp_path / 'alien')
    assert reader.topics[UNKNOWN_TOPIC].type == UNKNOWN_TYPE and reader.topics[UNKNOWN_TOPIC].message_count == 3
    with pytest.raises(BagError, match=f"unknown message type '{UNKNOWN_TYPE}'"):
        message_class(UNKNOWN_TYPE)
    assert messages_by_topic(tmp_path / 'alien')[LEFT] == [frame.data[LEFT] for frame in frames]


def test_run_reads_deaths_and_restarts_from_the_graph_runners_lines(tmp_path):
    lines = ['[graph       ] started detector (pid 7): weed_detector/detector_node',
             '[graph       ] detector exited with status 1; restart 1/5 in 0.5 s',
             '[graph       ] laser_driver killed by SIGSEGV; restart 1/5 in 0.5 s',
             '[graph       ] bag_player exited with status 0; stopping the graph (on_exit: shutdown)',
             '[bag_recorder] [bag_recorder] closed /x/bag: 42 messages (/a 40, /b 2)',
             '[bag_player  ] [bag_player] skipped: /x.mcap: truncated',
             '[bag_player  ] [bag_player] published 5 messages from /x']
    run = Run('r', 0, lines, tmp_path / 'bag')
    assert [line.split()[0] for line in run.deaths()] == ['detector', 'laser_driver']
    assert run.restarts() == 2
    assert (run.recorder_received(), run.player_published(), len(run.player_skipped())) == (42, 5, 1)
    assert run.recorded() == {} and run.totals() == {}


def write_recording(path: Path, arrays: dict[int, list[WeedTargetArray]], totals: dict[str, int],
                    frames) -> Path:
    """A recording as a graph run leaves it: target arrays by stamp, and the localizer's last /diagnostics."""
    with BagWriter(path) as bag:
        bag.add_topic(TARGETS, 'weed_msgs/msg/WeedTargetArray')
        bag.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
        for stamp, stamped in sorted(arrays.items()):
            for array in stamped:
                array.header.stamp.sec, array.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
                bag.write(TARGETS, serialize_message(array), stamp)
        status = DiagnosticStatus(name='/localizer', values=[KeyValue(key=f'{k} total', value=str(v))
                                                             for k, v in totals.items()])
        bag.write('/diagnostics', serialize_message(DiagnosticArray(status=[status])), frames[-1].stamp_ns + 1)
    return path


def test_judge_finds_what_went_wrong(frames, tmp_path):
    """The judge of a replay is what the system tests rely on: it must fail a run for each kind of loss."""
    cases = [c for c in DOWNSTREAM_CASES if c.name in ('empty_detections', 'oversized_detections')]
    placed = place_cases(frames, cases)
    empty_stamp, oversized_stamp = (p.stamp_ns for p in placed)

    def target(x: float = 0.1) -> WeedTargetArray:
        return WeedTargetArray(targets=[WeedTarget(class_id=1, score=0.9, depth=0.3,
                                                   position_camera=Point(x=x, y=0.0, z=0.3))])

    good = {frame.stamp_ns: [target()] for frame in frames}

    def run(name: str, arrays, totals, more_lines=()) -> Run:
        received = sum(map(len, arrays.values())) + 1    # and the /diagnostics message
        lines = [f'[bag_recorder] [bag_recorder] closed /x: {received} messages (...)', *more_lines]
        return Run(name, 0, lines, write_recording(tmp_path / name, arrays, totals, frames))

    clean = run('clean', good, {'oversized detection arrays': 0})

    def judge(name: str, arrays, totals, more_lines=()):
        return judge_replay(DOWNSTREAM, frames, placed, run(name, arrays, totals, more_lines), clean)

    fine = judge('fine', {**good, empty_stamp: [WeedTargetArray()]}, {'oversized detection arrays': 1})
    assert fine.ok and fine.right == 3, summary_markdown([fine])
    uncounted = judge('uncounted', {**good, empty_stamp: [WeedTargetArray()]}, {'oversized detection arrays': 0})
    assert not uncounted.ok and [c.ok for c in uncounted.cases] == [True, False]
    through = judge('through', {**good, empty_stamp: [WeedTargetArray()], oversized_stamp: [target()]},
                    {'oversized detection arrays': 1})
    assert [c.output_ok for c in through.cases] == [True, False]
    moved = judge('moved', {**good, frames[1].stamp_ns: [target(0.101)], empty_stamp: [WeedTargetArray()]},
                  {'oversized detection arrays': 1})
    assert moved.right == 2 and 'camera differ by up to 0.001' in moved.problems[0]
    restarted = judge('restarted', {**good, empty_stamp: [WeedTargetArray()]}, {'oversized detection arrays': 1},
                      ['[graph] localizer exited with status 1; restart 1/5 in 0.5 s'])
    assert not restarted.alive and not restarted.ok


# --- the graphs -----------------------------------------------------------------------------------------------
@pytest.fixture
def loopback(ros_domain_id, monkeypatch):
    """This process's environment for the graphs it runs: the test's own domain, loopback only."""
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return ros_domain_id


def assert_handled(report) -> None:
    """Every node ran to the end, each case was counted exactly where it should be, the good frames are right."""
    summary = summary_markdown([report])
    assert report.alive, summary
    assert report.problems == [] and report.right == report.good, summary
    assert report.received is not None and report.recorder_lost == 0, summary
    for case in report.cases:
        assert case.counted_ok and case.output_ok, f'{case.case.name}:\n{summary}'


def test_camera_graph_drops_the_bad_captures_and_keeps_the_good_frames(frames, loopback, tmp_path):
    report = BadInputRun(SOURCE, tmp_path, timeout_s=SYSTEM_TIMEOUT_S).camera()
    print(summary_markdown([report]))
    assert_handled(report)
    assert [c.case.name for c in report.cases] == [c.name for c in CAMERA_CASES]
    assert report.good == len(frames) == 3


def test_downstream_graph_survives_bad_disparities_and_detections(frames, loopback, tmp_path):
    report = BadInputRun(SOURCE, tmp_path, timeout_s=SYSTEM_TIMEOUT_S).downstream()
    print(summary_markdown([report]))
    assert_handled(report)
    counted = {case.case.name: case.counted for case in report.cases}
    assert counted['oversized_detections'] == {('/localizer', 'oversized detection arrays'): (1, 1)}
    assert counted['inf_disparity'] == {('/wls_refiner', 'infinite disparities'): (1, 1)}


def test_cli_plays_what_it_can_of_damaged_bags(env, tmp_path):
    tool = Process([find_executable('weed_eval', 'bad-input'), '--graphs', 'player', '--output', tmp_path], env)
    status = tool.wait(SYSTEM_TIMEOUT_S)
    print(tool.output)
    assert status == 0, tool.output
    summary = (tmp_path / 'summary.md').read_text()
    assert summary in tool.output + '\n'
    assert '| player | truncated_bag |' in summary and '| player | unknown_type |' in summary
    assert 'Result: every case handled as it should be.' in summary
    graph_log = (tmp_path / 'runs' / 'unknown_type' / 'graph.log').read_text()
    skipped = [line for line in graph_log.splitlines() if 'skipped:' in line]
    assert len(skipped) == 1 and f"unknown message type '{UNKNOWN_TYPE}'" in skipped[0], graph_log
    assert 'Traceback' not in graph_log
