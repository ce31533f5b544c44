"""The README's main command on the bundled bag."""
from __future__ import annotations

from bag_helpers import BUNDLED_BAGS, messages_by_topic, same_payload

from weed_bringup.graph.config import find_executable
from weed_common.testing import Process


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
