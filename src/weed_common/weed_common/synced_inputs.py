"""A node's stamp-synchronised inputs: the subscriptions, the pairing by stamp and its counts on /diagnostics.

The rclpy side of `weed_common.sync`: a stage that needs several messages of one capture (images,
camera_infos, detections, disparities under one header stamp) declares them as `SyncedInput`s and gets
each complete set, oldest first, in one callback; the messages in and the messages dropped unpaired are
counted on the node's /diagnostics.

Subscriptions take QoS overrides from parameters (`subscribe_overridable`). One whose durability is
`best_available` (the lossless replay's, config/lossless.yaml of weed_bringup) is created only once
its topic has a publisher, so that it takes the publishers' durability: transient-local from the
pipeline's own stages, which then keep their last frames for a subscriber that matches after they
were published (discovery on a loaded machine can take seconds); volatile from a bag player or any
other publisher that keeps nothing, which a transient-local subscription would not match.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile

from weed_common.cdr import CdrError, header_stamp_ns
from weed_common.diagnostics import NodeDiagnostics
from weed_common.qos import overridable, subscription_events
from weed_common.sync import stamp_ns, StampSynchronizer

PUBLISHER_CHECK_PERIOD_S = 0.1


def durability(node: Node, topic: str, qos: QoSProfile) -> DurabilityPolicy:
    """The durability a subscription to `topic` gets: `qos`'s, or the node's parameter override of it.

    Declares the override parameter under the name and with the default rclpy gives it (which then finds
    it declared and reads it).
    """
    name = f'qos_overrides.{node.resolve_topic_name(topic)}.subscription.durability'
    if not node.has_parameter(name):
        node.declare_parameter(name, qos.durability.name.lower(), ParameterDescriptor(
            description=f'durability for subscription `{node.resolve_topic_name(topic)}`', read_only=True))
    return DurabilityPolicy[node.get_parameter(name).value.upper()]


def subscribe_overridable(node: Node, kind: type, topic: str, callback: Callable[[Any], None], qos: QoSProfile,
                          **options: Any) -> None:
    """Subscribe to `topic` with QoS overridable from parameters.

    With best_available durability, only once the topic has a publisher: checked on the steady clock,
    which runs under use_sim_time before /clock does.
    """
    resolved = node.resolve_topic_name(topic)
    follows_publishers = durability(node, topic, qos) == DurabilityPolicy.BEST_AVAILABLE

    def subscribed() -> bool:
        if follows_publishers and not node.count_publishers(resolved):
            return False
        node.create_subscription(kind, topic, callback, qos, qos_overriding_options=overridable(), **options)
        return True

    if subscribed():
        return

    def check() -> None:
        if subscribed():
            timer.cancel()

    timer = node.create_timer(PUBLISHER_CHECK_PERIOD_S, check, clock=Clock(clock_type=ClockType.STEADY_TIME))


@dataclass(frozen=True)
class SyncedInput:
    """One input of a stamp-synchronised set."""

    kind: type            # its message type
    topic: str
    qos: QoSProfile
    counted_as: str = ''  # the /diagnostics count of its messages in ('' = not counted)
    # Subscribed raw and read by this from the bytes (cdr.decode_image: pixels stay in the received buffer)
    # rather than converted by rclpy; its CdrError drops the message as 'bad input'. None: rclpy's message.
    decode: Callable[[bytes], Any] | None = None


class SyncedInputs:
    """Subscriptions to `inputs` whose messages are paired by header stamp (exact, or within `tolerance_ns`).

    Each complete set goes to `on_set(*messages)`, in the order of `inputs`; messages that left the
    synchroniser without a set are counted on /diagnostics as `dropped_as`. With `raw`, messages stay
    serialized (a node that forwards them unchanged): their stamps are read from the CDR bytes, and one
    whose header cannot be read is dropped and reported as 'bad input', as is one that an input's
    `decode` cannot read. Nothing is subscribed before `subscribe()`.
    """

    def __init__(self, node: Node, diagnostics: NodeDiagnostics, inputs: Sequence[SyncedInput],
                 on_set: Callable[..., None], *, tolerance_ns: int = 0, queue_size: int = 4,
                 dropped_as: str = 'unpaired inputs dropped', raw: bool = False, log_matches: bool = False) -> None:
        self.sync = StampSynchronizer(len(inputs), tolerance_ns, queue_size)
        self._node = node
        self._diagnostics = diagnostics
        self._inputs = list(inputs)
        self._on_set = on_set
        self._dropped_as = dropped_as
        self._raw = raw
        self._log_matches = log_matches

    def subscribe(self) -> None:
        """Subscribe every input (subscribe_overridable)."""
        for index, spec in enumerate(self._inputs):
            options: dict[str, Any] = {'raw': self._raw or spec.decode is not None}
            if self._log_matches:
                options['event_callbacks'] = subscription_events(self._node, self._node.resolve_topic_name(spec.topic))
            subscribe_overridable(self._node, spec.kind, spec.topic,
                                  lambda message, index=index: self._on_message(index, message), spec.qos, **options)

    def _on_message(self, index: int, message: Any) -> None:
        spec = self._inputs[index]
        if spec.counted_as:
            self._diagnostics.count(spec.counted_as)
        try:
            if spec.decode is not None:
                message = spec.decode(message)
            stamp = header_stamp_ns(message) if self._raw and spec.decode is None else stamp_ns(message.header)
        except CdrError as exc:
            self._diagnostics.error('bad input', f'dropped a message on {spec.topic}: {exc}')
            return
        complete = self.sync.add(index, stamp, message)
        drops = self.sync.take_drops()
        if drops:
            self._diagnostics.count(self._dropped_as, drops)
        if complete is not None:
            self._on_set(*complete[1])
