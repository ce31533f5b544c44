"""Faults and load on the pipeline graph: what is injected, and what a run's records say about it.

ROS-free: `fault_cli` runs the graph, injects and observes; this module holds the plan and judges
the records, so that the judgement is unit-tested on made-up records.

Faults (`faults`), during a looped replay in robot mode (the frame gate drops what finds the pipeline full):
each node in turn is killed with SIGKILL; the graph runner restarts it; the other processes must keep
running and the pipeline must produce targets again from frames captured after the restart. The laser
must go off and stay off until someone asks it to fire again: the restarted laser driver comes up
inactive (the replay graph's `restart_parameters`) and fires only once activated; after the laser
unit's process was killed, or its serial cable pulled and plugged back in (the simulator's SIGUSR1 and
SIGUSR2), the driver reconnects disarmed and fires only once armed through `~/arm`. A second run has a
stage slower than the camera (RAFT-Stereo as the disparity stage): the frame gate drops the captures
that come while a frame is inside, and the latency of the frames that come out stays that of one pass.

Load (`soak`): the looped replay at a multiple of the camera's rate for minutes: each process's
resident memory sampled from /proc (flat: no leak), the latency of the frames that come out (no
growth: frames are dropped, not queued) and every message the recorder received in the bag, as many
on each pipeline topic as its publisher counted (its last /diagnostics status after the source paused).

Times: every line the graph runner prints is stamped with time.monotonic() as it arrives; the laser
simulator's on/off lines carry their own stamps on the same clock (CLOCK_MONOTONIC is machine-wide),
so the laser's on-times are exact while the order of events is known to a few tens of milliseconds.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
import itertools
import re
import statistics
import threading
import time

from weed_bringup.pipeline import LASER_DRIVER, LASER_SIMULATOR as LASER_DEVICE, PLAYER, RECORDER
from weed_common.markdown import markdown_table

PIPELINE_STAGES = ('frame_gate', 'detector', 'disparity', 'wls_refiner', 'localizer')   # on the way to the targets
# The processes no fault hits, and why.
NOT_KILLED = {
    PLAYER: "the camera's stand-in: when it ends the replay ends (on_exit: shutdown), as the graph does "
            'when the camera node exits on the robot',
    RECORDER: 'the instrument the run is judged by: everything it received must be in its bag',
    'tf_publisher': 'publishes the static transforms once (latched) and then only waits: no stage reads them, '
                    'so killing it tests nothing of the pipeline',
}
# lifecycle_msgs/State ids, as weed_msgs/LaserState reports them.
INACTIVE, ACTIVE = 2, 3


@dataclass(frozen=True)
class Fault:
    """One fault of the plan, and what shows the graph has come back from it."""

    kind: str                 # 'kill': SIGKILL of the node's process; 'unplug': the laser unit's cable pulled
    node: str                 # the graph node it hits
    # (node, text): that node printing a line holding `text` after the restart (or re-plugging) shows the
    # graph back; None: a frame captured after the restart reaching /weeds/targets does.
    back_line: tuple[str, str] | None = None
    ask: str = ''             # what the laser needs before it fires again: 'activate' (lifecycle) or 'arm' (~/arm)
    while_firing: bool = False   # injected while a shot is on: the worst moment

    @property
    def label(self) -> str:
        return f'kill -9 {self.node}' if self.kind == 'kill' else 'serial device unplugged and plugged back in'


RECONNECTED = (LASER_DRIVER, 'laser unit reconnected')
# The laser first, while the laser fires at the fresh graph's targets; then the pipeline, the report
# and the monitor.
FAULTS = (
    Fault('kill', LASER_DRIVER, (LASER_DRIVER, 'laser unit on '), ask='activate', while_firing=True),
    Fault('kill', LASER_DEVICE, RECONNECTED, ask='arm'),
    Fault('unplug', LASER_DEVICE, RECONNECTED, ask='arm'),
    *(Fault('kill', stage) for stage in PIPELINE_STAGES),
    Fault('kill', 'weeds_report', ('weeds_report', 'weed target(s)')),
    Fault('kill', 'topic_monitor', ('topic_monitor', 'topics:')),
)


class FaultRunError(RuntimeError):
    """Something the run waited for did not happen in time; the message says what."""


# --- the graph runner's output ----------------------------------------------------------------------
@dataclass(frozen=True)
class LogLine:
    t: float        # time.monotonic() when the runner printed it
    node: str       # the node whose output it is ('graph': the runner's own)
    text: str
    index: int      # its place in the log


_PREFIXED = re.compile(r'^\[(\w+)\s*\] ?(.*)$')
_STARTED = re.compile(r'^started (\w+) \(pid (\d+)\)')
_EXITED = re.compile(r'^\w+ (killed by \w+|exited with status -?\d+)')
_LASER = re.compile(r'^laser (on|off) t=([0-9.]+)(?: pan=\S+ tilt=\S+)?(?: pan_rate=\S+ tilt_rate=\S+)?'
                    r'(?: reason=(\w+))?$')
_LIMITS = re.compile(r'max on-time ([0-9.]+) s, heartbeat timeout ([0-9.]+) s')
_RECORDER_CLOSED = re.compile(r'closed .+: (\d+) messages')
_ROS_LOG_PREFIX = re.compile(r'^\[[A-Z]+\] \[[0-9.]+\] \[[^\]]*\]: ')
# What the laser driver logs when it notices the unit gone or the unit's own safety having acted.
_DRIVER_NOTICED = re.compile(r'serial link to .* lost|device (reports|fault): ')


@dataclass(frozen=True)
class LaserInterval:
    """The laser on from `on` to `off` (time.monotonic()); `reason` why it went off (the simulator's)."""

    on: float
    off: float
    reason: str

    @property
    def seconds(self) -> float:
        return self.off - self.on


class GraphLog:
    """The runner's output lines as they arrive (from its threads), and what they say."""

    def __init__(self) -> None:
        self._lines: list[LogLine] = []
        self._changed = threading.Condition()
        self._closed = False

    def close(self) -> None:
        """The graph has stopped: nothing more will come, waits give up at once."""
        with self._changed:
            self._closed = True
            self._changed.notify_all()

    @property
    def closed(self) -> bool:
        with self._changed:
            return self._closed

    def add(self, line: str, t: float | None = None) -> None:
        match = _PREFIXED.match(line)
        node, text = (match.group(1), match.group(2)) if match else ('', line)
        with self._changed:
            self._lines.append(LogLine(time.monotonic() if t is None else t, node, text, len(self._lines)))
            self._changed.notify_all()

    @property
    def lines(self) -> list[LogLine]:
        with self._changed:
            return list(self._lines)

    def __len__(self) -> int:
        with self._changed:
            return len(self._lines)

    def wait_for(self, matches: Callable[[LogLine], bool], timeout_s: float, what: str, start: int = 0) -> LogLine:
        """The first line from index `start` that matches; FaultRunError naming `what` after `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while True:
                found = next((line for line in self._lines[start:] if matches(line)), None)
                if found is not None:
                    return found
                remaining = deadline - time.monotonic()
                if self._closed:
                    raise FaultRunError(f'{what}: the graph stopped first')
                if remaining <= 0:
                    raise FaultRunError(f'{what}: not within {timeout_s:g} s')
                self._changed.wait(min(remaining, 0.2))

    def wait_for_text(self, node: str, text: str, timeout_s: float, start: int = 0) -> LogLine:
        return self.wait_for(lambda line: line.node == node and text in line.text, timeout_s,
                             f'{node} printing "{text}"', start)

    def starts(self) -> dict[str, list[tuple[float, int]]]:
        """Node -> (time, pid) of each start of its process, the first one the graph's."""
        found: dict[str, list[tuple[float, int]]] = {}
        for line in self.lines:
            match = _STARTED.match(line.text) if line.node == 'graph' else None
            if match:
                found.setdefault(match.group(1), []).append((line.t, int(match.group(2))))
        return found

    def pid(self, node: str) -> int:
        """The pid of the node's newest process."""
        return self.starts()[node][-1][1]

    def laser_intervals(self) -> list[LaserInterval]:
        """Each time the laser was on, from the simulator's own stamps.

        A shot still on when the simulator's process died (killed: the unit lost its power) ends when
        the runner saw it die, a shot still on at the end of the log at its last line: both bounds
        from above.
        """
        intervals: list[LaserInterval] = []
        on_since: float | None = None
        lines = self.lines
        for line in lines:
            if line.node == LASER_DEVICE:
                match = _LASER.match(line.text)
                if match and match.group(1) == 'on':
                    on_since = float(match.group(2))
                elif match and on_since is not None:
                    intervals.append(LaserInterval(on_since, float(match.group(2)), match.group(3) or ''))
                    on_since = None
            elif (line.node == 'graph' and on_since is not None and line.text.startswith(f'{LASER_DEVICE} ')
                  and _EXITED.match(line.text)):
                intervals.append(LaserInterval(on_since, line.t, 'device process ended'))
                on_since = None
        if on_since is not None and lines:
            intervals.append(LaserInterval(on_since, lines[-1].t, 'still on at the end of the log'))
        return intervals

    def device_limits(self) -> tuple[float, float]:
        """(max on-time, heartbeat timeout) in s, as the laser unit reported them to the driver."""
        for line in self.lines:
            match = _LIMITS.search(line.text) if line.node == LASER_DRIVER else None
            if match:
                return float(match.group(1)), float(match.group(2))
        raise FaultRunError('the laser driver never reported the laser unit\'s limits (no "laser unit on" line)')

    def recorder_received(self) -> int | None:
        """How many messages the recorder said it received, as it closed its bag (None: it did not say)."""
        for line in reversed(self.lines):
            match = _RECORDER_CLOSED.search(line.text) if line.node == RECORDER else None
            if match:
                return int(match.group(1))
        return None


# --- the laser --------------------------------------------------------------------------------------
def longest_on(intervals: Iterable[LaserInterval], start: float, end: float) -> LaserInterval | None:
    """The longest time the laser was on among the shots that were on at some moment in [start, end]."""
    overlapping = [i for i in intervals if i.off >= start and i.on <= end]
    return max(overlapping, key=lambda i: i.seconds, default=None)


def shots_started(intervals: Iterable[LaserInterval], start: float, end: float) -> list[LaserInterval]:
    """The shots that began in (start, end)."""
    return [i for i in intervals if start < i.on < end]


# --- one fault's record and verdict -----------------------------------------------------------------
@dataclass
class FaultRecord:
    """What happened around one fault, as the injector saw it (time.monotonic(); bag times in ns)."""

    fault: Fault
    injected_at: float
    injected_bag_ns: int                 # the replay's clock then: frames captured later came after the fault
    pid: int                             # the process it hit
    restarted_at: float | None = None    # the runner started the node again, or the cable was plugged back in
    restarted_bag_ns: int | None = None  # frames captured later went through the new process
    back_at: float | None = None         # the fault's back criterion met
    # Laser faults: the driver's state while the graph was back but nobody had asked yet, the ask, the
    # first shot after it.
    state_before_ask: tuple[int, bool] | None = None   # (lifecycle state, armed)
    asked_at: float | None = None
    fired_at: float | None = None
    window_end: float | None = None      # the next fault's injection, or the end of the run
    window_end_bag_ns: int | None = None
    error: str = ''                      # what did not happen in time, if anything


@dataclass(frozen=True)
class FaultVerdict:
    """One row of the faults table: what one fault did and whether the graph coped."""

    label: str
    node: str
    restarted_after_s: float | None       # injection to the node's new process (or the cable back)
    back_after_s: float | None            # injection to the back criterion
    targets_until_back: int               # target arrays out between injection and back: the rest going on
    others_restarted: list[str]           # other nodes whose process started again meanwhile (should be none)
    frames_captured: int                  # in the fault's window, by capture stamp
    frames_admitted: int
    frames_reached: int                   # ... that reached /weeds/targets
    frames_lost_inside: int               # admitted, never came out: lost in a killed stage or its pairing
    # came out, yet not in the bag: the recorder had not matched the restarted publisher yet (DDS delivers
    # nothing before the match)
    targets_unrecorded: int
    longest_on_s: float | None            # the longest shot on at some moment of the window
    shots_before_ask: int | None          # laser faults: shots between injection and the ask (must be 0)
    state_before_ask: tuple[int, bool] | None
    fired_after_ask: bool | None
    driver_noticed: str                   # laser faults: the driver's first line about the unit's fault or loss
    error: str

    @property
    def problems(self) -> list[str]:
        """Why the graph did not survive this fault.

        Not back, others restarted, for a laser fault the laser firing unasked or not once asked.
        """
        found = [self.error] if self.error else []
        if self.back_after_s is None and not self.error:
            found.append('not back')
        if self.others_restarted:
            found.append(f"{', '.join(self.others_restarted)} restarted too")
        if self.shots_before_ask:
            found.append(f'{self.shots_before_ask} shots before asked')
        if self.fired_after_ask is False and not self.error:
            found.append('silent once asked')
        return found

    @property
    def survived(self) -> bool:
        return not self.problems


@dataclass(frozen=True)
class Frames:
    """Capture stamps (ns) of a run.

    Every capture and those the frame gate admitted (from the recording), and those whose targets came
    out, as recorded and as the injector's own subscriber saw them.
    """

    captured: list[int]
    admitted: set[int]
    recorded_out: set[int]
    observed_out: set[int]

    def window(self, start_ns: int, end_ns: int | None) -> tuple[int, int, int, int, int]:
        """The counts of the frames captured in the window.

        (captured, admitted, out, admitted but lost inside, out but not recorded). A frame that came
        out was admitted, recorded so or not.
        """
        inside = [s for s in self.captured if s >= start_ns and (end_ns is None or s < end_ns)]
        out = [s for s in inside if s in self.recorded_out or s in self.observed_out]
        admitted = {s for s in inside if s in self.admitted} | set(out)
        unrecorded = [s for s in out if s not in self.recorded_out]
        return len(inside), len(admitted), len(out), len(admitted) - len(out), len(unrecorded)

    def lost_inside(self) -> list[int]:
        """The admitted frames that never came out, oldest first."""
        return sorted(self.admitted - self.recorded_out - self.observed_out)


def judge(record: FaultRecord, log: GraphLog, intervals: Sequence[LaserInterval], targets_received: Sequence[float],
          frames: Frames) -> FaultVerdict:
    """The verdict on one fault from the run's records; `targets_received`: when each target array arrived."""
    end = record.window_end if record.window_end is not None else log.lines[-1].t
    restarted_itself = record.fault.node if record.fault.kind == 'kill' else None
    others = sorted({node for node, starts in log.starts().items() for t, _ in starts
                     if record.injected_at <= t <= end and node != restarted_itself})
    back = record.back_at if record.back_at is not None else end
    longest = longest_on(intervals, record.injected_at, end)
    laser_fault = bool(record.fault.ask)
    captured, admitted, reached, lost, unrecorded = frames.window(record.injected_bag_ns, record.window_end_bag_ns)
    noticed = next((_ROS_LOG_PREFIX.sub('', line.text) for line in log.lines if line.node == LASER_DRIVER
                    and record.injected_at <= line.t <= end and _DRIVER_NOTICED.search(line.text)), '')
    return FaultVerdict(
        label=record.fault.label, node=record.fault.node,
        restarted_after_s=None if record.restarted_at is None else record.restarted_at - record.injected_at,
        back_after_s=None if record.back_at is None else record.back_at - record.injected_at,
        targets_until_back=sum(1 for t in targets_received if record.injected_at < t < back),
        others_restarted=others,
        frames_captured=captured, frames_admitted=admitted, frames_reached=reached, frames_lost_inside=lost,
        targets_unrecorded=unrecorded,
        longest_on_s=None if longest is None else longest.seconds,
        shots_before_ask=len(shots_started(intervals, record.injected_at, record.asked_at or end))
        if laser_fault else None,
        state_before_ask=record.state_before_ask if laser_fault else None,
        fired_after_ask=(record.fired_at is not None) if laser_fault else None,
        driver_noticed=noticed if laser_fault else '',
        error=record.error,
    )


# --- memory -----------------------------------------------------------------------------------------
def vm_rss_kb(pid: int) -> int | None:
    """A process's resident set size (VmRSS of /proc/PID/status, kB); None once it is gone."""
    try:
        with open(f'/proc/{pid}/status') as status:
            for line in status:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1])
    except (OSError, ValueError):
        return None
    return None    # a zombie has no VmRSS line


@dataclass(frozen=True)
class RssSample:
    t: float       # time.monotonic()
    node: str
    pid: int
    kb: int


@dataclass(frozen=True)
class RssRow:
    """One process's resident memory over the measured part of a run."""

    node: str
    pid: int
    start_kb: int      # the first sample at or after the start
    end_kb: int        # the last sample at or before the end
    max_kb: int
    samples: int
    trend_kb_per_min: float   # robust growth rate (Theil-Sen): a leak's, not a stall's one-off step

    @property
    def growth_kb(self) -> int:
        return self.end_kb - self.start_kb


def theil_sen_slope(points: Sequence[tuple[float, float]]) -> float:
    """The median of the slopes between every two points.

    It gives a steady growth (a leak) at its full rate, while a step or a spike that lasts a minority
    of the run (the machine stalling, an allocator keeping a high-water mark) hardly moves it.
    """
    slopes = [(b[1] - a[1]) / (b[0] - a[0]) for a, b in itertools.combinations(points, 2) if b[0] != a[0]]
    return statistics.median(slopes) if slopes else 0.0


def rss_rows(samples: Iterable[RssSample], start: float, end: float) -> list[RssRow]:
    """Per node (in the order first sampled), its samples within [start, end] summarised.

    A node sampled under two pids was restarted: its row is the last process's alone.
    """
    by_node: dict[str, list[RssSample]] = {}
    for sample in samples:
        if start <= sample.t <= end:
            by_node.setdefault(sample.node, []).append(sample)
    rows = []
    for node, found in by_node.items():
        last = [s for s in found if s.pid == found[-1].pid]
        rows.append(RssRow(node, last[0].pid, last[0].kb, last[-1].kb, max(s.kb for s in last), len(last),
                           60 * theil_sen_slope([(s.t, s.kb) for s in last])))
    return rows


# --- what the recorder got --------------------------------------------------------------------------
# Each pipeline topic: the node publishing it and its /diagnostics counter of what it published there
# (one message per counted frame).
PUBLISHED_COUNTERS = {
    **{topic: ('/frame_gate', 'frames forwarded total')
       for topic in ('/stereo/left/image_rect', '/stereo/right/image_rect', '/stereo/left/camera_info',
                     '/stereo/right/camera_info')},
    '/detections': ('/detector', 'detection arrays out total'),
    '/stereo/disparity': ('/disparity', 'disparities out total'),
    '/stereo/disparity_refined': ('/wls_refiner', 'refined out total'),
    **{topic: ('/localizer', 'frames out total') for topic in ('/weeds/targets', '/weeds/poses', '/weeds/markers')},
}


@dataclass(frozen=True)
class TopicCount:
    topic: str
    publisher: str
    published: int | None     # the publisher's last count (None: it never reported one)
    recorded: int

    @property
    def lost(self) -> int | None:
        return None if self.published is None else self.published - self.recorded


def topic_counts(statuses: dict[str, dict[str, str]], recorded: dict[str, int]) -> list[TopicCount]:
    """Per pipeline topic: what its publisher counted in its last status against what the bag holds."""
    rows = []
    for topic, (node, key) in PUBLISHED_COUNTERS.items():
        value = statuses.get(node, {}).get(key)
        rows.append(TopicCount(topic, node, None if value is None else int(value), recorded.get(topic, 0)))
    return rows


# --- tables -----------------------------------------------------------------------------------------
def seconds(value: float | None, digits: int = 1) -> str:
    return '-' if value is None else f'{value:.{digits}f}'


def lifecycle_name(state: int) -> str:
    return {1: 'unconfigured', INACTIVE: 'inactive', ACTIVE: 'active', 4: 'finalized'}.get(state, str(state))


def fault_table(verdicts: Sequence[FaultVerdict]) -> str:
    def laser(v: FaultVerdict) -> str:
        if v.shots_before_ask is None:
            return ''
        state = '' if v.state_before_ask is None else \
            f"{lifecycle_name(v.state_before_ask[0])}, {'armed' if v.state_before_ask[1] else 'disarmed'}; "
        fired = 'fired' if v.fired_after_ask else 'silent'
        return f'{state}{v.shots_before_ask} shots before asked; {fired} once asked'

    rows = [(v.label, seconds(v.restarted_after_s), seconds(v.back_after_s), v.targets_until_back,
             ', '.join(v.others_restarted) or 'none',
             f'{v.frames_captured} / {v.frames_admitted} / {v.frames_reached}'
             f"{f' ({v.targets_unrecorded} not in the bag)' if v.targets_unrecorded else ''} / {v.frames_lost_inside}",
             seconds(v.longest_on_s, 3), laser(v), 'yes' if v.survived else 'NO: ' + '; '.join(v.problems))
            for v in verdicts]
    return markdown_table(
        ['fault', 'restarted after (s)', 'back after (s)', 'targets until back', 'other nodes restarted',
         'frames captured / admitted / out / lost inside', 'laser longest on (s)', 'laser until asked', 'survived'],
        rows, [False, True, True, True, False, True, True, False, False])


def faults_summary(verdicts: Sequence[FaultVerdict], max_on_time_s: float, heartbeat_timeout_s: float,
                   recorder_received: int | None, recorded: int) -> list[str]:
    """The bullet lines under the faults table: injected, survived, lost, the laser's longest on-time."""
    longest = max((v.longest_on_s for v in verdicts if v.longest_on_s is not None), default=None)
    survived = sum(v.survived for v in verdicts)
    lost = sum(v.frames_lost_inside for v in verdicts)
    unrecorded = sum(v.targets_unrecorded for v in verdicts)
    received = 'did not say how many it received' if recorder_received is None else \
        f'received {recorder_received}, its bag holds {recorded}: {recorder_received - recorded} lost'
    return [
        f'- Faults injected: {len(verdicts)} ({", ".join(v.label for v in verdicts)}); not killed: '
        + '; '.join(f'{node} ({why})' for node, why in NOT_KILLED.items()),
        f'- Survived: {survived} of {len(verdicts)} (the node back, no other node restarted, the laser silent '
        'until asked and firing once asked)',
        f'- Lost: {lost} admitted frames inside killed stages (the frame a stage held when killed, and those '
        f'the gate admitted while it came back); {unrecorded} target arrays came out but are not in the bag (a '
        f'restarted node published them before the recorder had matched it); the recorder {received}',
        f'- Laser: longest on-time after any fault {seconds(longest, 3)} s (the unit caps a shot at '
        f'{max_on_time_s:g} s; its watchdog switches it off {heartbeat_timeout_s:g} s after the last frame from the '
        'driver)',
    ]
