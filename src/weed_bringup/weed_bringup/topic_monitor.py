"""Topic monitor node: rates and age-since-capture of topics, printed and on /diagnostics.

What `ros2 topic hz` and `ros2 topic delay` would show, for the topics of a running
graph, without deserialising the messages: the capture stamp is read from the CDR
bytes of any message that starts with a std_msgs/Header.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import re
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from weed_bag.types import message_class
from weed_common.cdr import CdrError, has_header, header_stamp_ns
from weed_common.diagnostics import NodeDiagnostics
from weed_common.node_main import main_for
from weed_common.parameters import declare_parameters, Parameter
from weed_common.qos import sensor_qos


def _valid_regex(value: str) -> str | None:
    try:
        re.compile(value)
    except re.error as exc:
        return f'topic_regex {value!r} is not a regular expression: {exc}'
    return None


MAX_MEANINGFUL_AGE_MS = 60_000.0

PARAMETERS = [
    Parameter('topic_regex', '^/(stereo|weeds|detections|laser|ground_truth)',
              'Monitor the topics whose names match this regular expression.', check=_valid_regex),
    Parameter('report_period', 2.0, 'Seconds between printed reports.', minimum=0.1, maximum=3600.0),
]


@dataclass
class _TopicStats:
    stamped: bool
    count: int = 0
    period_count: int = 0
    ages_ms: list[float] = field(default_factory=list)


class TopicMonitor(Node):
    def __init__(self) -> None:
        super().__init__('topic_monitor')
        params = declare_parameters(self, PARAMETERS)
        self._pattern = re.compile(params['topic_regex'])
        self._stats: dict[str, _TopicStats] = {}
        self._diagnostics = NodeDiagnostics(self)
        self._period_start = time.monotonic()
        # Discovery and reports run on the steady clock: under a replay's /clock (use_sim_time) the ROS
        # clock stands still until the player plays, and the frame gate waits for this node's
        # subscriptions before it lets the player start.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.2, self._discover, clock=steady)
        self.create_timer(params['report_period'], self._report, clock=steady)

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._stats or not self._pattern.search(topic) or len(types) != 1:
                continue
            msg_type = message_class(types[0])
            self._stats[topic] = _TopicStats(stamped=has_header(msg_type))
            self.create_subscription(msg_type, topic, self._make_callback(topic), sensor_qos(depth=10), raw=True)

    def _make_callback(self, topic: str):
        stats = self._stats[topic]

        def on_message(data: bytes) -> None:
            stats.count += 1
            stats.period_count += 1
            self._diagnostics.count(topic)
            if stats.stamped:
                try:
                    stamp = header_stamp_ns(data)
                except CdrError as exc:
                    self._diagnostics.error('malformed', f'{topic}: {exc}')
                    return
                stats.ages_ms.append((self.get_clock().now().nanoseconds - stamp) / 1e6)

        return on_message

    def _report(self) -> None:
        elapsed = time.monotonic() - self._period_start
        self._period_start = time.monotonic()
        lines = []
        for topic, stats in sorted(self._stats.items()):
            age = ''
            if stats.ages_ms:
                median = sorted(stats.ages_ms)[len(stats.ages_ms) // 2]
                # Replayed bags keep their recording's stamps; an age of days says nothing.
                if abs(median) < MAX_MEANINGFUL_AGE_MS:
                    age = f', age since stamp median {median:.1f} ms'
            lines.append(f'  {topic}: {stats.count} msgs, {stats.period_count / elapsed:.1f} Hz{age}')
            stats.period_count = 0
            stats.ages_ms.clear()
        if lines:
            self.get_logger().info('topics:\n' + '\n'.join(lines))


main = main_for(TopicMonitor)
