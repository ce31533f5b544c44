"""The bag recorder node: subscribes to topics as serialized bytes and writes a bag."""
from __future__ import annotations

from dataclasses import dataclass, field
import re
import sys
import time

from rclpy.node import Node

from weed_bag.errors import BagError
from weed_bag.qos import profile_to_dict, subscription_for
from weed_bag.types import message_class
from weed_bag.writer import BagWriter
from weed_common.cdr import CdrError, has_header, header_only
from weed_common.qos import subscription_events

# Graph plumbing every node has; recorded only when named explicitly.
HIDDEN_BY_DEFAULT = ('/rosout', '/parameter_events')
HEADER_TYPE = 'std_msgs/msg/Header'


@dataclass
class RecordOptions:
    output: str
    topics: list[str] = field(default_factory=list)
    regex: str = ''
    all_topics: bool = False
    exclude: str = ''
    # Topics recorded as their messages' std_msgs/Header alone: their times, not their images (a robot at work).
    headers_only: str = ''
    compression: str = 'zstd'
    max_bag_size: int = 0
    max_bag_duration_s: float = 0.0
    discovery_period_s: float = 0.1
    progress: bool = True

    def wants(self, topic: str) -> bool:
        if topic in self.topics:
            return True
        if self.exclude and re.search(self.exclude, topic):
            return False
        if self.regex and re.search(self.regex, topic):
            return True
        return self.all_topics and topic not in HIDDEN_BY_DEFAULT

    def header_alone(self, topic: str, msg_type: type) -> bool:
        return bool(self.headers_only and re.search(self.headers_only, topic)) and has_header(msg_type)


class BagRecorder(Node):
    """Records matching topics, including ones that appear after it started."""

    def __init__(self, options: RecordOptions) -> None:
        super().__init__('bag_recorder')
        if not (options.topics or options.regex or options.all_topics):
            raise BagError('nothing to record: name topics, or give --regex or --all')
        self._options = options
        self._writer = BagWriter(
            options.output,
            compression=options.compression,
            max_file_bytes=options.max_bag_size,
            max_file_duration_ns=int(options.max_bag_duration_s * 1e9),
        )
        self._recorded: dict[str, object] = {}
        self._received = 0
        self._bytes = 0
        self._started = time.monotonic()
        self._last_progress = 0.0
        self._interactive = options.progress and sys.stderr.isatty()
        self._discover()
        self.create_timer(options.discovery_period_s, self._discover)
        self.create_timer(1.0, self._report_progress)
        self.get_logger().info(f'recording to {options.output}')

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recorded or not self._options.wants(topic):
                continue
            if len(types) != 1:
                self.get_logger().warn(f'{topic} has several types {types}; not recorded', once=True)
                continue
            offered = [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]
            if not offered:
                continue  # only subscribers so far: wait for a publisher to match its QoS
            type_name = types[0]
            try:
                msg_type = message_class(type_name)
            except BagError as exc:
                self.get_logger().error(f'{topic}: {exc}; not recorded', once=True)
                continue
            header_alone = self._options.header_alone(topic, msg_type)
            self._writer.add_topic(topic, HEADER_TYPE if header_alone else type_name,
                                   [profile_to_dict(p) for p in offered])
            self._recorded[topic] = self.create_subscription(
                msg_type, topic, self._make_callback(topic, header_alone), subscription_for(offered), raw=True,
                event_callbacks=subscription_events(self, topic))
            self.get_logger().info(f'subscribed to {topic} [{type_name}]' +
                                   (f', recording its {HEADER_TYPE} alone' if header_alone else ''))

    def _make_callback(self, topic: str, header_alone: bool):
        writer = self._writer

        def on_message(data: bytes, info: dict) -> None:
            received = info.get('received_timestamp') or time.time_ns()
            if header_alone:
                try:
                    data = header_only(data)
                except CdrError as exc:
                    self.get_logger().error(f'{topic}: {exc}; message not recorded', throttle_duration_sec=5.0)
                    return
            writer.write(topic, data, received, info.get('source_timestamp') or received)
            self._received += 1
            self._bytes += len(data)

        return on_message

    def _report_progress(self) -> None:
        text = (f'recorded {self._received} messages, {self._bytes / 1e6:.1f} MB, '
                f'{len(self._recorded)} topics, {time.monotonic() - self._started:.0f} s')
        if self._interactive:
            print(f'\r{text}   ', end='', file=sys.stderr, flush=True)
        elif time.monotonic() - self._last_progress >= 5.0:
            self.get_logger().info(text)
            self._last_progress = time.monotonic()

    def destroy_node(self) -> None:
        self._writer.close()
        if self._interactive:
            print(file=sys.stderr)
        counts = ', '.join(f'{t.name} {t.message_count}' for t in self._writer.topics.values())
        print(f'[bag_recorder] closed {self._options.output}: {self._received} messages ({counts or "no topics"})',
              file=sys.stderr, flush=True)
        super().destroy_node()
