"""QoS profiles in the manner of image_pipeline.

Publishers are reliable with QoS overrides allowed (users may switch a topic to best
effort from a parameter file); image subscribers use sensor-data QoS so a slow stage
drops stale frames instead of queueing them.
"""
from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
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
    """Let users override history, depth and reliability per topic from parameters."""
    return QoSOverridingOptions.with_default_policies()
