"""The README's main command on the bundled bag: the whole pipeline, each node its own process."""
from __future__ import annotations

from bag_helpers import BUNDLED_BAGS, messages_by_topic, same_payload
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Image

from weed_bringup.graph.config import find_executable
from weed_common.testing import Process
from weed_msgs.msg import LaserState, WeedTargetArray


def test_main_replays_the_bundled_bag_through_the_graph(env, tmp_path):
    bundled_bag = BUNDLED_BAGS / 'sim_static_300mm'
    main = Process([find_executable('weed_bringup', 'main'), '--output', tmp_path], env)
    assert main.wait(120) == 0, main.output
    summary = (tmp_path / 'summary.md').read_text()
    played = messages_by_topic(bundled_bag)
    recorded = messages_by_topic(tmp_path / 'bag')
    for topic, payloads in played.items():
        assert f'| {topic} |' in summary
        assert len(recorded[topic]) == len(payloads), topic
        assert all(map(same_payload, payloads, recorded[topic])), topic
    assert 'topic_monitor' in main.output and '/stereo/left/image_rect: ' in main.output
    assert 'all nodes stopped (status 0)' in main.output
    # Every frame went through detector, disparity, WLS and localizer, with the capture stamp.
    stamps = [deserialize_message(m, Image).header.stamp for m in played['/stereo/left/image_rect']]
    for topic in ('/detections', '/stereo/disparity', '/stereo/disparity_refined', '/weeds/targets', '/weeds/poses'):
        assert len(recorded[topic]) == len(stamps), topic
    arrays = [deserialize_message(m, WeedTargetArray) for m in recorded['/weeds/targets']]
    assert [a.header.stamp for a in arrays] == stamps
    truth = [deserialize_message(m, WeedTargetArray) for m in played['/ground_truth/targets']]
    for found, expected in zip(arrays, truth):
        weeds = [t for t in expected.targets if t.class_id != 65535]
        assert len(found.targets) >= len(weeds) - 1   # measured: 7, 7, 8 targets for 6 weeds a frame
    # The printed targets, one line each, the pictures, and the laser: it fired, and is off at the end.
    assert main.output.count(' mm in laser_link ') == sum(len(a.targets) for a in arrays)
    assert len(list((tmp_path / 'annotated').glob('frame_*.png'))) == len(stamps)
    states = [deserialize_message(m, LaserState) for m in recorded['/laser/state']]
    assert any(s.firing for s in states) and not states[-1].firing
    assert '- laser: ' in summary and 'laser off at the end' in summary
