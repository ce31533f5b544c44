"""QoS between bags and live topics: what a recorder offers, adapts to, and replays."""
from __future__ import annotations

from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

RECORD_DEPTH = 1000  # deep enough that a burst never overruns the recorder's reader queue


def profile_to_dict(profile: QoSProfile) -> dict[str, Any]:
    """An rclpy QoS profile as one entry of offered_qos_profiles."""
    def duration(d: Any) -> dict[str, int]:
        ns = d.nanoseconds
        return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}

    return {
        'history': int(profile.history),
        'depth': int(profile.depth),
        'reliability': int(profile.reliability),
        'durability': int(profile.durability),
        'deadline': duration(profile.deadline),
        'lifespan': duration(profile.lifespan),
        'liveliness': int(profile.liveliness),
        'liveliness_lease_duration': duration(profile.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
    }


def subscription_for(offered: list[QoSProfile]) -> QoSProfile:
    """A subscription that matches every offering publisher, as rosbag2's recorder adapts.

    Reliable only when all publishers are reliable (a reliable reader does not match a
    best-effort writer); transient-local only when all publishers are.
    """
    reliable = bool(offered) and all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    latched = bool(offered) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=RECORD_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def publisher_for(recorded: list[dict[str, Any]], depth: int = 100) -> QoSProfile:
    """What a player offers for a topic: the recorded publishers' reliability and durability."""
    reliable = not recorded or all(p['reliability'] != int(ReliabilityPolicy.BEST_EFFORT) for p in recorded)
    latched = bool(recorded) and all(p['durability'] == int(DurabilityPolicy.TRANSIENT_LOCAL) for p in recorded)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )
