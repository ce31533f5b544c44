"""`faults` and `soak`: the pipeline graph under faults and under load (what is checked: fault_injection).

    ./ws run weed_eval faults --output DIR [--bag BAG] [--slow-duration S]
    ./ws run weed_eval soak --rate R --duration S --output DIR [--bag BAG] [--sample-period S]

Both run the replay graph (config/replay.graph.yaml) in robot mode: the frame gate admits one frame at a
time and the image subscribers keep only the newest frame. The player loops BAG (default: the bundled
sim_static_300mm) as one long recording (`bag play --loop --restamp`), playing only the camera's topics;
the recorder also takes the camera's left camera_info, so each capture's fate is in the bag.

`faults` injects the plan of fault_injection.FAULTS one after the other into one graph, each once the
graph is back from the one before (the frame gate lets a frame lost inside a killed stage go after 3 s
here: the bundled bag's frames take well under a second), then runs a second graph whose disparity stage
is RAFT-Stereo, slower than the camera, for --slow-duration seconds. It writes DIR/faults.md (the tables
it prints), DIR/faults.json (every record and verdict), and per graph its log and recorded bag
(DIR/faults/, DIR/slow_stage/). Its status is 0 when every fault was survived, 1 otherwise.

`soak` replays at R times the camera's rate for S seconds after the first targets, samples each
process's resident memory every --sample-period seconds, then pauses the player, lets the pipeline
drain and stops. It writes DIR/soak.md, DIR/soak.json (with every memory sample), DIR/graph.log and
DIR/bag.

In both the player starts paused and plays once the frame gate is open and the recorder has matched
every pipeline topic's publisher: a message published before that would never reach the bag.

An rclpy node of this process (its own context, the ROS domain of the environment) follows the replay's
clock, the targets and the laser driver's state, and makes the requests an operator would: activate the
restarted driver, arm it, pause the player.
"""
from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import asdict
import json
import os
from pathlib import Path
import signal
import sys
import threading
import time
from typing import Any

from weed_bag.reader import BagReader
from weed_bringup.pipeline import DEFAULT_BAG, pipeline_graph, PipelineOptions, PLAYER, RECORDER, workspace_root
from weed_common.cdr import header_stamp_ns
from weed_common.markdown import markdown_table
from weed_eval.fault_injection import (ACTIVE, Fault, fault_table, FaultRecord, FaultRunError, FAULTS, faults_summary,
                                       Frames, GraphLog, judge, LASER_DEVICE, LASER_DRIVER, PUBLISHED_COUNTERS,
                                       rss_rows, RssSample, seconds, topic_counts, vm_rss_kb)
from weed_eval.recorded_run import (CAMERA_TOPICS, CAPTURED, first_receipt_by_stamp, last_status_values, LEFT,
                                    measure_frames, record_captures, TARGETS)
from weed_graph.config import GraphConfig
from weed_graph.supervisor import GraphRunner

# A frame lost inside a killed stage holds the gate this long (the robot's default, 10 s, is meant for
# 1280x800 frames on a busy CPU).
FAULT_RUN_RELEASE_AFTER_S = 3.0
START_TIMEOUT_S = 180.0        # the graph's first targets and first shot, on a loaded 2-core machine
RESTART_TIMEOUT_S = 30.0       # a killed node's new process
BACK_TIMEOUT_S = 120.0         # the fault's back criterion (a restarted detector loads torch and its model)
QUIET_S = 3.0                  # the laser must stay silent this long, unasked, once the graph is back
UNPLUGGED_S = 2.0              # the cable stays out this long (four of the unit's heartbeat timeouts)
FIRE_TIMEOUT_S = 30.0          # the laser's first shot once asked
DRAIN_S = {'sgbm': 5.0, 'raft': 30.0}   # after pausing: the frame inside comes out, the last statuses go out


class Observer:
    """The injector's rclpy node.

    The replay's clock, the targets as they arrive, the laser driver's state, and the requests an
    operator makes (activate, arm, pause the source).
    """

    def __init__(self, log: GraphLog) -> None:
        from lifecycle_msgs.srv import ChangeState
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from rosgraph_msgs.msg import Clock
        from std_srvs.srv import SetBool, Trigger

        from weed_common.qos import publisher_qos
        from weed_msgs.msg import LaserState, WeedTargetArray

        self._log = log
        self._lock = threading.Lock()
        self.bag_ns = 0                                          # the newest /clock
        self.targets: list[tuple[float, int]] = []               # (time.monotonic() of arrival, capture stamp)
        self.laser_states: list[tuple[float, int, bool]] = []    # (arrival, lifecycle state, armed)
        self.context = rclpy.Context()
        # The graph runner owns Ctrl-C and SIGTERM in this process.
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('fault_injector', context=self.context)
        self.node.create_subscription(Clock, '/clock', self._on_clock, 10)
        self.node.create_subscription(WeedTargetArray, TARGETS, self._on_targets, publisher_qos(), raw=True)
        self.node.create_subscription(LaserState, '/laser/state', self._on_laser_state, publisher_qos())
        self._change_state = self.node.create_client(ChangeState, f'/{LASER_DRIVER}/change_state')
        self._arm = self.node.create_client(SetBool, f'/{LASER_DRIVER}/arm')
        self._pause = self.node.create_client(Trigger, f'/{PLAYER}/pause')
        self._resume = self.node.create_client(Trigger, f'/{PLAYER}/resume')
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._spinner = threading.Thread(target=self._executor.spin, daemon=True)
        self._spinner.start()

    def close(self) -> None:
        import rclpy

        self._executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._spinner.join(timeout=2.0)

    # --- what arrives -------------------------------------------------------------------------
    def _on_clock(self, msg) -> None:
        with self._lock:
            self.bag_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec

    def _on_targets(self, data: bytes) -> None:
        with self._lock:
            self.targets.append((time.monotonic(), header_stamp_ns(data)))

    def _on_laser_state(self, msg) -> None:
        with self._lock:
            self.laser_states.append((time.monotonic(), msg.lifecycle_state, msg.armed))

    def clock_ns(self) -> int:
        with self._lock:
            return self.bag_ns

    def wait_until(self, done: Callable[[], Any], timeout_s: float, what: str) -> Any:
        """Poll `done()` until it returns something true; FaultRunError after the timeout or the graph's end."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                result = done()
            if result:
                return result
            if self._log.closed:
                raise FaultRunError(f'{what}: the graph stopped first')
            if time.monotonic() > deadline:
                raise FaultRunError(f'{what}: not within {timeout_s:g} s')
            time.sleep(0.05)

    def targets_captured_after(self, bag_ns: int, timeout_s: float) -> float:
        """When the first target array of a frame captured after `bag_ns` arrived."""
        return self.wait_until(lambda: next((t for t, stamp in self.targets if stamp > bag_ns), None), timeout_s,
                               'targets of a frame captured after the restart')

    def laser_state_after(self, t: float, timeout_s: float = 5.0) -> tuple[int, bool]:
        """(lifecycle state, armed) of the newest /laser/state that arrived after `t`."""
        state = self.wait_until(lambda: next((s for s in reversed(self.laser_states) if s[0] > t), None), timeout_s,
                                'a /laser/state from the driver')
        return state[1], state[2]

    # --- requests ------------------------------------------------------------------------------
    def _call(self, client, request, what: str, timeout_s: float = 10.0):
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise FaultRunError(f'{what}: no {client.srv_name} service within {timeout_s:g} s')
        future = client.call_async(request)
        deadline = time.monotonic() + timeout_s
        while not future.done():
            if time.monotonic() > deadline:
                raise FaultRunError(f'{what}: no answer within {timeout_s:g} s')
            time.sleep(0.02)
        return future.result()

    def activate(self) -> None:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        request = ChangeState.Request(transition=Transition(id=Transition.TRANSITION_ACTIVATE))
        if not self._call(self._change_state, request, 'activating the laser driver').success:
            raise FaultRunError('the laser driver refused to activate')

    def arm(self) -> None:
        from std_srvs.srv import SetBool

        response = self._call(self._arm, SetBool.Request(data=True), 'arming the laser')
        if not response.success:
            raise FaultRunError(f'the laser driver refused to arm: {response.message}')

    def pause_source(self) -> None:
        from std_srvs.srv import Trigger

        self._call(self._pause, Trigger.Request(), 'pausing the bag player')

    def resume_source(self) -> None:
        from std_srvs.srv import Trigger

        self._call(self._resume, Trigger.Request(), 'starting the bag player')


# --- the graph --------------------------------------------------------------------------------------
def looped_graph(output: Path, bag: Path, rate: float, backend: str = 'sgbm',
                 overrides: dict[str, dict[str, Any]] | None = None) -> GraphConfig:
    """The replay graph in robot mode on `bag` looped as one long recording, recording every capture.

    The player waits to be resumed (`started_up`).
    """
    graph = pipeline_graph(PipelineOptions(output=output, bag=bag, rate=rate, backend=backend, lossless=False,
                                           overrides=overrides or {}))
    graph.node(PLAYER).arguments += ['--loop', '--restamp', '--topics', *CAMERA_TOPICS, '--start-paused']
    record_captures(graph)
    return graph


def run_graph(graph: GraphConfig, output: Path,
              work: Callable[[GraphLog, Observer], Any]) -> tuple[int, GraphLog, Observer, Any]:
    """Run the graph with `work(log, observer)` beside it (a thread); stop the graph when the work is done.

    The runner needs this thread (it handles Ctrl-C and SIGTERM). Returns the graph's status, its log,
    the observer (closed; what it saw stays) and what the work returned; an exception of the work is
    raised once the graph has stopped.
    """
    output.mkdir(parents=True, exist_ok=True)
    log = GraphLog()
    with (output / 'graph.log').open('w') as log_file:
        def out(line: str) -> None:
            log.add(line)
            log_file.write(f'{time.monotonic():.3f} {line}\n')

        runner = GraphRunner(graph, out=out)
        observer = Observer(log)
        outcome: dict[str, Any] = {}

        def background() -> None:
            try:
                outcome['result'] = work(log, observer)
            except BaseException as exc:     # raised again below, in the main thread
                outcome['error'] = exc
            finally:
                runner.request_stop()

        worker = threading.Thread(target=background, name='fault-injector', daemon=True)
        worker.start()
        try:
            status = runner.run()
        finally:
            log.close()
            worker.join(timeout=30.0)
            observer.close()
    if 'error' in outcome:
        raise outcome['error']
    return status, log, observer, outcome.get('result')


def say(text: str) -> None:
    print(f'[{Path(sys.argv[0]).name}] {text}', flush=True)


def started_up(log: GraphLog, observer: Observer) -> None:
    """Start the source once the graph is ready; then wait for the first targets and the laser's first shot.

    Ready: the frame gate is open and the recorder has matched every pipeline topic's publisher (a
    message published before the match never reaches it).
    """
    log.wait_for_text('frame_gate', 'frame gate open', START_TIMEOUT_S)
    for topic in PUBLISHED_COUNTERS:
        log.wait_for_text(RECORDER, f'{topic}: publisher connected', START_TIMEOUT_S)
    observer.resume_source()
    observer.wait_until(lambda: observer.targets, START_TIMEOUT_S, 'the first /weeds/targets')
    first_shot(log, observer)
    say('graph up: targets coming out, the laser firing')


def first_shot(log: GraphLog, observer: Observer) -> None:
    """Wait for the laser's first shot.

    A driver that disarmed itself before it (a starting graph on a loaded machine can stall its
    heartbeat past the unit's watchdog, or its targets past stale_after_s) is armed again, as the
    operator would.
    """
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        try:
            log.wait_for_text(LASER_DEVICE, 'laser on', FIRE_TIMEOUT_S)
            return
        except FaultRunError:
            if log.closed:
                raise
        if rearm_if_disarmed(observer):
            said = [line.text for line in log.lines if line.node == LASER_DRIVER and 'disarmed' in line.text]
            say(f"no shot yet, the driver had disarmed ({said[-1] if said else 'no reason logged'}): armed it again")
    driver_said = ' / '.join([line.text for line in log.lines if line.node == LASER_DRIVER][-3:])
    raise FaultRunError(f'no shot within {START_TIMEOUT_S:g} s of the first targets '
                        f'(the driver last said: {driver_said})')


def lost_inside(frames: Frames) -> dict[str, Any]:
    """How many admitted frames never came out, and whether the first admitted one is among them.

    A best-effort image subscriber that has just matched may miss its first message.
    """
    lost = frames.lost_inside()
    return {'lost_inside': len(lost), 'first_admitted_lost': bool(lost) and lost[0] == min(frames.admitted)}


def recorded_frames(bag: Path, observer: Observer) -> Frames:
    recorded = BagReader(bag)
    return Frames(captured=sorted(first_receipt_by_stamp(recorded, CAPTURED)),
                  admitted=set(first_receipt_by_stamp(recorded, LEFT)),
                  recorded_out=set(first_receipt_by_stamp(recorded, TARGETS)),
                  observed_out={stamp for _, stamp in observer.targets})


# --- faults -----------------------------------------------------------------------------------------
def inject(fault: Fault, log: GraphLog, observer: Observer) -> FaultRecord:
    """Inject one fault and follow the graph back from it; a step that does not happen in time is the record's error."""
    if fault.while_firing:
        try:
            observer.arm()        # a fresh shot list: the driver shoots every current target again
            log.wait_for_text(LASER_DEVICE, 'laser on', FIRE_TIMEOUT_S, start=len(log))
        except FaultRunError as exc:
            say(f'{fault.label}: injected without a shot on ({exc})')
    mark = len(log)
    pid = log.pid(fault.node)
    record = FaultRecord(fault, time.monotonic(), observer.clock_ns(), pid)
    say(f'{fault.label} (pid {pid})')
    try:
        if fault.kind == 'kill':
            os.kill(pid, signal.SIGKILL)
            restart = log.wait_for(lambda line: line.node == 'graph' and line.text.startswith(f'started {fault.node} '),
                                   RESTART_TIMEOUT_S, f'the runner restarting {fault.node}', mark)
        else:
            os.kill(pid, signal.SIGUSR1)
            log.wait_for_text(LASER_DRIVER, 'serial link to', RESTART_TIMEOUT_S, start=mark)
            time.sleep(UNPLUGGED_S)
            os.kill(pid, signal.SIGUSR2)
            restart = log.wait_for_text(LASER_DEVICE, 'plugged in', RESTART_TIMEOUT_S, start=mark)
        record.restarted_at, record.restarted_bag_ns = restart.t, observer.clock_ns()
        if fault.back_line is None:
            record.back_at = observer.targets_captured_after(record.restarted_bag_ns, BACK_TIMEOUT_S)
        else:
            node, text = fault.back_line
            record.back_at = log.wait_for_text(node, text, BACK_TIMEOUT_S, start=restart.index + 1).t
        if fault.ask:
            time.sleep(QUIET_S)     # does it fire unasked?
            record.state_before_ask = observer.laser_state_after(time.monotonic() - 1.0)
            asked = len(log)
            record.asked_at = time.monotonic()
            if fault.ask == 'activate':
                observer.activate()
            else:
                observer.arm()
            record.fired_at = float(log.wait_for_text(LASER_DEVICE, 'laser on', FIRE_TIMEOUT_S, start=asked)
                                    .text.split('t=')[1].split()[0])
    except FaultRunError as exc:
        record.error = str(exc)
        say(f'{fault.label}: {exc}')
    return record


def rearm_if_disarmed(observer: Observer) -> bool:
    """The operator re-arms a laser that disarmed itself, so that the next fault finds it in action.

    Between faults a laser disarms itself on stale targets while a stage was down. Returns whether it
    had to.
    """
    lifecycle, armed = observer.laser_state_after(time.monotonic() - 1.0)
    if lifecycle == ACTIVE and not armed:
        observer.arm()
        return True
    return False


def inject_all(log: GraphLog, observer: Observer) -> list[FaultRecord]:
    started_up(log, observer)
    records = []
    for fault in FAULTS:
        record = inject(fault, log, observer)
        records.append(record)
        if not log.closed:
            try:
                rearm_if_disarmed(observer)
            except FaultRunError as exc:
                record.error = '; '.join(filter(None, [record.error, f're-arming after it: {exc}']))
    end, end_bag_ns = time.monotonic(), observer.clock_ns()
    for record, following in zip(records, [*records[1:], None]):
        record.window_end = following.injected_at if following else end
        record.window_end_bag_ns = following.injected_bag_ns if following else end_bag_ns
    return records


def slow_stage_run(output: Path, bag: Path, duration_s: float) -> dict[str, Any]:
    """RAFT-Stereo as the disparity stage at the camera's rate: what the gate dropped, what the latency did."""
    def work(log: GraphLog, observer: Observer) -> None:
        started_up(log, observer)
        time.sleep(duration_s)
        observer.pause_source()
        time.sleep(DRAIN_S['raft'])

    status, _, observer, _ = run_graph(looped_graph(output, bag, rate=1.0, backend='raft'), output, work)
    frames = recorded_frames(output / 'bag', observer)
    figures = measure_frames(frames.captured, BagReader(output / 'bag'))
    counts = figures['frames']
    return {'status': status, 'captured': counts['played'], 'admitted': len(frames.admitted),
            'reached': counts['reached_targets'],
            'dropped_at_gate': counts['played'] - len(frames.admitted),
            **lost_inside(frames),
            'stages_median_ms': figures['stages_median_ms'], 'critical_path_ms': figures['critical_path_ms'],
            'end_to_end_ms': figures['end_to_end_ms'], 'latency_trend': figures['latency_trend']}


def slow_stage_table(slow: dict[str, Any]) -> str:
    trend = slow['latency_trend']
    return markdown_table(
        ['captures', 'admitted by the gate', 'dropped at the gate', 'out', 'lost inside', 'critical path (ms)',
         'latency median / max (ms)', 'first / last third median (ms)', 'latency grew'],
        [(slow['captured'], slow['admitted'], slow['dropped_at_gate'], slow['reached'], slow['lost_inside'],
          f"{slow['critical_path_ms']:.0f}",
          f"{slow['end_to_end_ms']['median']:.0f} / {slow['end_to_end_ms']['max']:.0f}",
          f"{seconds(trend['first_third_median_ms'], 0)} / {seconds(trend['last_third_median_ms'], 0)}",
          {True: 'yes', False: 'no', None: 'too few frames'}[trend['grew']])],
        [True] * 8 + [False])


def faults_main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='faults', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--output', required=True, help='output folder')
    parser.add_argument('--bag', default=None, help=f'bag to loop (default: the bundled {DEFAULT_BAG})')
    parser.add_argument('--slow-duration', type=float, default=40.0,
                        help='seconds of the slow-stage run after its first targets (0: no slow-stage run)')
    args = parser.parse_args(argv)
    output = Path(args.output)
    bag = Path(args.bag) if args.bag else workspace_root() / DEFAULT_BAG

    say(f'{len(FAULTS)} faults, one after the other, into one graph replaying {bag}')
    graph = looped_graph(output / 'faults', bag, rate=1.0,
                         overrides={'frame_gate': {'release_after_s': FAULT_RUN_RELEASE_AFTER_S}})
    try:
        status, log, observer, records = run_graph(graph, output / 'faults', inject_all)
    except FaultRunError as exc:
        print(f'faults: error: {exc} (the graph\'s log: {output / "faults" / "graph.log"})', file=sys.stderr)
        return 1
    intervals = log.laser_intervals()
    max_on_time_s, heartbeat_timeout_s = log.device_limits()
    frames = recorded_frames(output / 'faults' / 'bag', observer)
    targets_received = [t for t, _ in observer.targets]
    verdicts = [judge(record, log, intervals, targets_received, frames) for record in records]
    recorded_bag = BagReader(output / 'faults' / 'bag')
    recorded = recorded_bag.metadata.message_count
    received = log.recorder_received()
    # What the driver counted (its last status): lost links among its faults, reconnection attempts.
    driver_diagnostics = last_status_values(recorded_bag).get(f'/{LASER_DRIVER}', {})
    lines = ['## Faults during a replay', '', fault_table(verdicts), '',
             *faults_summary(verdicts, max_on_time_s, heartbeat_timeout_s, received, recorded),
             f'- Graph status at the end: {status}']
    slow = None
    if args.slow_duration > 0:
        say(f'a stage slower than the camera: RAFT-Stereo disparity, {args.slow_duration:g} s')
        try:
            slow = slow_stage_run(output / 'slow_stage', bag, args.slow_duration)
        except FaultRunError as exc:
            print(f'faults: error: {exc} (the graph\'s log: {output / "slow_stage" / "graph.log"})', file=sys.stderr)
            return 1
        lines += ['', '## A stage slower than the camera (RAFT-Stereo disparity, camera at 10 Hz)', '',
                  slow_stage_table(slow)]
    text = '\n'.join(lines) + '\n'
    (output / 'faults.md').write_text(text)
    (output / 'faults.json').write_text(json.dumps({
        'records': [asdict(r) for r in records], 'verdicts': [asdict(v) for v in verdicts],
        'laser_intervals': [asdict(i) for i in intervals],
        'device_limits': {'max_on_time_s': max_on_time_s, 'heartbeat_timeout_s': heartbeat_timeout_s},
        'recorder': {'received': received, 'recorded': recorded}, 'graph_status': status,
        'driver_diagnostics': driver_diagnostics,
        'slow_stage': slow}, indent=2) + '\n')
    print(text)
    print(f'faults: wrote {output}/faults.md and faults.json')
    return 0 if status == 0 and all(v.survived for v in verdicts) else 1


def faults_entry_point() -> None:
    sys.exit(faults_main())


# --- soak -------------------------------------------------------------------------------------------
def sample_rss(log: GraphLog, nodes: list[str], samples: list[RssSample]) -> None:
    now = time.monotonic()
    for node in nodes:
        pid = log.pid(node)
        kb = vm_rss_kb(pid)
        if kb is not None:
            samples.append(RssSample(now, node, pid, kb))


def gate_in_flight_max(recorded: BagReader) -> int | None:
    """The most frames the frame gate reported in flight at once over the run (its /diagnostics)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    seen = [int(value.value) for message in recorded.messages(['/diagnostics'])
            for status in deserialize_message(message.data, DiagnosticArray).status if status.name == '/frame_gate'
            for value in status.values if value.key == 'frames in flight']
    return max(seen, default=None)


def soak_run(output: Path, bag: Path, rate: float, duration_s: float, sample_period_s: float) -> dict[str, Any]:
    graph = looped_graph(output, bag, rate)
    nodes = [node.name for node in graph.nodes]

    def work(log: GraphLog, observer: Observer) -> tuple[list[RssSample], float, float]:
        started_up(log, observer)
        samples: list[RssSample] = []
        start = time.monotonic()
        while True:
            sample_rss(log, nodes, samples)
            if time.monotonic() - start >= duration_s:
                break
            time.sleep(min(sample_period_s, max(0.0, start + duration_s - time.monotonic())))
            if log.closed:
                raise FaultRunError('the graph stopped during the soak')
        end = time.monotonic()
        observer.pause_source()       # then every count the nodes publish is final, and recorded
        time.sleep(DRAIN_S['sgbm'])
        return samples, start, end

    status, log, observer, (samples, start, end) = run_graph(graph, output, work)
    recorded = BagReader(output / 'bag')
    frames = recorded_frames(output / 'bag', observer)
    figures = measure_frames(frames.captured, recorded)
    counts = figures['frames']
    return {
        'status': status, 'rate': rate, 'duration_s': round(end - start, 1),
        'restarted': sorted(node for node, starts in log.starts().items() if len(starts) > 1),
        'rss': [asdict(row) | {'growth_kb': row.growth_kb} for row in rss_rows(samples, start, end)],
        # Every sample (s since the start, kB), to tell a leak (growth all along) from settling.
        'rss_samples': {node: [[round(s.t - start, 1), s.kb] for s in samples if s.node == node] for node in nodes},
        'messages': [asdict(row) | {'lost': row.lost} for row in
                     topic_counts(last_status_values(recorded),
                                  {name: topic.message_count for name, topic in recorded.topics.items()})],
        'recorder': {'received': log.recorder_received(), 'recorded': recorded.metadata.message_count},
        'frames': {'captured': counts['played'], 'admitted': len(frames.admitted), 'reached': counts['reached_targets'],
                   'dropped_at_gate': counts['played'] - len(frames.admitted), **lost_inside(frames)},
        'input_rate_fps': figures['input_rate_fps'], 'output_rate_fps': figures['output_rate_fps'],
        'gate_in_flight_max': gate_in_flight_max(recorded),
        'end_to_end_ms': figures['end_to_end_ms'], 'critical_path_ms': figures['critical_path_ms'],
        'latency_trend': figures['latency_trend'],
    }


def megabytes(kb: int) -> str:
    return f'{kb / 1024:.1f}'


def soak_markdown(soak: dict[str, Any]) -> str:
    rss = markdown_table(
        ['process', 'pid', 'RSS at start (MB)', 'RSS at end (MB)', 'change (MB)', 'max (MB)', 'trend (MB/min)',
         'samples'],
        [(r['node'], r['pid'], megabytes(r['start_kb']), megabytes(r['end_kb']), f"{r['growth_kb'] / 1024:+.1f}",
          megabytes(r['max_kb']), f"{r['trend_kb_per_min'] / 1024:+.2f}", r['samples']) for r in soak['rss']],
        [False] + [True] * 7)
    messages = markdown_table(
        ['topic', 'publisher', 'published (its count)', 'recorded', 'lost'],
        [(m['topic'], m['publisher'], '-' if m['published'] is None else m['published'], m['recorded'],
          '-' if m['lost'] is None else m['lost']) for m in soak['messages']],
        [False, False, True, True, True])
    frames, e2e, trend, recorder = soak['frames'], soak['end_to_end_ms'], soak['latency_trend'], soak['recorder']
    grew = {True: 'grew (frames queued)', False: 'did not grow', None: 'too few frames to tell'}[trend['grew']]
    return '\n'.join([
        f"## Soak: {soak['rate']:g}x the camera's rate for {soak['duration_s']:g} s", '',
        rss, '', messages, '',
        f"- Frames: {frames['captured']} captured ({seconds(soak['input_rate_fps'])} /s), {frames['admitted']} "
        f"admitted by the frame gate, {frames['dropped_at_gate']} dropped there, {frames['reached']} out "
        f"({seconds(soak['output_rate_fps'])} /s), {frames['lost_inside']} lost inside",
        f"- Queues: the frame gate had at most {soak['gate_in_flight_max']} frame(s) in flight; latency capture to "
        f"targets median {e2e['median']:.0f} ms, max {e2e['max']:.0f} ms (critical path "
        f"{soak['critical_path_ms']:.0f} ms), "
        f"first / last third median {seconds(trend['first_third_median_ms'], 0)} / "
        f"{seconds(trend['last_third_median_ms'], 0)} ms: {grew}",
        f"- Recorder: received {recorder['received']}, its bag holds {recorder['recorded']}",
        f"- Restarted during the soak: {', '.join(soak['restarted']) or 'none'}; graph status {soak['status']}",
    ]) + '\n'


def soak_main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='soak', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--rate', type=float, default=2.0, help="playback speed: times the camera's rate")
    parser.add_argument('--duration', type=float, default=180.0, help='seconds of load after the first targets')
    parser.add_argument('--sample-period', type=float, default=5.0, help='seconds between memory samples')
    parser.add_argument('--output', required=True, help='output folder')
    parser.add_argument('--bag', default=None, help=f'bag to loop (default: the bundled {DEFAULT_BAG})')
    args = parser.parse_args(argv)
    output = Path(args.output)
    bag = Path(args.bag) if args.bag else workspace_root() / DEFAULT_BAG
    say(f'{bag} looped at {args.rate:g}x for {args.duration:g} s')
    try:
        soak = soak_run(output, bag, args.rate, args.duration, args.sample_period)
    except FaultRunError as exc:
        print(f'soak: error: {exc} (the graph\'s log: {output / "graph.log"})', file=sys.stderr)
        return 1
    text = soak_markdown(soak)
    (output / 'soak.md').write_text(text)
    (output / 'soak.json').write_text(json.dumps(soak, indent=2) + '\n')
    print(text)
    print(f'soak: wrote {output}/soak.md and soak.json')
    lost = any(m['lost'] for m in soak['messages']) or soak['recorder']['received'] != soak['recorder']['recorded']
    return 0 if soak['status'] == 0 and not lost and not soak['restarted'] else 1


def soak_entry_point() -> None:
    sys.exit(soak_main())
