"""The pipeline graph adapted to a run: live camera, real laser, backend, QoS, overrides."""
from __future__ import annotations

import argparse
from pathlib import Path

import pytest
import yaml

from weed_bringup.frame_gate import PARAMETERS as FRAME_GATE_PARAMETERS
from weed_bringup.pipeline import node_parameter, overrides_from, pipeline_graph, PipelineOptions
from weed_graph.config import load_graph

CAMERA_TOPICS = ('left/image_rect', 'right/image_rect', 'left/camera_info', 'right/camera_info')


def names(graph) -> list[str]:
    return [n.name for n in graph.nodes]


def test_replay_plays_the_bag_on_its_clock_with_the_simulated_laser(tmp_path):
    graph = pipeline_graph(PipelineOptions(output=tmp_path, bag=tmp_path / 'my_bag'))
    player = graph.node('bag_player')
    assert str(tmp_path / 'my_bag') in player.arguments
    assert player.on_exit == 'shutdown'
    assert graph.node('detector').parameters['use_sim_time'] is True
    assert 'laser_device' in names(graph)
    assert f'{tmp_path}/laser0' == graph.node('laser_driver').parameters['port']
    assert any(f.name == 'lossless.yaml' for f in graph.node('detector').parameter_files)
    assert graph.node('disparity').parameters['backend'] == 'sgbm'


def test_a_bag_played_as_a_camera_runs_every_node_on_the_wall_clock(tmp_path):
    graph = pipeline_graph(PipelineOptions(output=tmp_path, bag=tmp_path / 'my_bag', lossless=False, wall_clock=True))
    player = graph.node('bag_player').arguments
    assert '--clock' not in player and {'--restamp-now', '--preload'} <= set(player)
    assert '--rate' in player and str(tmp_path / 'my_bag') in player   # the rest of its command line stays
    assert all(n.parameters['use_sim_time'] is False for n in graph.nodes)


def test_a_robot_records_the_headers_of_its_images_unless_asked_for_them(tmp_path):
    import re

    recorder = pipeline_graph(PipelineOptions(output=tmp_path, bag=None, lossless=False, record_images=False)).node(
        'bag_recorder').arguments
    pattern = recorder[recorder.index('--headers-only') + 1]
    headers_alone = {'/camera/left/image_rect', '/stereo/right/image_rect', '/stereo/disparity',
                     '/stereo/disparity_refined', '/view/annotated'}
    whole = {'/stereo/left/camera_info', '/camera/right/camera_info', '/weeds/targets', '/detections',
             '/laser/state', '/diagnostics', '/tf_static'}
    assert {t for t in headers_alone | whole if re.search(pattern, t)} == headers_alone
    replay = pipeline_graph(PipelineOptions(output=tmp_path, bag=tmp_path / 'my_bag')).node('bag_recorder')
    assert '--headers-only' not in replay.arguments


def test_a_replay_draws_every_frame_and_the_robot_every_tenth(tmp_path):
    from weed_bringup.weeds_report import PARAMETERS

    def annotate_every(graph) -> int:
        report = graph.node('weeds_report')
        value = next(p.default for p in PARAMETERS if p.name == 'annotate_every')
        for path in report.parameter_files:   # as ROS applies them: the node's own section over '/**'
            value = yaml.safe_load(path.read_text()).get('weeds_report', {}).get('ros__parameters', {}).get(
                'annotate_every', value)
        return report.parameters.get('annotate_every', value)

    assert annotate_every(pipeline_graph(PipelineOptions(output=tmp_path, bag=tmp_path / 'my_bag'))) == 1
    assert annotate_every(pipeline_graph(PipelineOptions(output=tmp_path, bag=None, lossless=False))) == 10


def test_live_runs_the_camera_in_the_players_place_on_the_wall_clock(tmp_path):
    graph = pipeline_graph(PipelineOptions(output=tmp_path, bag=None, lossless=False))
    assert 'bag_player' not in names(graph)
    camera = graph.node('camera')
    assert (camera.package, camera.executable, camera.on_exit) == ('stereo_depth', 'camera_node', 'shutdown')
    assert all(n.parameters['use_sim_time'] is False for n in graph.nodes)
    # The robot's image subscribers keep only the newest frame.
    assert not any(f.name == 'lossless.yaml' for n in graph.nodes for f in n.parameter_files)


def test_a_real_laser_replaces_the_simulator_and_starts_inactive(tmp_path):
    graph = pipeline_graph(PipelineOptions(output=tmp_path, bag=None, laser_port='/dev/ttyACM3'))
    assert 'laser_device' not in names(graph)
    driver = graph.node('laser_driver').parameters
    assert driver['port'] == '/dev/ttyACM3' and driver['start_state'] == 'inactive'
    assert 'stale_after_s' not in driver


def test_backend_and_overrides_reach_the_nodes(tmp_path):
    graph = pipeline_graph(PipelineOptions(output=tmp_path, bag=tmp_path, backend='raft', detector_weights='sesame',
                                           overrides={'disparity': {'processing_scale': 0.5}}))
    disparity = graph.node('disparity').parameters
    assert disparity['backend'] == 'raft' and disparity['processing_scale'] == 0.5
    assert graph.node('detector').parameters['weights'] == 'sesame'
    assert 'weights' not in pipeline_graph(PipelineOptions(output=tmp_path, bag=tmp_path)).node('detector').parameters
    with pytest.raises(ValueError, match='backend must be one of sgbm, raft'):
        pipeline_graph(PipelineOptions(output=tmp_path, bag=tmp_path, backend='bm'))


def gate_parameters(node) -> dict:
    """The frame gate's parameters as its process gets them: its sections of the parameter files, then the graph's."""
    values = {}
    for path in node.parameter_files:
        for section, content in yaml.safe_load(path.read_text()).items():
            if section in ('/**', 'frame_gate'):
                values.update(content['ros__parameters'])
    return {**values, **node.parameters}


def test_node_parameters_from_the_command_line_become_overrides(tmp_path):
    given = [node_parameter('laser_driver.crop_margin_m=0.03'), node_parameter('detector.weights=sesame'),
             node_parameter('detector.base_refiner=none')]
    assert given[0] == ('laser_driver', 'crop_margin_m', 0.03)
    overrides = overrides_from(given, {'detector': {'threads': 1}})
    assert overrides == {'detector': {'threads': 1, 'weights': 'sesame', 'base_refiner': 'none'},
                         'laser_driver': {'crop_margin_m': 0.03}}
    graph = pipeline_graph(PipelineOptions(output=tmp_path, bag=tmp_path, overrides=overrides))
    assert graph.node('laser_driver').parameters['crop_margin_m'] == 0.03
    for bad in ('crop_margin_m=0.03', 'laser_driver.crop_margin_m', '.x=1'):
        with pytest.raises(argparse.ArgumentTypeError, match='NODE.NAME=VALUE'):
            node_parameter(bad)


def test_the_source_publishes_to_the_frame_gate_which_feeds_the_pipeline(tmp_path):
    graph = pipeline_graph(PipelineOptions(output=tmp_path, bag=tmp_path / 'my_bag'))
    arguments = graph.node('bag_player').arguments
    remaps = arguments[arguments.index('--remap') + 1:arguments.index('--remap') + 1 + len(CAMERA_TOPICS)]
    # Only the camera's topics go to the gate; the ground truth plays under its own name.
    assert remaps == [f'/stereo/{topic}:=/camera/{topic}' for topic in CAMERA_TOPICS]
    # Two subscribers per camera topic: the gate, and the topic monitor, which would be enough for a player
    # waiting for one (it subscribes at once, the gate only once the nodes behind it are up).
    expected = arguments[arguments.index('--expect-subscribers') + 1:][:len(CAMERA_TOPICS)]
    assert expected == [f'/camera/{topic}:=2' for topic in CAMERA_TOPICS]
    gate = graph.node('frame_gate')
    assert (gate.package, gate.executable) == ('weed_bringup', 'frame_gate')
    # The gate opens once the slow starters behind it subscribe; the player waits for the gate.
    assert [gate.parameters[f'expect_subscribers.{key}'] for key in
            ('left_image', 'right_image', 'left_info', 'right_info')] == [7, 3, 5, 3]
    recorder = graph.node('bag_recorder').arguments
    assert recorder[recorder.index('--exclude') + 1] == '^/camera/'   # the admitted frames are on /stereo/


def test_a_replay_gate_passes_every_frame_losslessly_the_robots_one_frame_at_a_time(tmp_path):
    replay = gate_parameters(pipeline_graph(PipelineOptions(output=tmp_path, bag=tmp_path)).node('frame_gate'))
    for topic in CAMERA_TOPICS:
        assert replay['qos_overrides'][f'/camera/{topic}']['subscription'] == {'reliability': 'reliable', 'depth': 10}
    # Captures wait rather than drop, and no more frames go in than any lossless queue holds: none overflows.
    limit = replay['max_in_flight']
    assert limit >= 1 and replay['max_waiting'] > 0
    for topic, entities in replay['qos_overrides'].items():
        assert all(limit <= qos['depth'] for qos in entities.values()), topic
        if 'publisher' in entities:   # a stage's output: kept for a subscriber that matches late
            assert entities['publisher']['durability'] == 'transient_local', topic
    for options in (PipelineOptions(output=tmp_path, bag=tmp_path, lossless=False),
                    PipelineOptions(output=tmp_path, bag=None, lossless=False)):
        robot = gate_parameters(pipeline_graph(options).node('frame_gate'))
        # The node's default (frame_gate.yaml): one frame at a time, sensor-data QoS.
        assert 'max_in_flight' not in robot and 'qos_overrides' not in robot


def test_with_raft_stereo_the_gate_waits_longer_for_a_frame_before_letting_it_go(tmp_path):
    # A stage slower than the gate's release timeouts would have its waiting input replaced: frames lost.
    defaults = {p.name: p.default for p in FRAME_GATE_PARAMETERS}
    sgbm, raft = ({**defaults, **gate_parameters(pipeline_graph(PipelineOptions(
        output=tmp_path, bag=None, lossless=False, backend=backend)).node('frame_gate'))}
        for backend in ('sgbm', 'raft'))
    assert raft['first_stages_release_after_s'] >= 6 * sgbm['first_stages_release_after_s']
    assert raft['release_after_s'] >= 2 * raft['first_stages_release_after_s']


def test_view_adds_the_live_view_and_the_bridge_on_the_pipelines_clock_without_holding_the_gate(tmp_path):
    plain = pipeline_graph(PipelineOptions(output=tmp_path, bag=tmp_path))
    replay = pipeline_graph(PipelineOptions(output=tmp_path, bag=tmp_path, view=True))
    assert names(replay) == names(plain) + ['live_view', 'foxglove_bridge']
    assert all(replay.node(n).parameters['use_sim_time'] is True for n in ('live_view', 'foxglove_bridge'))
    # The gate counts the live view's subscriptions to its outputs on top of the pipeline's, so that the view's
    # cannot open it before a slow starter (the detector) is there.
    without = plain.node('frame_gate').parameters
    assert replay.node('frame_gate').parameters == {
        **without, 'expect_subscribers.left_image': without['expect_subscribers.left_image'] + 1,
        'expect_subscribers.left_info': without['expect_subscribers.left_info'] + 1}
    bridge = replay.node('foxglove_bridge')
    assert (bridge.package, bridge.executable) == ('weed_bringup', 'foxglove_bridge')
    assert [f.name for f in bridge.parameter_files] == ['foxglove_bridge.yaml']
    live = pipeline_graph(PipelineOptions(output=tmp_path, bag=None, lossless=False, view=True))
    assert live.node('live_view').parameters['use_sim_time'] is False   # the camera's clock
    assert 'live_view' not in names(pipeline_graph(PipelineOptions(output=tmp_path, bag=None)))


def test_the_live_camera_publishes_to_the_frame_gate(tmp_path):
    graph = pipeline_graph(PipelineOptions(output=tmp_path, bag=None, lossless=False))
    assert graph.node('camera').remappings == [(f'stereo/{topic}', f'/camera/{topic}') for topic in CAMERA_TOPICS]
    assert 'frame_gate' in names(graph)


def test_bundled_graph_files_are_valid(monkeypatch, tmp_path):
    monkeypatch.setenv('WEEDBOT_BAG', str(tmp_path))
    monkeypatch.setenv('WEEDBOT_OUTPUT', str(tmp_path))
    from ament_index_python.packages import get_package_share_directory
    config = Path(get_package_share_directory('weed_bringup')) / 'config'
    graphs = sorted(config.glob('*.graph.yaml'))
    assert {'replay.graph.yaml', 'view.graph.yaml'} <= {g.name for g in graphs}
    for path in graphs:
        assert load_graph(path).nodes
