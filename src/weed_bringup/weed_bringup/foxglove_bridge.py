"""Foxglove bridge node: the robot's topics on a Foxglove WebSocket server (foxglove-sdk).

Serves each topic of `topics` (TOPIC:TYPE entries) as a channel with schema encoding `ros2msg` (the
type's full message definition, as a bag's) and message encoding `cdr`: the bytes a raw subscription
receives are sent to the client as they are, never deserialised here. A topic whose type is not
installed (`/tf_static` without the workspace's tf2_msgs) is left out with a warning. Every channel
exists before the server starts: foxglove-sdk 0.30 can refuse a client's subscription to a channel
added while that client is connected ("Unknown channel ID"), so none is added later.
The bridge subscribes to a topic only while a client is subscribed to its channel (and once the topic
has a publisher), so an unwatched image costs nothing; images (sensor_msgs/Image) go out at most `max_image_rate_hz`
per topic: of those that come sooner the newest goes out when its turn comes, the others are dropped.
Each subscription takes the publishers' reliability and durability, as a recorder does: `/tf_static`'s
latched transforms reach a client that subscribes late.

The server binds to `host` (default 127.0.0.1: this machine only; a viewer on another machine needs
`host:=0.0.0.0`, which lets anyone on that network watch) and `port` (0: any free one, logged).
"""
from __future__ import annotations

import time

from foxglove import Channel, Context, Schema, start_server
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from weed_bag.errors import BagError
from weed_bag.qos import subscription_for
from weed_bag.types import message_class, message_definition, split_type_name
from weed_common.diagnostics import NodeDiagnostics
from weed_common.node_main import main_for, StartupError
from weed_common.parameters import declare_parameters, Parameter

IMAGE_TYPE = 'sensor_msgs/msg/Image'
IMAGE_DEPTH = 1    # a throttled image subscriber wants only the newest frame
MESSAGE_DEPTH = 10
SUBSCRIPTION_CHECK_PERIOD_S = 0.1   # how soon a client's subscription starts the ROS one; held images go out
SERVED_TOPICS = [
    'view/annotated:sensor_msgs/msg/Image', 'weeds/targets:weed_msgs/msg/WeedTargetArray',
    'weeds/markers:visualization_msgs/msg/MarkerArray', 'weeds/poses:geometry_msgs/msg/PoseArray',
    'laser/state:weed_msgs/msg/LaserState', '/diagnostics:diagnostic_msgs/msg/DiagnosticArray',
    '/tf_static:tf2_msgs/msg/TFMessage',
]


def topic_and_type(entry: str) -> tuple[str, str]:
    """'weeds/targets:weed_msgs/msg/WeedTargetArray' -> ('weeds/targets', 'weed_msgs/msg/WeedTargetArray')."""
    topic, _, type_name = entry.partition(':')
    if not topic or not type_name:
        raise ValueError(f"topics entry '{entry}' is not TOPIC:TYPE (e.g. laser/state:weed_msgs/msg/LaserState)")
    try:
        split_type_name(type_name)
    except BagError as exc:
        raise ValueError(f"topics entry '{entry}': {exc}") from None
    return topic, type_name


def _valid_topics(entries: list[str]) -> str | None:
    if not entries:
        return 'topics must name at least one TOPIC:TYPE'
    for entry in entries:
        try:
            topic_and_type(entry)
        except ValueError as exc:
            return str(exc)
    return None


PARAMETERS = [
    Parameter('host', '127.0.0.1', 'Address the WebSocket server binds to. 127.0.0.1: this machine only; 0.0.0.0: '
              'every network interface (anyone on that network can watch the robot).', read_only=True),
    Parameter('port', 8765, 'WebSocket port (Foxglove opens ws://HOST:PORT); 0 = any free port, logged.',
              minimum=0, maximum=65535, read_only=True),
    Parameter('topics', SERVED_TOPICS, 'Topics served, as TOPIC:TYPE (relative names resolve in the node '
              'namespace); one whose type is not installed is left out.', check=_valid_topics, read_only=True),
    Parameter('max_image_rate_hz', 5.0, 'Most images (sensor_msgs/Image) sent per second on each image topic; of '
              'those that come sooner the newest is sent when its turn comes, the others are dropped (a 640x400 rgb8 '
              'image is 0.77 MB).', minimum=0.1, maximum=100.0, read_only=True),
]


class Throttle:
    """At most one message per `period_ns`; of those that come sooner, the newest goes out once the period is over.

    So a burst of images shows its last one, not its first, and a viewer is never left on a stale frame.
    """

    def __init__(self, period_ns: int) -> None:
        self._period_ns = period_ns
        self._sent_ns: int | None = None
        self._held: bytes | None = None
        self.dropped = 0   # messages replaced by a newer one before they could go out

    def offer(self, data: bytes, now_ns: int) -> bytes | None:
        """`data` if it may go out now; otherwise None, and it is held (replacing any held before it)."""
        if self._sent_ns is None or now_ns - self._sent_ns >= self._period_ns:
            self._sent_ns, self._held = now_ns, None
            return data
        self.dropped += self._held is not None
        self._held = data
        return None

    def due(self, now_ns: int) -> bytes | None:
        """The held message once its period is over (then it counts as sent), else None."""
        if self._held is None or now_ns - self._sent_ns < self._period_ns:
            return None
        data, self._held, self._sent_ns = self._held, None, now_ns
        return data


class ServedTopic:
    """One topic: its Foxglove channel and, while a client watches it, its raw ROS subscription."""

    def __init__(self, topic: str, type_name: str, context: Context, image_period_ns: int) -> None:
        self.topic = topic
        self.type_name = type_name
        self.message_type = message_class(type_name)
        schema = Schema(name=type_name, encoding='ros2msg', data=message_definition(type_name).encode())
        self.channel = Channel(topic, schema=schema, message_encoding='cdr', context=context)
        self.is_image = type_name == IMAGE_TYPE
        self.throttle = Throttle(image_period_ns) if self.is_image else None
        self.subscription = None


class FoxgloveBridge(Node):
    def __init__(self) -> None:
        super().__init__('foxglove_bridge')
        self.params = declare_parameters(self, PARAMETERS)
        self.diagnostics = NodeDiagnostics(self)
        self.foxglove_context = Context()
        image_period_ns = round(1e9 / self.params['max_image_rate_hz'])
        self.served: list[ServedTopic] = []
        for entry in self.params['topics']:
            topic, type_name = topic_and_type(entry)
            try:
                self.served.append(ServedTopic(self.resolve_topic_name(topic), type_name, self.foxglove_context,
                                               image_period_ns))
            except BagError as exc:
                self.get_logger().warn(f'{topic}: {exc}; not served')
        try:
            self.server = start_server(name='weedbot', host=self.params['host'], port=self.params['port'],
                                       context=self.foxglove_context)
        except Exception as exc:   # the SDK raises its own error types for a port in use or a bad address
            raise StartupError(f"cannot serve on {self.params['host']}:{self.params['port']}: {exc}") from None
        address = f"ws://{self.params['host']}:{self.server.port}"
        served = ', '.join(f'{s.topic} [{s.type_name}]' for s in self.served)
        self.get_logger().info(f'Foxglove WebSocket server on {address} (topics: {served})')
        self.diagnostics.set_value('address', address)
        self.diagnostics.set_value('topics served', len(self.served))
        self.create_timer(SUBSCRIPTION_CHECK_PERIOD_S, self._follow_clients,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _follow_clients(self) -> None:
        """Subscribe to a topic while some client subscribes to its channel, and only then; send held images."""
        for served in self.served:
            if served.throttle is not None and (held := served.throttle.due(time.monotonic_ns())) is not None:
                self._send(served, held)
            watched = served.channel.has_sinks()
            if watched and served.subscription is None:
                offered = [info.qos_profile for info in self.get_publishers_info_by_topic(served.topic)]
                if not offered:
                    continue   # no publisher yet: subscribe once there is one, with its QoS
                qos = subscription_for(offered)
                qos.depth = IMAGE_DEPTH if served.is_image else MESSAGE_DEPTH
                served.subscription = self.create_subscription(
                    served.message_type, served.topic, lambda data, served=served: self._forward(served, data),
                    qos, raw=True)
                self.get_logger().info(f'a client watches {served.topic}: subscribed')
            elif not watched and served.subscription is not None:
                self.destroy_subscription(served.subscription)
                served.subscription = None
                self.get_logger().info(f'no client watches {served.topic}: unsubscribed')
        self.diagnostics.set_value('topics watched', sum(s.subscription is not None for s in self.served))

    def _forward(self, served: ServedTopic, data: bytes) -> None:
        if served.throttle is not None:
            data = served.throttle.offer(data, time.monotonic_ns())
            self.diagnostics.set_value(f'{served.topic} images dropped (rate)', served.throttle.dropped)
        if data is not None:
            self._send(served, data)

    def _send(self, served: ServedTopic, data: bytes) -> None:
        served.channel.log(data, log_time=time.time_ns())
        self.diagnostics.count('messages sent')

    def destroy_node(self) -> None:
        self.server.stop()
        super().destroy_node()


main = main_for(FoxgloveBridge)
