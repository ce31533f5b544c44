"""Target tracking: a stable id per weed across frames, and its velocity for predicting to the firing time.

Each track runs an alpha-beta filter (a steady-state constant-velocity Kalman filter) on its
aim point in the laser frame. A frame's targets are associated to the tracks' predictions at
the frame's stamp greedily by 3D distance, closest pair first, within `gate_m` (plus, for a track
seen once, which has no velocity yet, the distance `max_speed_m_s` covers since) and, if
`match_class`, only within one class. Unmatched targets start tracks; a track unseen for longer than
`max_unseen_s` ends. Ids count up from 1 and are never reused while the tracker lives.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class TrackerOptions:
    gate_m: float = 0.02          # largest distance from a track's prediction to its new measurement
    # A track not matched for this long ends. Longer than the time between the frames that get through
    # the pipeline on the robot's CPU (the gate admits one at a time; RAFT-Stereo on a CPU takes seconds
    # a frame), or every track ends between two frames and the laser takes each weed for a new one.
    max_unseen_s: float = 10.0
    alpha: float = 0.7            # position gain of the filter (1 = take the measurement)
    beta: float = 0.3             # velocity gain
    # The fastest a plant moves under the camera (the bed's speed): a track seen once has no velocity
    # to predict with, so its gate grows by what this speed covers until the next frame.
    max_speed_m_s: float = 0.15
    # Associate only targets of the track's class. Off by default: the laser shoots a weed whatever its
    # class, and a class that flips between frames would make a new track (shot again, no velocity).
    match_class: bool = False

    def __post_init__(self) -> None:
        if not (self.gate_m > 0 and self.max_unseen_s > 0 and self.max_speed_m_s >= 0 and 0 < self.alpha <= 1
                and 0 <= self.beta <= 1):
            raise ValueError(f'invalid tracker options: {self}')


@dataclass
class Track:
    track_id: int
    class_id: int
    position: np.ndarray                 # filtered aim point, laser frame, m
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))   # m/s
    stamp_ns: int = 0                    # time of position
    hits: int = 1

    def predict(self, stamp_ns: int) -> np.ndarray:
        """The aim point extrapolated to `stamp_ns` at the estimated velocity (e.g. the firing time)."""
        return self.position + self.velocity * ((stamp_ns - self.stamp_ns) / 1e9)


@dataclass(frozen=True)
class Measurement:
    class_id: int
    position: np.ndarray                 # laser frame, m


class Tracker:
    def __init__(self, options: TrackerOptions = TrackerOptions()) -> None:
        self.options = options
        self.tracks: list[Track] = []
        self._next_id = 1

    def update(self, stamp_ns: int, measurements: list[Measurement]) -> list[Track]:
        """Associate one frame's measurements; returns the track of each measurement, in order."""
        self.tracks = [t for t in self.tracks if (stamp_ns - t.stamp_ns) / 1e9 <= self.options.max_unseen_s]
        pairs = []
        for m_index, measurement in enumerate(measurements):
            for t_index, track in enumerate(self.tracks):
                if self.options.match_class and track.class_id != measurement.class_id:
                    continue
                distance = float(np.linalg.norm(measurement.position - track.predict(stamp_ns)))
                if distance <= self._gate(track, stamp_ns):
                    pairs.append((distance, m_index, t_index))
        assigned: dict[int, Track] = {}
        used_tracks: set[int] = set()
        for _, m_index, t_index in sorted(pairs):
            if m_index in assigned or t_index in used_tracks:
                continue
            used_tracks.add(t_index)
            assigned[m_index] = self._correct(self.tracks[t_index], stamp_ns, measurements[m_index])
        for m_index, measurement in enumerate(measurements):
            if m_index not in assigned:
                track = Track(self._next_id, measurement.class_id, np.asarray(measurement.position, float).copy(),
                              stamp_ns=stamp_ns)
                self._next_id += 1
                self.tracks.append(track)
                assigned[m_index] = track
        return [assigned[i] for i in range(len(measurements))]

    def _gate(self, track: Track, stamp_ns: int) -> float:
        if track.hits > 1:
            return self.options.gate_m
        return self.options.gate_m + self.options.max_speed_m_s * max(0.0, (stamp_ns - track.stamp_ns) / 1e9)

    def _correct(self, track: Track, stamp_ns: int, measurement: Measurement) -> Track:
        dt = (stamp_ns - track.stamp_ns) / 1e9
        predicted = track.predict(stamp_ns)
        residual = np.asarray(measurement.position, float) - predicted
        if track.hits == 1 and dt > 0:
            # Two-point start: the state is the second measurement and the displacement. Filtering this
            # one (the position lagging by 1 - alpha of a step) would overshoot the velocity of a
            # steadily moving plant for the next few frames, when the laser is about to shoot it.
            track.position = np.asarray(measurement.position, float).copy()
            track.velocity = residual / dt
        else:
            track.position = predicted + self.options.alpha * residual
            if dt > 0:
                track.velocity = track.velocity + self.options.beta * residual / dt
        track.stamp_ns = stamp_ns
        track.hits += 1
        return track
