"""Faults: the records' analysis, the `faults` command on the whole graph, and graph isolation.

The analysis on made-up records; the `faults` command: kill -9 of each node in turn, the laser unit's
cable pulled, a stage slower than the camera; graph isolation by ROS domain.

The system tests share one `faults` run (the slowest test module) and read its faults.json; the summary
table it printed is printed again here (pytest -s shows it).
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import time

import pytest

from weed_bag.testing import bag_tool, messages_by_topic, write_string_bag
from weed_bringup.pipeline import pipeline_graph, PipelineOptions
from weed_common.ament import find_executable
from weed_common.testing import Process, reserved_domain_id, ros_env
from weed_eval.fault_injection import (ACTIVE, fault_table, FaultRecord, FaultRunError, FAULTS, faults_summary, Frames,
                                       GraphLog, INACTIVE, judge, LASER_DEVICE, LASER_DRIVER, LaserInterval, longest_on,
                                       NOT_KILLED, PIPELINE_STAGES, rss_rows, RssSample, shots_started, theil_sen_slope,
                                       topic_counts, TopicCount, vm_rss_kb)
from weed_msgs.msg import LaserState

FAULTS_TIMEOUT_S = 900.0     # measured 2 min on this 2-core machine, 4-5 min with other work beside it


# --- the analysis, on made-up records ------------------------------------------------------------------
def graph_log(*lines: tuple[float, str]) -> GraphLog:
    log = GraphLog()
    for t, text in lines:
        log.add(text, t)
    return log


def test_the_log_says_which_process_started_and_ended_and_when_the_laser_was_on():
    log = graph_log(
        (1.0, '[graph        ] started laser_device (pid 100): laser_driver/laser-device-sim'),
        (1.1, '[graph        ] started laser_driver (pid 101): laser_driver/laser_driver_node'),
        (1.5, '[laser_driver ] [INFO] [17.1] [laser_driver]: laser unit on /tmp/laser0: laser-device-sim 1.0, '
              'protocol 1, max on-time 0.5 s, heartbeat timeout 0.5 s'),
        (2.3, '[laser_device ] laser on t=2.200000 pan=0.100000 tilt=-0.050000 pan_rate=0.300000 tilt_rate=0.000000'),
        (2.5, '[laser_device ] laser off t=2.400000 pan=0.160000 tilt=-0.050000 reason=duration'),
        (3.1, '[laser_device ] laser on t=3.000000'),
        (3.4, '[graph        ] laser_device killed by SIGKILL; restart 1/5 in 0.5 s'),
        (3.9, '[graph        ] started laser_device (pid 102): laser_driver/laser-device-sim'),
        (4.0, '[laser_device ] laser on t=3.950000'),
        (4.2, '[bag_recorder ] [bag_recorder] closed /tmp/bag: 1234 messages (/a 1000, /b 234)'),
    )
    assert log.starts() == {'laser_device': [(1.0, 100), (3.9, 102)], 'laser_driver': [(1.1, 101)]}
    assert log.pid('laser_device') == 102
    # The shot still on when the unit's process died ends when the runner saw it die; the one still on
    # at the end of the log at its last line.
    assert log.laser_intervals() == [LaserInterval(2.2, 2.4, 'duration'),
                                     LaserInterval(3.0, 3.4, 'device process ended'),
                                     LaserInterval(3.95, 4.2, 'still on at the end of the log')]
    assert log.device_limits() == (0.5, 0.5)
    assert log.recorder_received() == 1234


def test_waiting_on_the_log_names_what_did_not_come():
    log = graph_log((1.0, '[detector] loading'))
    assert log.wait_for_text('detector', 'loading', timeout_s=0.1).t == 1.0
    with pytest.raises(FaultRunError, match='detector printing "ready": not within 0.2 s'):
        log.wait_for_text('detector', 'ready', timeout_s=0.2)
    log.close()
    with pytest.raises(FaultRunError, match='the graph stopped first'):
        log.wait_for_text('detector', 'ready', timeout_s=30.0)
    with pytest.raises(FaultRunError, match="never reported the laser unit's limits"):
        log.device_limits()


def test_longest_on_and_shots_in_a_window():
    shots = [LaserInterval(1.0, 1.2, 'duration'), LaserInterval(2.0, 2.45, 'watchdog'), LaserInterval(5.0, 5.2, 'stop')]
    assert longest_on(shots, 2.3, 4.0) == shots[1]           # on at the window's start counts
    assert longest_on(shots, 3.0, 4.0) is None
    assert shots_started(shots, 1.5, 5.0) == [shots[1]]
    assert shots_started(shots, 0.0, 1.0) == []


def kill_record(node: str, **fields) -> FaultRecord:
    fault = next(f for f in FAULTS if f.node == node and f.kind == 'kill')
    values = {'injected_at': 10.0, 'injected_bag_ns': 1_000, 'pid': 7, 'restarted_at': 11.0,
              'restarted_bag_ns': 1_100, 'back_at': 15.0, 'window_end': 20.0, 'window_end_bag_ns': 2_000}
    return FaultRecord(fault, **{**values, **fields})


def test_judging_a_killed_stage():
    log = graph_log((1.0, '[graph] started detector (pid 5): x'), (1.0, '[graph] started localizer (pid 6): x'),
                    (11.0, '[graph] started detector (pid 7): x'), (21.0, '[graph] started localizer (pid 8): x'))
    # 1_900 came out, seen by the injector only (the recorder not matched yet); 1_200 came out unrecorded
    # as admitted too.
    frames = Frames(captured=[900, 1_000, 1_200, 1_500, 1_900, 2_000], admitted={1_000, 1_500, 1_900},
                    recorded_out={1_500}, observed_out={1_200, 1_500, 1_900})
    verdict = judge(kill_record('detector'), log, [LaserInterval(12.0, 12.2, 'duration')], [9.0, 10.5, 16.0], frames)
    assert (verdict.restarted_after_s, verdict.back_after_s) == (1.0, 5.0)
    assert verdict.targets_until_back == 1 and verdict.others_restarted == []    # the localizer's start is later
    # By capture stamp in [1000, 2000): 4 captured, 4 admitted, 3 out (2 of them unrecorded), 1 lost inside
    # (the frame the stage held).
    assert (verdict.frames_captured, verdict.frames_admitted, verdict.frames_reached, verdict.frames_lost_inside,
            verdict.targets_unrecorded) == (4, 4, 3, 1, 2)
    assert verdict.longest_on_s == pytest.approx(0.2) and verdict.shots_before_ask is None and verdict.survived

    # Another node starting again within the fault's window, or the node not back: not survived.
    assert not judge(kill_record('detector', window_end=30.0), log, [], [], frames).survived
    assert not judge(kill_record('detector', back_at=None, error='x: not within 1 s'), log, [], [], frames).survived


def test_judging_a_laser_fault():
    log = graph_log((1.0, '[graph] started laser_driver (pid 5): x'), (11.0, '[graph] started laser_driver (pid 7): x'),
                    (12.0, '[laser_driver] [ERROR] [17.2] [laser_driver]: device reports: heartbeat timeout: no '
                           'frame for 0.502 s'))
    record = kill_record(LASER_DRIVER, state_before_ask=(INACTIVE, False), asked_at=16.0, fired_at=16.5)
    frames = Frames([], set(), set(), set())
    shots = [LaserInterval(9.9, 10.1, 'duration'), LaserInterval(16.5, 16.7, 'duration')]
    silent = judge(record, log, shots, [], frames)
    assert silent.shots_before_ask == 0 and silent.fired_after_ask and silent.survived
    assert silent.driver_noticed == 'device reports: heartbeat timeout: no frame for 0.502 s'
    assert silent.longest_on_s == pytest.approx(0.2)
    # A shot after the fault and before the ask: the laser re-armed unasked.
    unasked = judge(record, log, [LaserInterval(13.0, 13.2, 'duration')], [], frames)
    assert unasked.shots_before_ask == 1 and not unasked.survived
    assert unasked.problems == ['1 shots before asked']
    assert '| inactive, disarmed; 1 shots before asked; fired once asked | NO: 1 shots before asked |' \
        in fault_table([unasked])


def test_the_plan_kills_every_node_but_the_source_and_the_recorder(monkeypatch, tmp_path):
    for name in ('WEEDBOT_BAG', 'WEEDBOT_OUTPUT', 'WEEDBOT_RATE'):    # pipeline_graph sets them
        monkeypatch.setenv(name, '')
    graph = pipeline_graph(PipelineOptions(output=tmp_path, bag=tmp_path))
    killed = {f.node for f in FAULTS if f.kind == 'kill'}
    assert killed | set(NOT_KILLED) == {node.name for node in graph.nodes} and not killed & set(NOT_KILLED)
    assert [f.label for f in FAULTS if f.kind == 'unplug'] == ['serial device unplugged and plugged back in']
    assert all(f.back_line is None for f in FAULTS if f.node in PIPELINE_STAGES)
    # Restarted, the driver comes up inactive: the graph's first start activates it, a restart does not.
    driver = graph.node(LASER_DRIVER)
    assert driver.parameters['start_state'] == 'active' and driver.restart_parameters == {'start_state': 'inactive'}
    robot = pipeline_graph(PipelineOptions(output=tmp_path, bag=None, laser_port='/dev/ttyACM0')).node(LASER_DRIVER)
    assert robot.parameters['start_state'] == robot.restart_parameters['start_state'] == 'inactive'


def test_memory_trend_tells_a_leak_from_a_step():
    leak = [RssSample(t, 'a', 1, 1000 + 10 * t) for t in range(0, 60, 5)]            # 10 kB/s all along
    step = [RssSample(t, 'b', 2, 1000 + (30_000 if t >= 50 else 0)) for t in range(0, 60, 5)]   # a stall near the end
    rows = {row.node: row for row in rss_rows(leak + step, start=0.0, end=55.0)}
    assert rows['a'].trend_kb_per_min == pytest.approx(600.0) and rows['a'].growth_kb == 550
    assert rows['b'].trend_kb_per_min == 0.0 and rows['b'].growth_kb == 30_000 and rows['b'].max_kb == 31_000
    assert theil_sen_slope([(0.0, 1.0)]) == 0.0
    # A restarted process: its row is the new process's.
    restarted = rss_rows([RssSample(0.0, 'c', 3, 500), RssSample(5.0, 'c', 4, 700), RssSample(10.0, 'c', 4, 710)],
                         start=0.0, end=10.0)
    assert (restarted[0].pid, restarted[0].start_kb, restarted[0].samples) == (4, 700, 2)


def test_resident_memory_is_read_from_proc():
    assert vm_rss_kb(os.getpid()) > 10_000
    child = Process(['true'], dict(os.environ))
    child.wait()
    assert vm_rss_kb(child.popen.pid) is None


def test_published_against_recorded_counts():
    statuses = {'/frame_gate': {'frames forwarded total': '12'}, '/localizer': {'frames out total': '11'}}
    rows = {row.topic: row for row in topic_counts(statuses, {'/stereo/left/image_rect': 12, '/weeds/targets': 10})}
    assert rows['/stereo/left/image_rect'] == TopicCount('/stereo/left/image_rect', '/frame_gate', 12, 12)
    assert rows['/stereo/left/image_rect'].lost == 0 and rows['/weeds/targets'].lost == 1
    assert rows['/detections'].published is None and rows['/detections'].lost is None


def test_tables_and_summary():
    log = graph_log((1.0, '[graph] started detector (pid 5): x'), (11.0, '[graph] started detector (pid 7): x'))
    verdict = judge(kill_record('detector'), log, [LaserInterval(12.0, 12.2, 'duration')], [],
                    Frames([], set(), set(), set()))
    table = fault_table([verdict])
    assert table.splitlines()[2] == '| kill -9 detector | 1.0 | 5.0 | 0 | none | 0 / 0 / 0 / 0 | 0.200 |  | yes |'
    summary = '\n'.join(faults_summary([verdict], 0.5, 0.5, 100, 100))
    assert '- Faults injected: 1 (kill -9 detector); not killed: bag_player (the camera' in summary
    assert 'Survived: 1 of 1' in summary
    assert '0 target arrays came out but are not in the bag' in summary
    assert 'received 100, its bag holds 100: 0 lost' in summary
    assert 'longest on-time after any fault 0.200 s (the unit caps a shot at 0.5 s' in summary


# --- the whole graph under faults --------------------------------------------------------------------
@pytest.fixture(scope='module')
def faults_run(tmp_path_factory) -> dict:
    output = tmp_path_factory.mktemp('faults')
    with reserved_domain_id() as domain_id:
        started = time.monotonic()
        run = Process([find_executable('weed_eval', 'faults'), '--output', output, '--slow-duration', '30'],
                      ros_env(domain_id))
        status = run.wait(FAULTS_TIMEOUT_S)
    assert (output / 'faults.json').is_file(), run.output[-5000:]
    report = json.loads((output / 'faults.json').read_text())
    print(f"\n{(output / 'faults.md').read_text()}\n(faults took {time.monotonic() - started:.0f} s)")
    report.update(status=status, output=str(run.output), folder=output)
    return report


def verdicts_of(run: dict) -> dict[str, dict]:
    return {v['label']: v for v in run['verdicts']}


def test_each_killed_node_comes_back_and_the_rest_keep_running(faults_run):
    verdicts = verdicts_of(faults_run)
    assert len(verdicts) == len(FAULTS)
    for label, v in verdicts.items():
        assert not v['error'] and v['back_after_s'] is not None, v
        assert v['others_restarted'] == [], v
    for stage in PIPELINE_STAGES:
        # Back = a frame captured after the restart reached /weeds/targets.
        assert verdicts[f'kill -9 {stage}']['frames_reached'] > 0
    for node in ('weeds_report', 'topic_monitor', LASER_DEVICE, LASER_DRIVER):
        # Not on the frames' path: targets went on coming out while it came back.
        assert verdicts[f'kill -9 {node}']['targets_until_back'] > 0, node
    assert faults_run['graph_status'] == 0 and faults_run['status'] == 0, faults_run['output'][-3000:]


def test_the_laser_is_never_on_longer_than_its_maximum_and_is_off_while_the_driver_is_dead(faults_run):
    limits = faults_run['device_limits']
    tick_s = 0.05     # the simulator's loop (2 ms), and its scheduling on a loaded CPU
    for interval in faults_run['laser_intervals']:
        assert interval['off'] - interval['on'] <= limits['max_on_time_s'] + tick_s, interval
    [record] = [r for r in faults_run['records'] if r['fault']['node'] == LASER_DRIVER and r['fault']['kind'] == 'kill']
    killed = record['injected_at']
    on_at_kill = [i for i in faults_run['laser_intervals'] if i['on'] <= killed <= i['off']]
    # Killed during a shot: the shot ends (its own duration, or the unit's watchdog), and nothing fires
    # again until the restarted driver is activated.
    assert on_at_kill and on_at_kill[0]['off'] <= killed + limits['heartbeat_timeout_s'] + tick_s
    assert not [i for i in faults_run['laser_intervals'] if killed < i['on'] < record['asked_at']]
    assert verdicts_of(faults_run)[f'kill -9 {LASER_DRIVER}']['longest_on_s'] <= limits['max_on_time_s'] + tick_s


def test_a_restarted_driver_comes_up_inactive_and_fires_only_once_activated(faults_run):
    v = verdicts_of(faults_run)[f'kill -9 {LASER_DRIVER}']
    assert v['state_before_ask'] == [INACTIVE, False] and v['shots_before_ask'] == 0 and v['fired_after_ask']
    # The unit made itself safe meanwhile: the new driver found its watchdog's fault latched.
    assert 'heartbeat timeout' in v['driver_noticed']


@pytest.mark.parametrize('label', [f'kill -9 {LASER_DEVICE}', 'serial device unplugged and plugged back in'])
def test_a_vanished_serial_device_is_noticed_and_the_driver_reconnects_disarmed(faults_run, label):
    v = verdicts_of(faults_run)[label]
    assert 'serial link to' in v['driver_noticed'] and 'lost' in v['driver_noticed']
    assert v['state_before_ask'] == [ACTIVE, False] and v['shots_before_ask'] == 0 and v['fired_after_ask']
    log = (Path(faults_run['folder']) / 'faults' / 'graph.log').read_text()
    assert 'laser-device-sim: unplugged t=' in log and 'laser unit reconnected' in log


def test_the_driver_counts_each_lost_link(faults_run):
    # Its /diagnostics: the unit's process killed and its cable pulled, both after the driver's own restart.
    assert int(faults_run['driver_diagnostics'][f'fault {LaserState.FAULT_LINK_LOST} total']) == 2


def test_nothing_the_recorder_received_is_lost(faults_run):
    recorder = faults_run['recorder']
    assert recorder['received'] == recorder['recorded'] > 0


def test_a_slow_stage_drops_stale_frames_and_latency_stays_bounded(faults_run):
    slow = faults_run['slow_stage']
    assert slow['status'] == 0
    # RAFT-Stereo takes seconds a frame; the camera gives one every 0.1 s: nearly all are dropped at the gate.
    assert slow['reached'] >= 3 and slow['dropped_at_gate'] > 5 * slow['admitted']
    # Every admitted frame came out, but perhaps the first (see test_soak).
    assert slow['lost_inside'] == int(slow['first_admitted_lost'])
    # A frame that comes out waited for no other: its latency is one pass, not a queue's worth.
    assert slow['end_to_end_ms']['max'] <= 2 * slow['critical_path_ms']
    assert slow['latency_trend']['grew'] is not True


# --- isolation ---------------------------------------------------------------------------------------
def test_a_graph_on_another_domain_is_not_seen(env, tmp_path):
    """A publisher on domain A reaches a subscriber on A and none on B, both loopback only."""
    write_string_bag(tmp_path / 'input', 20, period_ns=100_000_000)
    with reserved_domain_id() as other_domain:
        env_b = ros_env(other_domain)
        assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == env_b['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
        recorders = {name: Process([bag_tool(), 'record', '/in', '-o', tmp_path / name, '--no-progress'], e)
                     for name, e in (('same', env), ('other', env_b))}
        for recorder in recorders.values():
            recorder.wait_for_line('recording to')
        player = Process([bag_tool(), 'play', tmp_path / 'input', '--loop', '--no-progress'], env)
        recorders['same'].wait_for_line('subscribed to /in', timeout=20)
        time.sleep(5.0)     # the other domain's recorder has had every chance to discover it
        assert player.stop() == 0
        for recorder in recorders.values():
            assert recorder.stop() == 0
    assert len(messages_by_topic(tmp_path / 'same').get('/in', [])) >= 10
    assert 'subscribed to /in' not in recorders['other'].output
    assert messages_by_topic(tmp_path / 'other') == {}
