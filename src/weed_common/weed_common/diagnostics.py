"""Per-node health on /diagnostics: rates, latency since capture, stage compute times, drops and errors.

Each node owns one `NodeDiagnostics`; its hot path only bumps counters (cheap, no
allocation beyond a dict lookup) and a timer publishes one DiagnosticStatus a
period. A period with errors reports WARN with the newest error's text, so a user
watching /diagnostics sees why a node is unhappy without reading its log.
"""
from __future__ import annotations

from collections import Counter, deque
import math
import statistics
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from weed_common.qos import publisher_qos

# Per-frame compute times kept per stage: enough for a stable median, a few seconds at camera rate.
DURATION_WINDOW = 200
COUNTER_SUFFIX = ' total'   # a counter's key in the status: its name, then this


class NodeDiagnostics:
    """Counters of one node, published as a DiagnosticStatus named after the node."""

    def __init__(self, node: Node, period_s: float = 1.0, hardware_id: str = '') -> None:
        self._node = node
        self._name = node.get_fully_qualified_name()
        self._hardware_id = hardware_id
        self._lock = threading.Lock()
        self._last_logged: dict[str, float] = {}
        self._totals: Counter[str] = Counter()
        self._period_counts: Counter[str] = Counter()
        self._period_errors = 0
        self._last_error = ''
        self._latencies_ns: list[int] = []
        self._values: dict[str, str] = {}
        self._durations: dict[str, deque[float]] = {}
        self._period_start = time.monotonic()
        self._publisher = node.create_publisher(DiagnosticArray, '/diagnostics', publisher_qos())
        # On the steady clock, as the rates are: on a replay's clock (use_sim_time) a slowed or paused
        # bag would slow or stop the node's health reports with it.
        self._timer = node.create_timer(period_s, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def count(self, key: str, n: int = 1) -> None:
        """Count an event (a message in, out, dropped...); rates are derived per period."""
        with self._lock:
            self._totals[key] += n
            self._period_counts[key] += n

    def error(self, key: str, text: str) -> None:
        """Count an error under `key`, log it (at most once a second per key), surface it in the next status."""
        now = time.monotonic()
        with self._lock:
            # rclpy's own throttle is per call site, which would hide a second kind of error.
            if now - self._last_logged.get(key, -math.inf) >= 1.0:
                self._last_logged[key] = now
                self._node.get_logger().error(text)
            self._totals[key] += 1
            self._period_counts[key] += 1
            self._period_errors += 1
            self._last_error = text

    def latency(self, capture_stamp_ns: int) -> None:
        """Record the age of a frame (now minus its capture stamp) as it is published."""
        age_ns = self._node.get_clock().now().nanoseconds - capture_stamp_ns
        with self._lock:
            self._latencies_ns.append(age_ns)

    def set_value(self, key: str, value: object) -> None:
        """A state value shown as is (a mode, a device name, a queue depth)."""
        with self._lock:
            self._values[key] = str(value)

    def duration(self, key: str, milliseconds: float) -> None:
        """A stage's compute time for one frame.

        Published as `{key} (ms)` (the newest) and `{key} median (ms)` over the last DURATION_WINDOW
        frames, which spans periods (unlike the latency), so a benchmark reads a steady figure from the
        last status.
        """
        with self._lock:
            self._durations.setdefault(key, deque(maxlen=DURATION_WINDOW)).append(milliseconds)

    def status(self) -> DiagnosticStatus:
        """This period's status; it ends the period (rates, errors and latencies start again)."""
        now = time.monotonic()
        with self._lock:
            elapsed = max(now - self._period_start, 1e-9)
            status = DiagnosticStatus(name=self._name, hardware_id=self._hardware_id)
            if self._period_errors:
                status.level = DiagnosticStatus.WARN
                status.message = f'{self._period_errors} error(s); last: {self._last_error}'
            else:
                status.level = DiagnosticStatus.OK
                status.message = 'ok'
            values = [KeyValue(key=f'{k}{COUNTER_SUFFIX}', value=str(v)) for k, v in sorted(self._totals.items())]
            values += [
                KeyValue(key=f'{k} rate (1/s)', value=f'{self._period_counts[k] / elapsed:.2f}')
                for k in sorted(self._totals)
            ]
            if self._latencies_ns:
                ordered = sorted(self._latencies_ns)
                values.append(KeyValue(key='latency median (ms)', value=f'{ordered[len(ordered) // 2] / 1e6:.1f}'))
                values.append(KeyValue(key='latency max (ms)', value=f'{ordered[-1] / 1e6:.1f}'))
            for key, window in sorted(self._durations.items()):
                values.append(KeyValue(key=f'{key} (ms)', value=f'{window[-1]:.2f}'))
                values.append(KeyValue(key=f'{key} median (ms)', value=f'{statistics.median(window):.2f}'))
            values += [KeyValue(key=k, value=v) for k, v in sorted(self._values.items())]
            status.values = values
            self._period_counts.clear()
            self._period_errors = 0
            self._latencies_ns.clear()
            self._period_start = now
        return status

    def publish(self) -> None:
        array = DiagnosticArray(status=[self.status()])
        array.header.stamp = self._node.get_clock().now().to_msg()
        self._publisher.publish(array)
