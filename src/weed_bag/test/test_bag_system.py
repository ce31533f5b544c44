"""bag record and bag play as real processes over Fast DDS, and their error lines."""
from __future__ import annotations

from pathlib import Path
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo as CameraInfoMessage
from std_srvs.srv import Trigger

from weed_bag import BagReader
from weed_bag.testing import bag_tool, messages_by_topic, write_string_bag
from weed_common.cdr import same_payload
from weed_common.testing import Process


def record_while_playing(env, output, record_args, play_args) -> tuple[Process, Process]:
    recorder = Process([bag_tool(), 'record', '-o', output, '--no-progress', *record_args], env)
    recorder.wait_for_line('recording to')
    player = Process([bag_tool(), 'play', *play_args, '--wait-for-subscribers', '10', '--no-progress'], env)
    assert player.wait(60) == 0, player.output
    assert recorder.stop() == 0, recorder.output
    return recorder, player


def test_record_play_record_is_byte_identical(env, tmp_path, bundled_bag):
    record_while_playing(env, tmp_path / 'first', ['--all'], [bundled_bag])
    record_while_playing(env, tmp_path / 'second', ['--all'], [tmp_path / 'first'])
    original = messages_by_topic(bundled_bag)
    first = messages_by_topic(tmp_path / 'first')
    second = messages_by_topic(tmp_path / 'second')
    for topic, payloads in original.items():
        assert second[topic] == first[topic], topic  # record -> play -> record changes no byte
        assert len(first[topic]) == len(payloads), topic
        for played, recorded in zip(payloads, first[topic]):
            assert same_payload(played, recorded), topic
    first_meta = BagReader(tmp_path / 'first').metadata
    assert first_meta.version == 8
    assert first_meta.topic('/stereo/left/image_rect').type == 'sensor_msgs/msg/Image'
    # Recorded timing follows the bag's: ten frames 0.1 s apart.
    assert 0.6e9 < first_meta.duration_ns < 2.5e9


def test_play_options_filter_remap_offset_rate(env, tmp_path, bundled_bag):
    _, player = record_while_playing(
        env, tmp_path / 'out', ['/cam/left'],
        [bundled_bag, '--topics', '/stereo/left/image_rect', '--remap', '/stereo/left/image_rect:=/cam/left',
         '--start-offset', '0.45', '--rate', '2'])
    recorded = messages_by_topic(tmp_path / 'out')
    original = messages_by_topic(bundled_bag)['/stereo/left/image_rect']
    assert list(recorded) == ['/cam/left']
    assert len(recorded['/cam/left']) == 5
    assert all(same_payload(a, b) for a, b in zip(original[5:], recorded['/cam/left']))
    assert 'published 5 messages' in player.output


def test_split_and_compression_options_while_recording(env, tmp_path, bundled_bag):
    record_while_playing(env, tmp_path / 'split', ['--all', '--max-bag-size', '300000', '--compression', 'none'],
                         [bundled_bag])
    reader = BagReader(tmp_path / 'split')
    assert len(reader.metadata.files) >= 3
    recorded = messages_by_topic(tmp_path / 'split')['/stereo/right/image_rect']
    played = messages_by_topic(bundled_bag)['/stereo/right/image_rect']
    assert len(recorded) == len(played) and all(map(same_payload, played, recorded))


def one_error_line(process: Process) -> str:
    assert process.wait() == 1
    lines = [line for line in process.lines if line.strip()]
    assert len(lines) == 1, process.output
    assert 'error:' in lines[0]
    return lines[0]


def test_play_errors_are_one_clear_line(env, tmp_path):
    line = one_error_line(Process([bag_tool(), 'play', tmp_path / 'absent'], env))
    assert 'no such bag' in line

    write_string_bag(tmp_path / 'good', 200)
    line = one_error_line(Process([bag_tool(), 'play', tmp_path / 'good', '--topics', '/nope'], env))
    assert 'not in the bag: /nope' in line

    truncated = next((tmp_path / 'good').glob('*.mcap'))
    truncated.write_bytes(truncated.read_bytes()[:-200])
    line = one_error_line(Process([bag_tool(), 'play', tmp_path / 'good'], env))
    assert 'truncated' in line and truncated.name in line

    with RosbagsWriter(tmp_path / 'alien', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection('/thing', 'alien_msgs/msg/Thing', msgdef='int32 value\n',
                                           rihs01='RIHS01_' + '0' * 64)
        writer.write(connection, 1, b'\x00\x01\x00\x00\x05\x00\x00\x00')
    line = one_error_line(Process([bag_tool(), 'play', tmp_path / 'alien'], env))
    assert "unknown message type 'alien_msgs/msg/Thing'" in line


def test_the_player_waits_for_the_expected_subscribers_of_a_remapped_topic(env, tmp_path, bundled_bag):
    """`--expect-subscribers` names the topic as published: the player waits for both recorders of /cam/info."""
    def recorder(name: str) -> Process:
        process = Process([bag_tool(), 'record', '/cam/info', '-o', tmp_path / name, '--no-progress'], env)
        process.wait_for_line('recording to')
        return process

    first = recorder('first')
    player = Process([bag_tool(), 'play', bundled_bag, '--topics', '/stereo/left/camera_info',
                      '--remap', '/stereo/left/camera_info:=/cam/info', '--wait-for-subscribers', '30',
                      '--expect-subscribers', '/cam/info:=2', '--no-progress'], env)
    first.wait_for_line('/cam/info: publisher connected')
    time.sleep(2.0)
    assert player.popen.poll() is None   # one subscriber of two: still waiting
    second = recorder('second')
    assert player.wait(60) == 0, player.output
    assert 'fewer subscribers' not in player.output
    for process, name in ((first, 'first'), (second, 'second')):
        assert process.stop() == 0
        assert len(messages_by_topic(tmp_path / name)['/cam/info']) == 10, name


def test_record_without_topics_is_refused(env, tmp_path):
    line = one_error_line(Process([bag_tool(), 'record', '-o', tmp_path / 'x'], env))
    assert 'nothing to record' in line


def test_start_paused_waits_for_the_resume_service(env, tmp_path, bundled_bag):
    recorder = Process([bag_tool(), 'record', '/stereo/left/camera_info', '-o', tmp_path / 'out', '--no-progress'], env)
    recorder.wait_for_line('recording to')
    player = Process([bag_tool(), 'play', bundled_bag, '--start-paused', '--topics', '/stereo/left/camera_info',
                      '--wait-for-subscribers', '10', '--no-progress'], env)
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('resume_client', context=context)
        client = node.create_client(Trigger, '/bag_player/resume')
        assert client.wait_for_service(timeout_sec=20)
        recorder.wait_for_line('/stereo/left/camera_info: publisher connected')
        assert player.popen.poll() is None  # paused: still waiting, nothing played
        future = client.call_async(Trigger.Request())
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.spin_until_future_complete(future, timeout_sec=10)
        assert future.result().success
        assert player.wait(30) == 0, player.output
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert recorder.stop() == 0
    assert len(messages_by_topic(tmp_path / 'out')['/stereo/left/camera_info']) == 10


def test_ctrl_c_mid_recording_leaves_a_complete_bag(env, tmp_path):
    write_string_bag(tmp_path / 'long', 400, period_ns=20_000_000)  # 8 s of messages
    recorder = Process([bag_tool(), 'record', '/in', '-o', tmp_path / 'cut', '--no-progress'], env)
    recorder.wait_for_line('recording to')
    player = Process([bag_tool(), 'play', tmp_path / 'long', '--wait-for-subscribers', '10', '--no-progress'], env)
    recorder.wait_for_line('subscribed to /in')
    time.sleep(2.0)
    assert recorder.stop() == 0
    player.stop()
    closing = recorder.wait_for_line('closed ')
    received = int(closing.split(': ')[1].split(' messages')[0])
    recorded = messages_by_topic(tmp_path / 'cut')['/in']
    assert 20 < received < 400
    assert len(recorded) == received  # every message the recorder took is in the bag
    assert BagReader(tmp_path / 'cut').metadata.message_count == received


def record_looped_camera_info(env, output: Path, bag: Path, *play_options: str) -> dict[str, list[bytes]]:
    """About 2 s of the bag's first 0.25 s of left camera_info played in a loop with its /clock, recorded."""
    recorder = Process([bag_tool(), 'record', '/stereo/left/camera_info', '/clock', '-o', output, '--no-progress'],
                       env)
    recorder.wait_for_line('recording to')
    player = Process([bag_tool(), 'play', bag, '--topics', '/stereo/left/camera_info', '--duration', '0.25',
                      '--loop', *play_options, '--clock', '50', '--wait-for-subscribers', '10', '--no-progress'], env)
    recorder.wait_for_line('subscribed to /clock')
    time.sleep(2.0)
    assert player.stop() == 0, player.output
    assert recorder.stop() == 0
    return messages_by_topic(output)


def test_duration_loop_and_clock(env, tmp_path, bundled_bag):
    recorded = record_looped_camera_info(env, tmp_path / 'out', bundled_bag)
    infos = recorded['/stereo/left/camera_info']
    first_three = messages_by_topic(bundled_bag)['/stereo/left/camera_info'][:3]
    # Each pass plays the first 0.25 s (frames at 0, 0.1, 0.2 s), then starts again.
    assert len(infos) >= 6
    assert all(same_payload(first_three[i % 3], data) for i, data in enumerate(infos))
    clock_ns = [deserialize_message(d, Clock).clock for d in recorded['/clock']]
    start = BagReader(bundled_bag).metadata.starting_time_ns
    assert len(clock_ns) > 20
    assert all(start <= c.sec * 10**9 + c.nanosec <= start + 250_000_000 for c in clock_ns)


def test_loop_with_restamp_plays_each_pass_as_later_frames(env, tmp_path, bundled_bag):
    """`--loop --restamp`: a pass after the first is the same frames one pass later (stamps and /clock)."""
    from weed_common.cdr import header_stamp_ns, with_header_stamp_ns

    recorded = record_looped_camera_info(env, tmp_path / 'out', bundled_bag, '--restamp')
    infos = recorded['/stereo/left/camera_info']
    first_three = messages_by_topic(bundled_bag)['/stereo/left/camera_info'][:3]
    start = BagReader(bundled_bag).metadata.starting_time_ns
    # Frames at 0, 0.1 and 0.2 s a pass, so a pass lasts 0.3 s: the stamps run on at the bag's 10 Hz.
    stamps = [header_stamp_ns(data) for data in infos]
    assert len(infos) >= 6
    assert stamps == [start + i * 100_000_000 for i in range(len(infos))]
    assert all(same_payload(first_three[i % 3], with_header_stamp_ns(data, header_stamp_ns(first_three[i % 3])))
               for i, data in enumerate(infos))
    clock_ns = [c.sec * 10**9 + c.nanosec for c in (deserialize_message(d, Clock).clock for d in recorded['/clock'])]
    assert clock_ns == sorted(clock_ns) and clock_ns[-1] > start + 500_000_000


def test_loop_with_passes_plays_that_many_passes_and_ends(env, tmp_path, bundled_bag):
    from weed_common.cdr import header_stamp_ns

    recorder = Process([bag_tool(), 'record', '/stereo/left/camera_info', '-o', tmp_path / 'out', '--no-progress'],
                       env)
    recorder.wait_for_line('recording to')
    player = Process([bag_tool(), 'play', bundled_bag, '--topics', '/stereo/left/camera_info', '--duration', '0.25',
                      '--loop', '--restamp', '--passes', '2', '--wait-for-subscribers', '10', '--no-progress'], env)
    assert player.wait(30) == 0, player.output          # it ends by itself after the second pass
    time.sleep(0.5)
    assert recorder.stop() == 0
    stamps = [header_stamp_ns(data) for data in messages_by_topic(tmp_path / 'out')['/stereo/left/camera_info']]
    start = BagReader(bundled_bag).metadata.starting_time_ns
    assert stamps == [start + i * 100_000_000 for i in range(6)]   # two passes of three frames, stamps running on


def test_a_bag_played_as_a_camera_and_recorded_as_headers(env, tmp_path, bundled_bag):
    """A bag played as a camera and recorded for its timing.

    `play --restamp-now --preload`: every frame of every pass stamped with the wall clock as it goes out, the
    messages of one frame alike; `record --headers-only`: those topics' headers alone, the others whole.
    """
    from std_msgs.msg import Header

    from weed_common.cdr import header_stamp_ns

    before_ns = time.time_ns()
    record_while_playing(
        env, tmp_path / 'out', ['/stereo/left/image_rect', '/stereo/left/camera_info', '--headers-only', 'image_rect'],
        [bundled_bag, '--topics', '/stereo/left/image_rect', '/stereo/left/camera_info', '--restamp-now', '--preload',
         '--loop', '--passes', '2'])
    after_ns = time.time_ns()
    recorded = BagReader(tmp_path / 'out')
    assert recorded.topics['/stereo/left/image_rect'].type == 'std_msgs/msg/Header'
    assert recorded.topics['/stereo/left/camera_info'].type == 'sensor_msgs/msg/CameraInfo'
    headers = [deserialize_message(m.data, Header) for m in recorded.messages(['/stereo/left/image_rect'])]
    infos = [m.data for m in recorded.messages(['/stereo/left/camera_info'])]
    original = messages_by_topic(bundled_bag)['/stereo/left/camera_info']
    frames = len(original)
    assert len(headers) == len(infos) == 2 * frames
    stamps = [h.stamp.sec * 10**9 + h.stamp.nanosec for h in headers]
    assert stamps == sorted(set(stamps)) and before_ns < stamps[0] and stamps[-1] < after_ns
    assert [header_stamp_ns(data) for data in infos] == stamps          # a frame's messages share its stamp
    # Played at the bag's 10 Hz: consecutive frames about 0.1 s apart, the second pass right after the first.
    assert all(0.05e9 < b - a < 0.3e9 for a, b in zip(stamps, stamps[1:]))
    assert {h.frame_id for h in headers} == {deserialize_message(original[0], CameraInfoMessage).header.frame_id}
    assert all(len(m.data) < 100 for m in recorded.messages(['/stereo/left/image_rect']))


def test_restamp_now_takes_no_bag_clock(env, tmp_path, bundled_bag):
    player = Process([bag_tool(), 'play', bundled_bag, '--restamp-now', '--clock', '50', '--no-progress'], env)
    assert player.wait(30) == 1
    assert 'takes neither --clock nor --restamp' in one_error_line(player)


@pytest.mark.parametrize('preload, reads', [(True, 1), (False, 2)])
def test_a_preloaded_bag_is_read_once_for_every_pass(ros_domain_id, bundled_bag, monkeypatch, preload, reads):
    from weed_bag.player import BagPlayer, PlayOptions

    rclpy.init()
    try:
        player = BagPlayer(PlayOptions(bag=str(bundled_bag), rate=50.0, loop=True, passes=2, restamp_now=True,
                                       preload=preload, topics=['/stereo/left/camera_info'], progress=False))
        calls = []
        read = player._reader.messages
        monkeypatch.setattr(player._reader, 'messages', lambda *a, **k: calls.append(a) or read(*a, **k))
        assert player.play() == 2 * len(messages_by_topic(bundled_bag)['/stereo/left/camera_info'])
        assert len(calls) == reads
        player.destroy_node()
    finally:
        rclpy.shutdown()
