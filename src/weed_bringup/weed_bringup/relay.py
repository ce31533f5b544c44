"""Relay node: republishes one topic's messages, as bytes, on another topic.

topic_tools' relay is not on PyPI. With no `type` parameter the message type is taken
from the graph once a publisher of the input appears, and the subscription matches
that publisher's reliability; with `type` set the relay connects at once, reliably,
so it is ready before any publisher exists.
"""
from __future__ import annotations

from rclpy.node import Node

from weed_bag.errors import BagError
from weed_bag.qos import subscription_for
from weed_bag.types import message_class
from weed_common.diagnostics import NodeDiagnostics
from weed_common.node_main import main_for
from weed_common.parameters import declare_parameters, Parameter
from weed_common.qos import overridable, publisher_events, publisher_qos, subscription_events


def _known_type(type_name: str) -> str | None:
    if not type_name:
        return None
    try:
        message_class(type_name)
    except BagError as exc:
        return f'type: {exc}'
    return None


PARAMETERS = [
    Parameter('input_topic', 'input', 'Topic to read (any message type).', read_only=True),
    Parameter('output_topic', 'output', 'Topic to republish on.', read_only=True),
    Parameter('type', '', "Message type (e.g. 'std_msgs/msg/String'); empty: learn it from the input's publisher.",
              read_only=True, check=_known_type),
    Parameter('discovery_period', 0.1, 'Seconds between looks for the input type.', minimum=0.01, maximum=10.0),
]


class Relay(Node):
    def __init__(self) -> None:
        super().__init__('relay')
        params = declare_parameters(self, PARAMETERS)
        self._input = self.resolve_topic_name(params['input_topic'])
        self._output = self.resolve_topic_name(params['output_topic'])
        self._diagnostics = NodeDiagnostics(self)
        self._publisher = None
        self._subscription = None
        self._discovery = None
        if params['type']:
            self._connect(params['type'], publisher_qos(depth=100))
        else:
            self._discovery = self.create_timer(params['discovery_period'], self._discover)

    def _discover(self) -> None:
        types = dict(self.get_topic_names_and_types()).get(self._input)
        offered = [info.qos_profile for info in self.get_publishers_info_by_topic(self._input)]
        if types and offered:
            self._discovery.cancel()
            self._connect(types[0], subscription_for(offered))

    def _connect(self, type_name: str, input_qos) -> None:
        msg_type = message_class(type_name)
        self._publisher = self.create_publisher(
            msg_type, self._output, publisher_qos(depth=100), qos_overriding_options=overridable(),
            event_callbacks=publisher_events(self, self._output))
        self._subscription = self.create_subscription(
            msg_type, self._input, self._relay, input_qos, raw=True,
            event_callbacks=subscription_events(self, self._input))
        self._diagnostics.set_value('type', type_name)
        self.get_logger().info(f'relaying {self._input} -> {self._output} [{type_name}]')

    def _relay(self, data: bytes) -> None:
        self._publisher.publish(data)
        self._diagnostics.count('messages')


main = main_for(Relay)
