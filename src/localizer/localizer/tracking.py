"""Target tracking: a stable id per weed across frames, and its velocity for predicting to the firing time.

Each track runs an alpha-beta filter (a steady-state constant-velocity Kalman filter) on its
aim point in the laser frame. A frame's targets are associated to the tracks' predictions at
the frame's stamp greedily by 3D distance, closest pair first, within `gate_m` (plus, for a track
seen once, which has no velocity yet, the distance `max_speed_m_s` covers since) and, if
`match_class`, only within one class. Unmatched targets start tracks; a track unseen for longer than
`max_unseen_s` ends. Ids count up from 1 and are never reused while the tracker lives.
"""
from __future__ import annotations

from collections import deque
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
    # Every plant rides on one bed, so each target carries the bed's velocity (BedMotion) rather than its
    # own track's: one track's velocity comes from a few millimetre-noisy positions, and the laser
    # predicts with it over a second or more.
    shared_velocity: bool = True
    # The bed's velocity is the median of this many newest fitted velocities of weed tracks (BedMotion).
    bed_samples: int = 30

    def __post_init__(self) -> None:
        if not (self.gate_m > 0 and self.max_unseen_s > 0 and self.max_speed_m_s >= 0 and 0 < self.alpha <= 1
                and 0 <= self.beta <= 1 and isinstance(self.bed_samples, int) and self.bed_samples >= 1):
            raise ValueError(f'invalid tracker options: {self}')


HISTORY_LENGTH = 10   # measurements a track keeps for its fitted velocity


@dataclass
class Track:
    track_id: int
    class_id: int
    position: np.ndarray                 # filtered aim point, laser frame, m
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))   # m/s
    stamp_ns: int = 0                    # time of position
    hits: int = 1
    # The last HISTORY_LENGTH measurements (stamp ns, aim point), oldest first.
    history: deque[tuple[int, np.ndarray]] = field(default_factory=lambda: deque(maxlen=HISTORY_LENGTH))

    def predict(self, stamp_ns: int) -> np.ndarray:
        """The aim point extrapolated to `stamp_ns` at the estimated velocity (e.g. the firing time)."""
        return self.position + self.velocity * ((stamp_ns - self.stamp_ns) / 1e9)

    def fitted_velocity(self) -> np.ndarray:
        """The slope of a straight line fitted to the measurements of its history (least squares; m/s).

        Over the track's whole history rather than its last steps, as the filter's velocity is; the
        filter's velocity for a track measured fewer than three times.
        """
        if len(self.history) < 3:
            return self.velocity.copy()
        seconds = np.array([stamp for stamp, _ in self.history], float) / 1e9
        seconds -= seconds.mean()
        points = np.array([point for _, point in self.history])
        spread = float(seconds @ seconds)
        return seconds @ (points - points.mean(axis=0)) / spread if spread > 0 else self.velocity.copy()


@dataclass(frozen=True)
class Measurement:
    class_id: int
    position: np.ndarray                 # laser frame, m


class BedMotion:
    """The bed's velocity (laser frame, m/s) from the tracks of the last frames.

    The median of the newest `samples` fitted velocities (Track.fitted_velocity) of weed tracks measured
    three times or more, each frame adding one per such track; weed tracks measured twice count only while
    there is none of those yet (a velocity from two positions is the noisiest). Crops give it only until
    the first weed is seen twice: in their rows a crop's track may continue on its neighbour, and their
    fitted velocities come out biased. Counted in samples, not time: where the bed holds few weeds for a
    while, the last estimate stands rather than the next lone track's.
    """

    def __init__(self, samples: int) -> None:
        self._fitted: deque[np.ndarray] = deque(maxlen=samples)
        self._young: deque[np.ndarray] = deque(maxlen=samples)
        self.velocity: np.ndarray | None = None   # the newest estimate

    def update(self, weeds: list[Track], crops: list[Track] = ()) -> np.ndarray | None:
        """This frame's tracks in; the bed's velocity now (None without any track seen more than once yet)."""
        for track in weeds:
            if track.hits > 1:
                (self._fitted if len(track.history) >= 3 else self._young).append(track.fitted_velocity())
        pooled = (self._fitted or self._young
                  or [track.fitted_velocity() for track in crops if track.hits > 1])
        self.velocity = np.median(pooled, axis=0) if pooled else None
        return self.velocity


class Tracker:
    def __init__(self, options: TrackerOptions = TrackerOptions()) -> None:
        self.options = options
        self.tracks: list[Track] = []
        self._next_id = 1

    def update(self, stamp_ns: int, measurements: list[Measurement],
               bed_velocity: np.ndarray | None = None) -> list[Track]:
        """Associate one frame's measurements; returns the track of each measurement, in order.

        `bed_velocity` (m/s), when known: every plant rides on the bed, so each track is predicted with it
        for the association, within `gate_m` even if seen only once, rather than with its own velocity.
        """
        self.tracks = [t for t in self.tracks if (stamp_ns - t.stamp_ns) / 1e9 <= self.options.max_unseen_s]
        pairs = []
        for m_index, measurement in enumerate(measurements):
            for t_index, track in enumerate(self.tracks):
                if self.options.match_class and track.class_id != measurement.class_id:
                    continue
                if bed_velocity is None:
                    predicted, gate = track.predict(stamp_ns), self._gate(track, stamp_ns)
                else:
                    predicted = track.position + bed_velocity * ((stamp_ns - track.stamp_ns) / 1e9)
                    gate = self.options.gate_m
                distance = float(np.linalg.norm(measurement.position - predicted))
                if distance <= gate:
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
                track.history.append((stamp_ns, track.position.copy()))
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
        track.history.append((stamp_ns, np.asarray(measurement.position, float).copy()))
        return track
