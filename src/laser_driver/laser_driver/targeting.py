"""Which target to shoot next, and where it will be when the laser fires (ROS-free).

Policies over the targets not yet shot:
- `highest_score`: the most confident detection first;
- `nearest`: the smallest angular move from where the unit points now;
- `shortest_path`: the first stop of the visiting order that minimises the total angular
  travel from the current pointing over all of them (exact up to EXACT_ORDER_LIMIT targets,
  nearest-neighbour beyond), so a frame full of weeds is cleared with the least slewing.
Angular distance is the larger of the pan and tilt differences: both axes move at once, so
the slower one sets the time.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
import itertools

import numpy as np

POLICIES = ('highest_score', 'nearest', 'shortest_path')
EXACT_ORDER_LIMIT = 7    # 7! = 5040 orders to compare; beyond that, nearest-neighbour order


@dataclass(frozen=True)
class Candidate:
    track_id: int
    score: float
    position: np.ndarray          # aim point in the laser frame at `stamp_ns`, m
    velocity: np.ndarray          # m/s in the laser frame
    stamp_ns: int                 # capture time of the measurement
    angles: tuple[float, float]   # (pan, tilt) that reach `position`, rad


def predict(position: np.ndarray, velocity: np.ndarray, stamp_ns: int, at_ns: int) -> np.ndarray:
    """The aim point moved at its velocity from its capture time to `at_ns`."""
    return np.asarray(position, float) + np.asarray(velocity, float) * ((at_ns - stamp_ns) / 1e9)


def shot_middle_ns(now_ns: int, pointing: tuple[float, float], angles: tuple[float, float], slew_rate_rad_s: float,
                   overhead_s: float, dwell_s: float) -> int:
    """When a shot aimed now at `angles` will be half done.

    That is after the slew from `pointing` at the device's rate, the driver's overhead until it sees
    the axes settled and fires, then half the dwell. A moving target is aimed where it will be then,
    so it is missed by the least over the shot.
    """
    slew_s = angular_distance(pointing, angles) / slew_rate_rad_s
    return now_ns + int((slew_s + overhead_s + dwell_s / 2) * 1e9)


def angular_distance(a: tuple[float, float], b: tuple[float, float]) -> float:
    return max(abs(a[0] - b[0]), abs(a[1] - b[1]))


def visiting_order(start: tuple[float, float], candidates: Sequence[Candidate]) -> list[Candidate]:
    """The order of all candidates with the least total angular travel from `start`."""
    if len(candidates) <= EXACT_ORDER_LIMIT:
        def travel(order: Sequence[Candidate]) -> float:
            stops = [start, *(c.angles for c in order)]
            return sum(angular_distance(a, b) for a, b in zip(stops, stops[1:]))
        return list(min(itertools.permutations(candidates), key=travel, default=()))
    order, here, left = [], start, list(candidates)
    while left:
        nearest = min(left, key=lambda c: angular_distance(here, c.angles))
        order.append(nearest)
        left.remove(nearest)
        here = nearest.angles
    return order


def choose(candidates: Sequence[Candidate], policy: str, pointing: tuple[float, float]) -> Candidate | None:
    """The next target under `policy` (one of POLICIES), or None when there is none."""
    if policy not in POLICIES:
        raise ValueError(f'unknown targeting policy {policy!r}; choose from {", ".join(POLICIES)}')
    if not candidates:
        return None
    selectors: dict[str, Callable[[], Candidate]] = {
        'highest_score': lambda: max(candidates, key=lambda c: (c.score, -c.track_id)),
        'nearest': lambda: min(candidates, key=lambda c: (angular_distance(pointing, c.angles), c.track_id)),
        'shortest_path': lambda: visiting_order(pointing, candidates)[0],
    }
    return selectors[policy]()
