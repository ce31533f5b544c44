"""QoS profiles in the manner of image_pipeline.

Publishers are reliable with QoS overrides allowed (users may switch a topic to best
effort from a parameter file); image subscribers use sensor-data QoS so a slow stage
drops stale frames instead of queueing them. Overrides may also set the durability: a
lossless replay (weed_bringup's config/lossless.yaml) makes the stages' outputs
transient-local, so that a subscriber matched after a frame was published still gets it.
"""
from __future__ import annotations

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_profile_sensor_data, QoSPolicyKind, QoSProfile,
                       ReliabilityPolicy)
from rclpy.qos_overriding_options import QoSOverridingOptions


def publisher_qos(depth: int = 10) -> QoSProfile:
    """Reliable, volatile, keep-last: the default for every weedbot publisher."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def sensor_qos(depth: int = 1) -> QoSProfile:
    """Best effort, keep the newest `depth` samples: for image-rate subscribers."""
    profile = QoSProfile(depth=depth)
    profile.history = qos_profile_sensor_data.history
    profile.reliability = qos_profile_sensor_data.reliability
    profile.durability = qos_profile_sensor_data.durability
    return profile


def overridable() -> QoSOverridingOptions:
    """Let users override history, depth, reliability and durability per topic from parameters."""
    return QoSOverridingOptions([QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH, QoSPolicyKind.RELIABILITY,
                                 QoSPolicyKind.DURABILITY])


def log_matches(node, topic: str, peer: str):
    """Event callbacks that log each peer connecting to or leaving a topic endpoint.

    A graph is ready when its endpoints have matched; these lines are how a user (or
    a test) sees that, rather than guessing with sleeps.
    """
    def on_matched(status) -> None:
        if status.current_count_change > 0:
            node.get_logger().info(f'{topic}: {peer} connected ({status.current_count} now)')
        elif status.current_count_change < 0:
            node.get_logger().info(f'{topic}: {peer} left ({status.current_count} now)')

    return on_matched


def subscription_events(node, topic: str) -> SubscriptionEventCallbacks:
    return SubscriptionEventCallbacks(matched=log_matches(node, topic, 'publisher'))


def publisher_events(node, topic: str) -> PublisherEventCallbacks:
    return PublisherEventCallbacks(matched=log_matches(node, topic, 'subscriber'))
