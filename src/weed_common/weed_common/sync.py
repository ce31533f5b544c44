"""Pairing messages of several topics by their header stamps.

What message_filters' ExactTime / ApproximateTime policies do (message_filters is not on PyPI).
ROS-free: messages are opaque, stamps are integer nanoseconds. A set is complete when
every input has a message within `tolerance_ns` of the first input's stamp (0 = exact
time, for hardware-synchronised cameras). Older unmatched messages are dropped and
counted, never queued without bound: a stage that falls behind loses stale frames.

An older set is dropped only when a newer one completes, and then its partners cannot come
any more: each input's messages arrive in stamp order (one publisher per topic, which
publishes frames in capture order, and a reliable subscription delivers them in that order),
so every input has passed the older stamp. Where nothing is lost on the way (a lossless
replay), nothing is dropped here either, however the inputs interleave or one of them lags,
as long as `queue_size` holds what one input runs ahead of the others.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any


def stamp_ns(header) -> int:
    """A std_msgs/Header's stamp as integer nanoseconds (the unit every stamp here is kept in)."""
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


@dataclass
class SyncCounters:
    """How many messages left the synchroniser without being part of a set, and why."""

    unpaired: int = 0       # an older message whose partner never came
    overflow: int = 0       # pushed out of a full queue before a partner came
    out_of_order: int = 0   # stamp not newer than the last completed set's

    @property
    def dropped(self) -> int:
        return self.unpaired + self.overflow + self.out_of_order


@dataclass
class StampSynchronizer:
    """Complete sets of `inputs` messages with matching stamps, oldest first."""

    inputs: int
    tolerance_ns: int = 0
    queue_size: int = 4
    counters: SyncCounters = field(default_factory=SyncCounters)

    def __post_init__(self) -> None:
        if self.inputs < 2:
            raise ValueError(f'inputs must be at least 2, got {self.inputs}')
        if self.tolerance_ns < 0 or self.queue_size < 1:
            raise ValueError('tolerance_ns must be >= 0 and queue_size >= 1')
        self._queues: list[deque[tuple[int, Any]]] = [deque() for _ in range(self.inputs)]
        self._last_set_ns: int | None = None
        self._drops_taken = 0

    def add(self, index: int, stamp_ns: int, message: Any) -> tuple[int, list[Any]] | None:
        """Offer input `index`'s message; returns (stamp of input 0, messages in input order) when a set completes."""
        if self._last_set_ns is not None and stamp_ns <= self._last_set_ns - self.tolerance_ns:
            self.counters.out_of_order += 1
            return None
        queue = self._queues[index]
        queue.append((stamp_ns, message))
        if len(queue) > self.queue_size:
            queue.popleft()
            self.counters.overflow += 1
        return self._match()

    def take_drops(self) -> int:
        """Messages dropped since the last call: what a node adds to its /diagnostics count."""
        new = self.counters.dropped - self._drops_taken
        self._drops_taken = self.counters.dropped
        return new

    def _match(self) -> tuple[int, list[Any]] | None:
        for entry in list(self._queues[0]):
            stamp = entry[0]
            partners = [self._closest(queue, stamp) for queue in self._queues[1:]]
            if all(p is not None for p in partners):
                for queue, used in zip(self._queues, [entry, *partners]):
                    self._drop_through(queue, used)
                self._last_set_ns = stamp
                return stamp, [entry[1], *(message for _, message in partners)]
        return None

    def _closest(self, queue: deque, stamp: int) -> tuple[int, Any] | None:
        candidates = [entry for entry in queue if abs(entry[0] - stamp) <= self.tolerance_ns]
        return min(candidates, key=lambda entry: abs(entry[0] - stamp)) if candidates else None

    def _drop_through(self, queue: deque, used: tuple[int, Any]) -> None:
        """Remove the used entry and everything not newer than it; all but the used one count as unpaired."""
        while queue and queue[0][0] <= used[0]:
            if queue.popleft() is not used:
                self.counters.unpaired += 1
