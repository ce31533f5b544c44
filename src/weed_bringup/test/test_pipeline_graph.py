"""The pipeline graph adapted to a run: live camera, real laser, backend, QoS, overrides."""
from __future__ import annotations

import pytest

from weed_bringup.pipeline import PipelineOptions, pipeline_graph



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
    graph = pipeline_graph(PipelineOptions(output=tmp_path, bag=tmp_path, backend='raft',
                                           overrides={'disparity': {'processing_scale': 0.5}}))
    disparity = graph.node('disparity').parameters
    assert disparity['backend'] == 'raft' and disparity['processing_scale'] == 0.5
    with pytest.raises(ValueError, match='backend must be one of sgbm, raft'):
        pipeline_graph(PipelineOptions(output=tmp_path, bag=tmp_path, backend='bm'))
