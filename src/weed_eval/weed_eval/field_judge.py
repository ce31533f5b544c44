"""The field trial's judge (ROS-free): where the real beam fell on the moving bed, and what it did there.

Inputs, all from the recording: the sim camera's ground truth (every plant's true base centre in the
left optical frame at a capture stamp, its true footprint radius, the first frame that had it), the
laser device simulator's own beam transitions (not the driver's commands), the trial's geometry (the
simulated camera, the true laser unit and its angle limits, the bed's speed), the trial's span and
the localizer's target frames (capture and receipt times).

Method:
- The bed moves along world +x at `speed_m_s`, so a plant's base at time t is
  p(t) = p_k + v_cam (t - t_k) in the camera frame, from its position p_k at a truth stamp t_k. A
  plant exists from its first truth frame on (a switching weed is placed then); nothing counts
  before that.
- A shot lasts from the beam coming on to it going off; an on with no off ends at the trial's end.
  The axes hold still while the beam is on (FIRE: one fixed ray for the whole shot) or move at the
  constant rates the device reported with the on (SWEEP: the ray at time t of the shot is the one at
  the on's angles plus the rates times t).
- The beam point for a plant is where the ray meets the horizontal plane through the plant's base.
  The bed only slides horizontally, so the plane stays fixed during the shot while the base slides
  along it. Leaves above the base are not modelled as blocking the beam.
- The beam point less the base is a straight-line motion for a fixed ray (the base moves, the point
  does not); a sweep's is taken exactly at every `SWEEP_PIECE_S` of the shot and as straight between.
- Dose on a weed: the on-time during which the beam point lies within `kill_radius_m` of the base,
  solved exactly on each straight piece (the distance of a point moving in a straight line is a
  quadratic in time). A weed is killed when its summed dose over all shots reaches `kill_dose_s`, at
  the moment it does.
- Reachable weed: during [max(first seen, trial start), trial end] its base lies inside the left image
  and within the unit's pan and tilt limits for at least `min_reachable_s` in total (a static bed's
  weed is reachable either throughout or never), and its base lies outside every crop's no-fire
  zone (the crop's footprint radius plus `crop_margin_m`: a weed under a crop's leaves may not be
  shot; those are counted apart, `weeds_near_crops`). The headline counts (weeds, killed) are of
  reachable weeds: an unreachable weed is beyond what the robot could have done.
- Crop hit: a shot during whose on-time the beam point on a crop's plane comes within the crop's
  footprint radius plus `crop_margin_m` (the driver's own no-fire margin) of its base.
- Per shot: the weed it served is the live weed (existing and not yet killed when the shot began)
  nearest the beam point at mid-shot, if one is within `serve_radius_m` (farther, the shot was aimed
  at something the bed does not hold); its miss is that distance. A shot is wasted when it gave no
  dose to a weed still alive at its start: 'soil' when it dosed no weed at all, 'dead weed' when only
  killed ones. Its latency runs from the capture stamp of the newest target frame received before
  the beam came on to the beam coming on.
- Table 12's view, per weed: the miss of the first shot that served it (a hit within `hit_radius_m`,
  the paper's criterion) and the response from its first truth frame to that shot's beam coming on.
- Why a reachable weed was not killed (`missed_because`), the first of these that holds: it was shot
  but not dosed enough; no target of any frame had its aim point within `serve_radius_m` of the
  weed's base with this weed the nearest ('never a target': the detector or the localizer); every
  frame's target of it lay within the driver's `crop_margin_m` of a crop that frame reported (the
  driver's own clearance rule, `crop_clearance_m`: the laser may not fire there); no one track id held
  it in `min_sightings` consecutive target frames (the driver shoots a track only then: the tracker
  lost it between frames); otherwise the driver had a target it could shoot and did not.
"""
from __future__ import annotations

from bisect import bisect_right
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
import math
import statistics

import numpy as np

from laser_driver.controller import crop_clearance_m, DEFAULTS, TargetFrame
from laser_driver.simulator import DeviceLimits
from weed_sim.camera import StereoCamera
from weed_sim.laser import LaserUnit

DEVICE_LIMITS = DeviceLimits()
HIT_RADIUS_M = 0.02       # the paper's Table 12: a hit is within 20 mm of the target
TRIAL_END = 'trial end'   # the reason of a shot still on when the trial ended
SOIL, DEAD_WEED = 'soil', 'dead weed'
# Why a reachable weed was not killed (see the module docstring), in the order they are tested.
SHOT_NOT_KILLED, NEVER_A_TARGET = 'shot, not killed', 'never a target'
IN_CROP_ZONE, NOT_SHOT = "a target inside a crop's no-fire zone", 'a target, not shot'
NOT_TRACKED = 'a target, never one track for long enough'
MISSED_BECAUSE = (SHOT_NOT_KILLED, NEVER_A_TARGET, IN_CROP_ZONE, NOT_TRACKED, NOT_SHOT)
# A moving base's reach (image, angle limits) is scanned at this period and each change located to
# the settings' step by bisection: the bed carries a plant across an edge of the view or of the
# limits a few times at most, never in and out again within this time.
REACH_SCAN_S = 0.05
# A sweep's beam point is found exactly at this period of the shot and taken as moving straight in
# between: the angles change by well under a milliradian in it, the bend of its path on the ground is
# micrometres.
SWEEP_PIECE_S = 0.01


@dataclass(frozen=True)
class JudgeSettings:
    """What counts as a kill, a crop hit, a reachable weed and a Table 12 hit."""

    # The meristem: the growing point at the base, a few millimetres across, is what a laser must hit
    # to kill a weed (a beam on the leaves spares it); hence the localizer's aim point at the base. The
    # beam's centre within 5 mm puts a growing point of a few mm inside the heated spot's edge.
    kill_radius_m: float = 0.005
    kill_dose_s: float = DEFAULTS.dwell_s / 2   # half the driver's dwell: a shot at the base kills
    crop_margin_m: float = DEFAULTS.crop_margin_m
    min_reachable_s: float = 1.0
    hit_radius_m: float = HIT_RADIUS_M
    # A shot serves the nearest live weed only within this distance: farther, the driver aimed at
    # something the bed does not hold (a false detection), and the shot served no weed.
    serve_radius_m: float = 0.05
    step_s: float = 0.001   # how finely the time a weed is reachable is resolved

    def __post_init__(self) -> None:
        for name in ('kill_radius_m', 'kill_dose_s', 'step_s'):
            if not getattr(self, name) > 0:
                raise ValueError(f'{name} must be positive, got {getattr(self, name)!r}')
        for name in ('crop_margin_m', 'min_reachable_s', 'hit_radius_m', 'serve_radius_m'):
            if not getattr(self, name) >= 0:
                raise ValueError(f'{name} must be 0 or more, got {getattr(self, name)!r}')


@dataclass(frozen=True)
class BedPlant:
    """One plant of the bed as the ground truth has it: its base centre (left optical frame, m) at `stamp_ns`."""

    instance: int
    label: str
    is_weed: bool
    radius_m: float              # true footprint radius on the ground around the base
    position_camera: np.ndarray
    stamp_ns: int
    first_seen_ns: int           # the first truth frame that had it: it exists from then on


@dataclass(frozen=True)
class Shot:
    """The beam on from `on_ns` to `off_ns` (the device's stamps), from angles (pan, tilt; rad) at rates (rad/s)."""

    on_ns: int
    off_ns: int
    pan: float
    tilt: float
    reason: str = ''   # why it went off, as the device said; TRIAL_END when it never did
    pan_rate: float = 0.0    # a SWEEP's; 0 for a FIRE
    tilt_rate: float = 0.0

    @property
    def sweeping(self) -> bool:
        return bool(self.pan_rate or self.tilt_rate)

    def angles_at(self, elapsed_s: float) -> tuple[float, float]:
        """The axes' angles `elapsed_s` after the beam came on."""
        return self.pan + self.pan_rate * elapsed_s, self.tilt + self.tilt_rate * elapsed_s


@dataclass(frozen=True)
class TrialGeometry:
    """The simulated camera, the true laser unit and its angle limits (rad), and the bed's speed along world +x."""

    camera: StereoCamera
    unit: LaserUnit = field(default_factory=LaserUnit)
    speed_m_s: float = 0.0
    pan_limits: tuple[float, float] = DEVICE_LIMITS.pan_limits
    tilt_limits: tuple[float, float] = DEVICE_LIMITS.tilt_limits

    def velocity_camera(self) -> np.ndarray:
        """The bed's velocity in the camera frame (m/s)."""
        return self.camera.rotation_world_from_camera().T @ np.array([self.speed_m_s, 0.0, 0.0])

    def up_camera(self) -> np.ndarray:
        """The ground's up vector in the camera frame."""
        return self.camera.rotation_world_from_camera().T @ np.array([0.0, 0.0, 1.0])

    def base_at(self, plant: BedPlant, stamp_ns: int) -> np.ndarray:
        """The plant's base centre (camera frame) at `stamp_ns`, carried by the bed."""
        return np.asarray(plant.position_camera, float) + self.velocity_camera() * ((stamp_ns - plant.stamp_ns) / 1e9)

    def beam_point(self, pan: float, tilt: float, plane_point: np.ndarray) -> np.ndarray | None:
        """Where the beam at these angles meets the horizontal plane through `plane_point`; None if it never does."""
        up = self.up_camera()
        origin = self.unit.position_camera
        direction = self.unit.beam_direction_camera(pan, tilt)
        along = float(direction @ up)
        distance = float((np.asarray(plane_point, float) - origin) @ up) / along if along else math.nan
        return origin + distance * direction if distance > 0 else None

    def bed_xy(self, point_camera: np.ndarray, stamp_ns: int, start_ns: int) -> np.ndarray:
        """World x, y (m) at `start_ns` of the bed point under `point_camera` at `stamp_ns` (the motion undone)."""
        camera = self.camera
        world = camera.rotation_world_from_camera() @ np.asarray(point_camera, float) + camera.position()
        return world[:2] - np.array([self.speed_m_s * (stamp_ns - start_ns) / 1e9, 0.0])

    def in_reach(self, point_camera: np.ndarray) -> bool:
        """Inside the left image and within the unit's angle limits."""
        if not point_camera[2] > 0:
            return False
        stereo = self.camera.stereo
        u, v = stereo.project(point_camera)
        if not (-0.5 <= u < stereo.width - 0.5 and -0.5 <= v < stereo.height - 0.5):
            return False
        pan, tilt = self.unit.angles_towards(point_camera)
        return (self.pan_limits[0] <= pan <= self.pan_limits[1]
                and self.tilt_limits[0] <= tilt <= self.tilt_limits[1])


@dataclass(frozen=True)
class PlantVerdict:
    """What the trial did to one plant."""

    plant: BedPlant
    reachable_s: float                # time it was within the camera's view and the unit's reach
    reachable: bool                   # long enough in reach, and not near a crop
    near_crop: bool = False           # weeds: its base is inside a crop's no-fire zone
    dose_s: float = 0.0               # weeds: summed time the beam point was on the meristem
    killed_at_ns: int | None = None
    first_shot: int | None = None     # weeds: index of the first shot that served it
    first_shot_miss_mm: float | None = None
    first_shot_hit: bool | None = None
    response_ms: float | None = None  # first seen to its first shot's beam on
    hit_by: tuple[int, ...] = ()      # crops: indices of the shots that hit it
    missed_because: str = ''          # reachable weeds not killed: one of MISSED_BECAUSE ('': not judged)

    @property
    def killed(self) -> bool:
        return self.killed_at_ns is not None


@dataclass(frozen=True)
class ShotVerdict:
    """What one shot did."""

    shot: Shot
    served: int | None           # instance of the weed it served
    miss_mm: float | None        # beam point to that weed's base at mid-shot
    doses_s: dict[int, float]    # weed instance: dose it gave (only weeds it dosed)
    wasted: str                  # '' (it dosed a weed alive at its start), SOIL or DEAD_WEED
    crops_hit: tuple[int, ...]   # instances
    crop_clearance_mm: float | None   # least beam-point distance to a crop's footprint during the shot
    latency_ms: float | None


@dataclass(frozen=True)
class Verdict:
    """The judge's records: per plant (by instance), per shot (by beam-on time), the trial's span and the settings."""

    plants: list[PlantVerdict]
    shots: list[ShotVerdict]
    span: tuple[int, int]
    settings: JudgeSettings

    @property
    def weeds(self) -> list[PlantVerdict]:
        return [p for p in self.plants if p.plant.is_weed]

    @property
    def crops(self) -> list[PlantVerdict]:
        return [p for p in self.plants if not p.plant.is_weed]

    def as_dict(self) -> dict:
        """The records as plain data, ready for JSON (arrays as lists)."""
        return _plain(asdict(self))

    def summary(self) -> dict:
        """The trial's figures: the headline keys first, then the others; None where a figure has no data."""
        reachable = [w for w in self.weeds if w.reachable]
        killed = sum(w.killed for w in reachable)
        served = [s.miss_mm for s in self.shots if s.miss_mm is not None]
        latencies = [s.latency_ms for s in self.shots if s.latency_ms is not None]
        first = [w for w in self.weeds if w.first_shot is not None]
        first_miss = [w.first_shot_miss_mm for w in first]
        duration_s = (self.span[1] - self.span[0]) / 1e9
        return {
            'weeds': len(reachable),
            'killed': killed,
            'crops': len(self.crops),
            'crop_hits': sum(bool(s.crops_hit) for s in self.shots),
            'shots': len(self.shots),
            'wasted_shots': sum(bool(s.wasted) for s in self.shots),
            'mean_miss_mm': _mean(served),
            'weeds_per_min': killed / (duration_s / 60) if duration_s > 0 else None,
            'latency_median_ms': _median(latencies),
            'weeds_seen': len(self.weeds),
            'weeds_near_crops': sum(w.near_crop for w in self.weeds),
            'killed_share': killed / len(reachable) if reachable else None,
            'crops_hit': sum(bool(c.hit_by) for c in self.crops),
            'first_shot_hits_share': _mean([float(w.first_shot_hit) for w in first]),
            'first_shot_mean_mm': _mean(first_miss),
            'first_shot_max_mm': max(first_miss) if first_miss else None,
            'response_median_ms': _median([w.response_ms for w in first]),
            'duration_s': duration_s,
            'missed_because': {cause: sum(w.missed_because == cause for w in reachable) for cause in MISSED_BECAUSE},
        }


@dataclass(frozen=True)
class SeenTargets:
    """One target frame as the driver got it (laser frame), with each target's aim point in the camera frame."""

    frame: TargetFrame
    targets_camera: tuple[np.ndarray, ...]   # one per frame.targets, the left optical frame (m)


def missed_because(verdict: Verdict, geometry: TrialGeometry, seen: Sequence[SeenTargets],
                   crop_margin_m: float = DEFAULTS.crop_margin_m, dwell_s: float = DEFAULTS.dwell_s,
                   min_sightings: int = DEFAULTS.min_sightings) -> dict[int, str]:
    """Per reachable weed that was not killed (by instance), why not: one of MISSED_BECAUSE (module docstring).

    `seen` in the order the driver got the frames.
    """
    weeds = [w.plant for w in verdict.weeds]
    causes = {}
    for fate in verdict.weeds:
        if not fate.reachable or fate.killed:
            continue
        if fate.first_shot is not None:
            causes[fate.plant.instance] = SHOT_NOT_KILLED
            continue
        cleared = []   # per frame that had a target of this weed: whether the driver's crop rule let it fire
        track_ids = []   # per frame: the track id of this weed's target, None without one
        for view in seen:
            stamp = view.frame.stamp_ns
            bases = {w.instance: geometry.base_at(w, stamp) for w in weeds if w.first_seen_ns <= stamp}
            track_id = None
            for target, aim in zip(view.frame.targets, view.targets_camera):
                nearest = min(bases, key=lambda i: float(np.linalg.norm(bases[i] - aim)), default=None)
                if (nearest == fate.plant.instance
                        and np.linalg.norm(bases[nearest] - aim) <= verdict.settings.serve_radius_m):
                    clearance, _ = crop_clearance_m(target.position, view.frame.crops, stamp, stamp,
                                                    stamp + round(dwell_s * 1e9))
                    cleared.append(clearance >= crop_margin_m)
                    track_id = target.track_id
            track_ids.append(track_id)
        if not cleared:
            causes[fate.plant.instance] = NEVER_A_TARGET
        elif not any(cleared):
            causes[fate.plant.instance] = IN_CROP_ZONE
        elif _longest_run(track_ids) < min_sightings:
            causes[fate.plant.instance] = NOT_TRACKED
        else:
            causes[fate.plant.instance] = NOT_SHOT
    return causes


def _longest_run(values: Sequence[int | None]) -> int:
    """The most consecutive equal values that are not None."""
    longest, run, previous = 0, 0, None
    for value in values:
        run = run + 1 if value is not None and value == previous else int(value is not None)
        longest, previous = max(longest, run), value
    return longest


def plants_from_truth(frames: Iterable[tuple[int, Iterable[tuple]]]) -> list[BedPlant]:
    """The bed's plants from the truth frames: (stamp_ns, [(instance, label, is_weed, radius_m, (x, y, z)), ...]).

    A plant seen in several frames keeps its first frame's position and stamp (the bed's motion gives
    the rest); frames may come in any order. Sorted by instance.
    """
    plants: dict[int, BedPlant] = {}
    for stamp_ns, records in sorted(frames, key=lambda frame: frame[0]):
        for instance, label, is_weed, radius_m, position in records:
            if instance not in plants:
                plants[instance] = BedPlant(int(instance), str(label), bool(is_weed), float(radius_m),
                                            np.array(position, dtype=float), int(stamp_ns), int(stamp_ns))
    return [plants[instance] for instance in sorted(plants)]


def shots_from_beam(events: Iterable[tuple[int, bool, float, float, str, float, float]], end_ns: int) -> list[Shot]:
    """Shots from the device's beam transitions (stamp_ns, on, pan, tilt, reason, pan_rate, tilt_rate), in any order.

    Each on pairs with the next off; an on while the beam is already on and an off while it is off
    change nothing; an on never followed by an off ends at `end_ns` (the trial's end).
    """
    shots, opened = [], None
    # At one stamp an off comes first: it ends the shot before, not the one beginning then.
    for stamp_ns, on, pan, tilt, reason, pan_rate, tilt_rate in sorted(events, key=lambda e: (e[0], bool(e[1]))):
        if on and opened is None:
            opened = (int(stamp_ns), float(pan), float(tilt), float(pan_rate), float(tilt_rate))
        elif not on and opened is not None:
            shots.append(Shot(opened[0], int(stamp_ns), opened[1], opened[2], reason, *opened[3:]))
            opened = None
    if opened is not None:
        shots.append(Shot(opened[0], max(int(end_ns), opened[0]), opened[1], opened[2], TRIAL_END, *opened[3:]))
    return shots


def judge(plants: Sequence[BedPlant], shots: Sequence[Shot], geometry: TrialGeometry, span: tuple[int, int],
          target_frames: Sequence[tuple[int, int]] = (), settings: JudgeSettings = JudgeSettings(),
          seen: Sequence[SeenTargets] | None = None) -> Verdict:
    """The verdict on a trial (the module's method).

    span: (start_ns, end_ns) of the trial; target_frames: (capture_ns, received_ns) of each of the
    localizer's target frames, for the shots' latency; seen: the target frames as the driver got
    them, for why a weed was missed (without, `missed_because` stays '').
    """
    shots = sorted(shots, key=lambda shot: shot.on_ns)
    weeds = [p for p in plants if p.is_weed]
    crops = [p for p in plants if not p.is_weed]
    dose = {w.instance: 0.0 for w in weeds}
    killed_at: dict[int, int] = {}
    first_shot: dict[int, tuple[int, float]] = {}
    crop_hits: dict[int, list[int]] = {c.instance: [] for c in crops}
    received = sorted(target_frames, key=lambda frame: frame[1])
    received_ns = [frame[1] for frame in received]
    shot_verdicts = []
    for index, shot in enumerate(shots):
        alive = {w.instance for w in weeds if killed_at.get(w.instance, shot.on_ns + 1) > shot.on_ns}
        live = [w for w in weeds if w.instance in alive and w.first_seen_ns <= shot.on_ns]
        doses = {}
        # Each plant's beam-point path over this shot, found once: the dose, the miss and the clearance read it.
        paths = {plant.instance: _relative_path(geometry, plant, shot) for plant in plants}
        for weed in weeds:
            inside = _times_within(paths[weed.instance], settings.kill_radius_m)
            if not inside:
                continue
            doses[weed.instance] = sum(end_s - begin_s for begin_s, end_s in inside)
            for begin_s, end_s in inside:
                needed_s = settings.kill_dose_s - dose[weed.instance]
                if weed.instance not in killed_at and end_s - begin_s >= needed_s:
                    killed_at[weed.instance] = shot.on_ns + round((begin_s + needed_s) * 1e9)
                dose[weed.instance] += end_s - begin_s
        served, miss_mm = None, None
        middle_s = (shot.off_ns - shot.on_ns) / 2e9
        misses = [(_distance_at(paths[w.instance], middle_s), w.instance) for w in live]
        if misses and min(misses)[0] <= settings.serve_radius_m:
            distance_m, served = min(misses)
            miss_mm = distance_m * 1000
            first_shot.setdefault(served, (index, miss_mm))
        wasted = '' if alive & doses.keys() else DEAD_WEED if doses else SOIL
        clearances = {c.instance: _closest_approach(paths[c.instance]) - c.radius_m for c in crops}
        hit = tuple(instance for instance, clearance in clearances.items() if clearance <= settings.crop_margin_m)
        for instance in hit:
            crop_hits[instance].append(index)
        finite = [c for c in clearances.values() if c < math.inf]
        newest = bisect_right(received_ns, shot.on_ns) - 1
        shot_verdicts.append(ShotVerdict(
            shot, served, miss_mm, doses, wasted, hit, min(finite) * 1000 if finite else None,
            (shot.on_ns - received[newest][0]) / 1e6 if newest >= 0 else None))

    verdicts = []
    for plant in sorted(plants, key=lambda p: p.instance):
        reachable_s = _reachable_s(geometry, plant, span, settings)
        near_crop = plant.is_weed and any(
            _base_distance(geometry, plant, crop) <= crop.radius_m + settings.crop_margin_m for crop in crops)
        reach = {'reachable_s': reachable_s, 'near_crop': near_crop,
                 'reachable': reachable_s >= settings.min_reachable_s and not near_crop}
        if not plant.is_weed:
            verdicts.append(PlantVerdict(plant, **reach, hit_by=tuple(crop_hits[plant.instance])))
            continue
        first = {}
        if plant.instance in first_shot:
            index, miss_mm = first_shot[plant.instance]
            first = {'first_shot': index, 'first_shot_miss_mm': miss_mm,
                     'first_shot_hit': miss_mm <= settings.hit_radius_m * 1000,
                     'response_ms': (shots[index].on_ns - plant.first_seen_ns) / 1e6}
        verdicts.append(PlantVerdict(plant, **reach, dose_s=dose[plant.instance],
                                     killed_at_ns=killed_at.get(plant.instance), **first))
    verdict = Verdict(verdicts, shot_verdicts, (int(span[0]), int(span[1])), settings)
    if seen is None:
        return verdict
    causes = missed_because(verdict, geometry, seen, settings.crop_margin_m)
    return replace(verdict, plants=[replace(p, missed_because=causes.get(p.plant.instance, '')) for p in verdicts])


def _base_distance(geometry: TrialGeometry, plant: BedPlant, other: BedPlant) -> float:
    """Horizontal distance (m) between two plants' bases: the bed carries both alike, so it never changes."""
    offset = geometry.base_at(plant, other.stamp_ns) - other.position_camera
    up = geometry.up_camera()
    return float(np.linalg.norm(offset - (offset @ up) * up))


def _existing(plant: BedPlant, shot: Shot) -> tuple[float, float] | None:
    """The part of the shot (s since the beam came on) during which the plant exists."""
    begin_s = max(0.0, (plant.first_seen_ns - shot.on_ns) / 1e9)
    end_s = (shot.off_ns - shot.on_ns) / 1e9
    return (begin_s, end_s) if begin_s <= end_s else None


Piece = tuple[float, float, np.ndarray, np.ndarray]   # begin_s, end_s, offset at begin_s, its velocity


def _relative_path(geometry: TrialGeometry, plant: BedPlant, shot: Shot) -> list[Piece]:
    """The beam point on the plant's plane less the plant's base, while the plant exists during the shot.

    Straight pieces (begin_s, end_s, the offset at begin_s, its velocity), times since the beam came on;
    empty if the plant does not exist then or the beam misses its plane.
    """
    existing = _existing(plant, shot)
    if existing is None:
        return []
    if not shot.sweeping:   # a fixed point, the base sliding past it: one straight piece
        times = np.array(existing[:1])
    else:
        times = np.linspace(*existing, max(2, math.ceil((existing[1] - existing[0]) / SWEEP_PIECE_S) + 1))
    offsets = []
    for t_s in times:
        base = geometry.base_at(plant, shot.on_ns + round(t_s * 1e9))
        point = geometry.beam_point(*shot.angles_at(float(t_s)), base)
        if point is None:
            return []
        offsets.append(point - base)
    if not shot.sweeping:
        return [(existing[0], existing[1], offsets[0], -geometry.velocity_camera())]
    return [(float(t0), float(t1), o0, (o1 - o0) / (t1 - t0) if t1 > t0 else np.zeros(3))
            for t0, t1, o0, o1 in zip(times[:-1], times[1:], offsets[:-1], offsets[1:])]


def _times_within(pieces: list[Piece], radius_m: float) -> list[tuple[float, float]]:
    """The intervals of the shot (s since the beam came on) with the beam point within `radius_m` of the base.

    On each straight piece |offset + w t| <= r is a quadratic in t; touching intervals are joined.
    """
    intervals: list[tuple[float, float]] = []
    for begin_s, end_s, offset, w in pieces:
        a, b, c = float(w @ w), 2.0 * float(offset @ w), float(offset @ offset) - radius_m ** 2
        if a == 0:
            low, high = (-math.inf, math.inf) if c <= 0 else (math.inf, -math.inf)
        else:
            discriminant = b * b - 4 * a * c
            if discriminant < 0:
                continue
            root = math.sqrt(discriminant)
            low, high = (-b - root) / (2 * a), (-b + root) / (2 * a)
        low, high = max(begin_s + low, begin_s), min(begin_s + high, end_s)
        if low >= high:
            continue
        if intervals and low <= intervals[-1][1] + 1e-12:
            intervals[-1] = (intervals[-1][0], high)
        else:
            intervals.append((low, high))
    return intervals


def _distance_at(pieces: list[Piece], t_s: float) -> float:
    """The beam point's distance (m) from the plant's base `t_s` into the shot; inf if it misses the plant's plane."""
    piece = next((p for p in pieces if p[0] <= t_s <= p[1]), pieces[-1] if pieces else None)
    if piece is None:
        return math.inf
    begin_s, _, offset, w = piece
    return float(np.linalg.norm(offset + w * (t_s - begin_s)))


def _closest_approach(pieces: list[Piece]) -> float:
    """The least distance (m) between the beam point and the plant's base while both the beam and the plant exist."""
    nearest = math.inf
    for begin_s, end_s, offset, w in pieces:
        speed_sq = float(w @ w)
        along_s = min(max(-float(offset @ w) / speed_sq, 0.0), end_s - begin_s) if speed_sq else 0.0
        nearest = min(nearest, float(np.linalg.norm(offset + w * along_s)))
    return nearest


def _reachable_s(geometry: TrialGeometry, plant: BedPlant, span: tuple[int, int], settings: JudgeSettings) -> float:
    """Time (s) the plant's base is in reach (TrialGeometry.in_reach) between its appearance and the trial's end."""
    start_s = (max(plant.first_seen_ns, span[0]) - plant.stamp_ns) / 1e9
    end_s = (span[1] - plant.stamp_ns) / 1e9
    if end_s <= start_s:
        return 0.0
    velocity = geometry.velocity_camera()
    position = np.asarray(plant.position_camera, float)

    def in_reach(t_s: float) -> bool:
        return geometry.in_reach(position + velocity * t_s)

    if not velocity.any():
        return end_s - start_s if in_reach(start_s) else 0.0
    times = np.linspace(start_s, end_s, max(2, math.ceil((end_s - start_s) / REACH_SCAN_S) + 1))
    states = [in_reach(t) for t in times]
    total = 0.0
    for t0, t1, s0, s1 in zip(times[:-1], times[1:], states[:-1], states[1:]):
        if s0 == s1:
            total += (t1 - t0) * s0
            continue
        low, high = t0, t1   # in reach changes between them: bisect to the step
        while high - low > settings.step_s:
            middle = (low + high) / 2
            low, high = (middle, high) if in_reach(middle) == s0 else (low, middle)
        change = (low + high) / 2
        total += change - t0 if s0 else t1 - change
    return float(total)


def _plain(value):
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()
    return value


def _mean(values: Sequence[float]) -> float | None:
    return float(statistics.fmean(values)) if values else None


def _median(values: Sequence[float]) -> float | None:
    return float(statistics.median(values)) if values else None
