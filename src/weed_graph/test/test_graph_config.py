"""Graph file parsing and validation: what a user gets told about a broken file."""
from __future__ import annotations

from pathlib import Path

import pytest

from weed_graph.config import GraphConfigError, load_graph, parse_graph


def parse(document, tmp_path: Path):
    return parse_graph(document, tmp_path / 'graph.yaml')


def relay(name='relay_a', **extra):
    """A node spec of a real installed executable (the bag tool; the runner only starts it)."""
    return {'name': name, 'package': 'weed_bag', 'executable': 'bag', **extra}


def test_a_valid_graph_builds_ros_arguments(tmp_path, monkeypatch):
    (tmp_path / 'relay.yaml').write_text('relay_a:\n  ros__parameters:\n    input_topic: /a\n')
    monkeypatch.setenv('WEEDBOT_TEST_TOPIC', '/b')
    graph = parse({
        'namespace': '/weedbot',
        'nodes': [relay(parameters=['relay.yaml', {'output_topic': '$(env WEEDBOT_TEST_TOPIC)', 'type': ''}],
                        remappings={'/x': '/y'}, shutdown_order=0, on_exit='shutdown')],
    }, tmp_path)
    node = graph.node('relay_a')
    command = node.command()
    assert Path(command[0]).name == 'bag' and Path(command[0]).is_file()
    assert command[1:5] == ['--ros-args', '-r', '__node:=relay_a', '-r']
    assert '__ns:=/weedbot' in command
    assert ['--params-file', str(tmp_path / 'relay.yaml')] == command[command.index('--params-file'):][:2]
    assert "type:=''" in command
    assert '/x:=/y' in command
    assert node.on_exit == 'shutdown' and node.shutdown_order == 0


def test_restart_parameters_apply_only_to_a_restart(tmp_path, monkeypatch):
    monkeypatch.setenv('WEEDBOT_TEST_TOPIC', '/after')
    graph = parse({'nodes': [relay(parameters=[{'output_topic': '/first', 'type': 'std_msgs/msg/String'}],
                                   restart_parameters={'output_topic': '$(env WEEDBOT_TEST_TOPIC)'})]}, tmp_path)
    node = graph.node('relay_a')
    assert 'output_topic:=/first' in node.command() and 'output_topic:=/after' not in node.command()
    restarted = node.command(restart=True)
    assert 'output_topic:=/after' in restarted and 'output_topic:=/first' not in restarted
    assert 'type:=std_msgs/msg/String' in restarted
    with pytest.raises(GraphConfigError, match=r'restart_parameters: must be a mapping of parameters'):
        parse({'nodes': [relay(restart_parameters=['relay.yaml'])]}, tmp_path)


def test_substitutions_in_arguments(tmp_path, monkeypatch):
    monkeypatch.setenv('WEEDBOT_TEST_BAG', '/data/bag')
    graph = parse({'nodes': [relay(arguments=['$(env WEEDBOT_TEST_BAG)', '$(env WEEDBOT_UNSET fallback)',
                                              '$(find-pkg-share weed_bag)'])]}, tmp_path)
    arguments = graph.nodes[0].arguments
    assert arguments[:2] == ['/data/bag', 'fallback']
    assert Path(arguments[2]).is_dir()


def test_unknown_keys_are_named_with_a_suggestion(tmp_path):
    with pytest.raises(GraphConfigError) as error:
        parse({'nodes': [relay(paramters=[])], 'shutdown_timout': 3}, tmp_path)
    text = str(error.value)
    assert "nodes[0] (relay_a).paramters: unknown key (did you mean 'parameters'?)" in text
    assert "graph.shutdown_timout: unknown key (did you mean 'shutdown_timeout'?)" in text


def test_missing_executable_and_package_are_named(tmp_path):
    with pytest.raises(GraphConfigError) as error:
        parse({'nodes': [relay(executable='bagg'), relay('b', package='no_such_pkg')]}, tmp_path)
    text = str(error.value)
    assert "package 'weed_bag' has no executable 'bagg'; it has: bag" in text
    assert "package 'no_such_pkg' is not installed" in text


def test_every_problem_is_reported_at_once(tmp_path):
    with pytest.raises(GraphConfigError) as error:
        parse({'nodes': [
            relay(on_exit='sometimes', max_restarts=-1, parameters=['missing.yaml']),
            relay(),
            {'package': 'weed_bag'},
        ]}, tmp_path)
    text = str(error.value)
    assert "on_exit: must be one of restart, shutdown, ignore, got 'sometimes'" in text
    assert 'max_restarts: must be a non-negative integer' in text
    assert 'missing.yaml does not exist' in text
    assert "'relay_a' is used by another node" in text
    assert 'nodes[2].name: is required' in text
    assert 'nodes[2].executable: is required' in text


@pytest.mark.parametrize('document, message', [
    ([], 'a graph file is a mapping'),
    ({'nodes': []}, 'nodes: must be a non-empty list'),
    ({'nodes': [relay(env='X=1')]}, 'env: must be a mapping'),
    ({'nodes': [relay(arguments=['$(env WEEDBOT_UNSET_VARIABLE)'])]}, 'variable is not set'),
])
def test_malformed_documents(tmp_path, document, message):
    with pytest.raises(GraphConfigError, match=message.replace('(', r'\(').replace(')', r'\)')):
        parse(document, tmp_path)


def test_files_that_are_not_graphs(tmp_path):
    with pytest.raises(GraphConfigError, match='no such graph file'):
        load_graph(tmp_path / 'absent.yaml')
    (tmp_path / 'bad.yaml').write_text('nodes: [\n')
    with pytest.raises(GraphConfigError, match='not valid YAML'):
        load_graph(tmp_path / 'bad.yaml')


def test_launch_file_is_valid_python_over_the_same_loader():
    """The launch package is not on PyPI, so the launch file cannot run here; it must at least compile."""
    path = Path(__file__).resolve().parents[1] / 'launch' / 'graph.launch.py'
    source = path.read_text()
    compile(source, str(path), 'exec')
    assert 'load_graph' in source and 'generate_launch_description' in source
