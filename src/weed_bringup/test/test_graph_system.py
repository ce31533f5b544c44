"""The graph runner with real node processes: data through a chain, restarts, shutdown.

The nodes are this package's relays and weed_bag's player and recorder.
"""
from __future__ import annotations

import os
from pathlib import Path
import re
import signal
import time

import yaml

from weed_bag import BagReader
from weed_bag.testing import bag_tool, messages_by_topic, write_string_bag
from weed_common.ament import find_executable
from weed_common.cdr import same_payload
from weed_common.testing import DiagnosticsPeer, pid_alive, Process

STARTED = re.compile(r'started (\w+) \(pid (\d+)\)')


def chain_graph(tmp_path: Path, output: Path, **relay_b_options) -> Path:
    """relay_a: /in -> /mid, relay_b: /mid -> /out, and a recorder of /out."""
    def relay(name, source, target, **extra):
        return {'name': name, 'package': 'weed_bringup', 'executable': 'relay',
                'parameters': [{'input_topic': source, 'output_topic': target, 'type': 'std_msgs/msg/String'}],
                **extra}

    graph = {
        'shutdown_timeout': 10.0,
        'nodes': [
            relay('relay_a', '/in', '/mid', shutdown_order=0),
            relay('relay_b', '/mid', '/out', shutdown_order=10, **relay_b_options),
            {'name': 'recorder', 'package': 'weed_bag', 'executable': 'bag',
             'arguments': ['record', '/out', '-o', str(output), '--no-progress'], 'shutdown_order': 100},
        ],
    }
    path = tmp_path / 'chain.graph.yaml'
    path.write_text(yaml.safe_dump(graph))
    return path


def start_graph(graph: Path, env) -> Process:
    return Process([find_executable('weed_graph', 'graph'), graph], env)


def started_pids(runner: Process) -> dict[str, list[int]]:
    pids: dict[str, list[int]] = {}
    for line in runner.lines:
        match = STARTED.search(line)
        if match and line.startswith('[graph'):
            pids.setdefault(match.group(1), []).append(int(match.group(2)))
    return pids


def wait_until_connected(runner: Process, start: int = 0) -> None:
    """relay_b hears relay_a and the recorder hears relay_b: the chain behind /in is whole."""
    runner.wait_for_line(lambda line: line.startswith('[relay_b') and '/mid: publisher connected' in line, start=start)
    runner.wait_for_line(lambda line: line.startswith('[recorder') and '/out: publisher connected' in line, start=start)


def play(bag: Path, env) -> None:
    player = Process([bag_tool(), 'play', bag, '--wait-for-subscribers', '10', '--rate', '4', '--no-progress'], env)
    assert player.wait(60) == 0, player.output


def test_bag_through_two_nodes_then_ctrl_c_stops_all_in_order(env, tmp_path):
    payloads = write_string_bag(tmp_path / 'input', 200)
    runner = start_graph(chain_graph(tmp_path, tmp_path / 'output'), env)
    wait_until_connected(runner)
    with DiagnosticsPeer() as peer:
        play(tmp_path / 'input', env)
        # Ctrl-C once the chain has passed every message on: a relay still behind on a loaded machine
        # would drop what it had not taken yet, which is not the shutdown order this test is about.
        peer.spin_until(lambda: int(peer.values('/relay_b').get('messages total', 0)) == 200, timeout=30,
                        explain=lambda: str(peer.values('/relay_b')))
    pids = started_pids(runner)
    assert runner.stop(30) == 0, runner.output

    for name, [pid] in pids.items():
        assert not pid_alive(pid), f'{name} (pid {pid}) outlived the runner'
    stopping = [line.split('stopping ')[1] for line in runner.lines if '] stopping ' in line]
    assert stopping == ['relay_a (shutdown_order 0)', 'relay_b (shutdown_order 10)', 'recorder (shutdown_order 100)']
    # The recording is complete and indexed: every message, in order, unchanged.
    recorded = messages_by_topic(tmp_path / 'output')['/out']
    assert len(recorded) == 200
    assert all(map(same_payload, payloads, recorded))
    assert BagReader(tmp_path / 'output').metadata.message_count == 200


def test_a_killed_node_is_restarted_and_the_graph_works_again(env, tmp_path):
    write_string_bag(tmp_path / 'input', 50)
    runner = start_graph(chain_graph(tmp_path, tmp_path / 'output', restart_delay=0.2), env)
    wait_until_connected(runner)
    [old_pid] = started_pids(runner)['relay_b']
    mark = len(runner.lines)
    os.kill(old_pid, signal.SIGKILL)
    runner.wait_for_line('relay_b killed by SIGKILL; restart 1/5 in 0.2 s', start=mark)
    runner.wait_for_line(lambda line: 'started relay_b' in line, start=mark)
    wait_until_connected(runner, start=mark)
    new_pid = started_pids(runner)['relay_b'][-1]
    assert new_pid != old_pid and pid_alive(new_pid)
    play(tmp_path / 'input', env)
    assert runner.stop(30) == 0, runner.output
    assert len(messages_by_topic(tmp_path / 'output')['/out']) == 50
    assert not pid_alive(new_pid)


def test_a_restarted_node_gets_its_restart_parameters(env, tmp_path):
    graph = tmp_path / 'restart.graph.yaml'
    graph.write_text(yaml.safe_dump({'nodes': [
        {'name': 'relay_a', 'package': 'weed_bringup', 'executable': 'relay', 'restart_delay': 0.1,
         'parameters': [{'input_topic': '/in', 'output_topic': '/first', 'type': 'std_msgs/msg/String'}],
         'restart_parameters': {'output_topic': '/after_restart'}},
    ]}))
    runner = start_graph(graph, env)
    runner.wait_for_line('relaying /in -> /first')
    mark = len(runner.lines)
    os.kill(started_pids(runner)['relay_a'][0], signal.SIGKILL)
    runner.wait_for_line('relaying /in -> /after_restart', start=mark)
    assert runner.stop(30) == 0, runner.output


def test_a_node_that_keeps_failing_stops_the_graph_with_an_error(env, tmp_path):
    graph = tmp_path / 'failing.graph.yaml'
    graph.write_text(yaml.safe_dump({'nodes': [
        {'name': 'broken', 'package': 'weed_bringup', 'executable': 'relay',
         'parameters': [{'type': 'no_such_msgs/msg/Nothing'}], 'max_restarts': 2, 'restart_delay': 0.1},
    ]}))
    runner = start_graph(graph, env)
    assert runner.wait(60) == 1
    # The node says why it cannot start; the runner retries, then gives up.
    assert "unknown message type 'no_such_msgs/msg/Nothing'" in runner.output
    assert 'restart 2/2' in runner.output
    assert 'broken exited with status 2; gave up after 2 restarts' in runner.output


def test_invalid_graph_file_is_one_error_and_status_2(env, tmp_path):
    graph = tmp_path / 'typo.graph.yaml'
    graph.write_text(yaml.safe_dump({'nodes': [{'name': 'a', 'package': 'weed_bringup', 'executable': 'relai'}]}))
    runner = start_graph(graph, env)
    assert runner.wait() == 2
    assert len(runner.lines) == 1 and "has no executable 'relai'" in runner.lines[0]


def test_hold_until_ends_when_the_graph_has_answered_the_last_frame(env, bundled_bag):
    """`--hold-until`: the player leaves once the awaited topic carries the last played stamp."""
    relay = Process([find_executable('weed_bringup', 'relay'), '--ros-args',
                     '-p', 'input_topic:=/stereo/left/image_rect', '-p', 'output_topic:=/answer',
                     '-p', 'type:=sensor_msgs/msg/Image'], env)
    relay.wait_for_line('relaying')
    started = time.monotonic()
    player = Process([bag_tool(), 'play', bundled_bag, '--topics', '/stereo/left/image_rect',
                      '--wait-for-subscribers', '10', '--hold', '60',
                      '--hold-until', '/answer:=/stereo/left/image_rect',
                      '--no-progress'], env)
    assert player.wait(90) == 0, player.output
    # The relay answers within milliseconds: far sooner than the 60 s the hold allows.
    assert time.monotonic() - started < 30, player.output
    assert relay.stop() == 0
