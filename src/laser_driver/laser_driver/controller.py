"""The laser's shot controller (ROS-free): targets, device status and time in; aim, fire and make-safe decisions out.

It owns every rule of the driver; whoever runs it (the lifecycle node, the pointing verification)
only turns messages into its inputs and its decisions into device calls:
- target choice: among the targets of the newest frame not yet shot since arming and seen in at
  least `min_sightings` consecutive frames (a track seen once has no velocity yet: on a moving bed it
  would be shot where it was, not where it is), the one the `policy` picks (targeting.choose),
  aimed where it will be in the middle of the shot when `predict` is on and it moves
  (targeting.shot_middle_ns, targeting.predict);
- shot timing: aim, wait for the axes to settle (a target whose axes have not settled within
  `settle_timeout_s` is given up and chosen afresh) and, for a moving target aimed ahead, for the
  start its aim was predicted for, fire for `dwell_s`, nothing new until the
  shot is over; each track is shot once, and so is each place: a target whose position comes within
  `min_shot_spacing_m` of where an earlier shot was aimed (moved on with that target's velocity) counts
  as shot, so a plant whose track breaks up (a crop the detector takes for a weed now and then) is not
  shot again and again;
- sweeping (`sweep`, for a moving target with `predict`): the axes are aimed where the target will
  be when the shot starts, and the shot is a SWEEP whose constant axis rates, worked out as it fires,
  bring the beam to where the target will be when the shot ends, so the beam rides on the plant
  through the dwell instead of letting the bed carry the plant through the spot. A unit without SWEEP
  (it refuses the command as unknown) gets fixed shots aimed at the middle of the shot from then on;
- crops (no-fire zone): a target is skipped, not shot and not marked shot, while its aim point
  lies within `crop_margin_m` of any crop's extent (its radius around its position) at any time
  of the shot, the crop predicted from its velocity to the shot's start and end, the beam's point
  moving with a sweep (crop_clearance_m);
  checked when aiming and again, with the newest crops, just before firing. The crops are every
  sighting of the frames of the last `crop_memory_s`, each predicted from its own frame: a crop the
  detector misses in one frame is still there, and where its estimated place or extent wanders from
  frame to frame the beam keeps clear of all of them;
- stale targets: target data older than `stale_after_s` (since it was received) makes safe;
- faults: a FAULT frame, a fault the status reports, a protocol error, a pressed e-stop and a lost
  link make safe (where the link allows) and latch the fault; nothing is shot while a fault is
  latched. Arming clears it, and a lost link's fault clears when the link is back;
- arming: only with the link up, the e-stop released and the interlock closed; it starts afresh
  (no track shot yet, only targets received after it count);
- reconnection: after a lost link, attempts with a back-off that doubles from RECONNECT_FIRST_S
  up to `reconnect_max_s`;
- calibrating mode (laser-camera calibration): no target is aimed at or shot while it lasts; instead
  `calibration_aim` and `calibration_pulse` aim at given angles and pulse the beam for at most
  `calibration_pulse_max_s`, each only with the interlocks a shot needs (armed, active, interlock
  closed, no e-stop, no latched or reported fault; for a pulse also the axes settled), and refused
  with the reason (CalibrationRefused) otherwise. Leaving the mode counts only targets received after it.

Time comes from two injected clocks in ns: `clock`, steady, for every timeout, and `stamp_clock`,
the time base of the targets' capture stamps (the ROS clock, which may follow a replay), for
prediction. Diagnostics go to `report` (NodeDiagnostics fits; Tally keeps them in memory).
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
import math
import time
from typing import Protocol, TYPE_CHECKING

import numpy as np

from laser_driver.geometry import GalvoGeometry, OutOfReach, PanTiltGeometry
from laser_driver.protocol import FaultCode, NakReason
from laser_driver.targeting import Candidate, choose, POLICIES, predict, shot_middle_ns

if TYPE_CHECKING:
    from laser_driver.device import DeviceStatus

RECONNECT_FIRST_S = 0.5   # wait before the first reconnection attempt after a lost link
# Clearance kept between the beam's ground point and a crop's measured footprint: the beam spot's
# radius and the pointing error take a few millimetres of it; the rest is for the crop's leaves,
# which reach past the footprint the localizer measures (its plant pixels' reach from the base, on the ground).
CROP_MARGIN_M = 0.02


@dataclass(frozen=True)
class Target:
    """One tracked plant as the localizer measured it, in the laser frame: a weed to shoot or a crop to spare."""

    track_id: int
    score: float
    position: np.ndarray     # aim point (the plant's base), m
    velocity: np.ndarray     # m/s
    class_id: int = 0
    label: str = ''
    radius: float = 0.0      # of the plant's footprint on the ground around `position`, m


@dataclass(frozen=True)
class TargetFrame:
    """The targets and the crops of one camera frame; `stamp_ns`: its capture time, on the stamp clock."""

    stamp_ns: int
    targets: tuple[Target, ...]
    crops: tuple[Target, ...] = ()   # never shot; the beam keeps `crop_margin_m` clear of each


@dataclass(frozen=True)
class ControllerSettings:
    """The driver's shot rules (the node's parameters of the same names)."""

    policy: str = 'shortest_path'
    dwell_s: float = 0.2
    predict: bool = True
    settle_timeout_s: float = 0.5
    stale_after_s: float = 0.5
    reconnect_max_s: float = 4.0
    step_period_s: float = 0.1   # how often `step` runs: a settled axis is seen up to one period late
    crop_margin_m: float = CROP_MARGIN_M   # least distance from the beam's ground point to a crop's extent
    # Consecutive target frames a track must be in before it is shot: a plant's first sightings come as it
    # enters the view, cut by the border or seen from the side, where its aim point is the least sure.
    min_sightings: int = 3
    crop_memory_s: float = 2.0   # a crop seen this long ago (stamp clock) still keeps the beam away
    min_shot_spacing_m: float = 0.015   # a target this close to an earlier shot's aim point counts as shot
    sweep: bool = True           # a moving target's beam follows it through the shot (SWEEP)
    calibration_pulse_max_s: float = 0.3   # longest beam pulse in calibrating mode

    def __post_init__(self) -> None:
        if self.policy not in POLICIES:
            raise ValueError(f'unknown targeting policy {self.policy!r}; choose from {", ".join(POLICIES)}')
        for name in ('dwell_s', 'settle_timeout_s', 'stale_after_s', 'reconnect_max_s', 'step_period_s',
                     'calibration_pulse_max_s'):
            if not getattr(self, name) > 0:
                raise ValueError(f'{name} must be a positive number of seconds, got {getattr(self, name)!r}')
        if not self.min_shot_spacing_m >= 0:
            raise ValueError(f'min_shot_spacing_m must be 0 m or more, got {self.min_shot_spacing_m!r}')
        if not self.crop_memory_s >= 0:
            raise ValueError(f'crop_memory_s must be 0 s or more, got {self.crop_memory_s!r}')
        if not (isinstance(self.min_sightings, int) and self.min_sightings >= 1):
            raise ValueError(f'min_sightings must be a whole number of frames, 1 or more, got {self.min_sightings!r}')
        if not self.crop_margin_m >= 0:   # NaN fails too
            raise ValueError(f'crop_margin_m must be a distance of 0 m or more, got {self.crop_margin_m!r}')


DEFAULTS = ControllerSettings()


def crop_clearance_m(point: np.ndarray, crops: Sequence[Target], stamp_ns: int, start_ns: int,
                     end_ns: int, point_velocity: np.ndarray | None = None) -> tuple[float, Target | None]:
    """How close a beam on `point` comes to the nearest crop's extent during a shot, and that crop.

    The crops were seen at `stamp_ns` and move at their velocities (with the bed); the beam's point is
    at `point` when the shot starts and moves at `point_velocity` (a sweep; None: it holds still). Over
    a shot from `start_ns` to `end_ns` (stamp clock) each crop's position relative to the beam's point
    sweeps the segment between its relative positions then. The clearance is `point`'s least distance
    to that segment less the crop's radius (negative: inside the crop's footprint); inf without crops.
    """
    point = np.asarray(point, float)
    beam_travel = (np.zeros(3) if point_velocity is None else np.asarray(point_velocity, float)) * (
        (end_ns - start_ns) / 1e9)
    clearance, nearest = math.inf, None
    for crop in crops:
        start = predict(crop.position, crop.velocity, stamp_ns, start_ns)
        sweep = predict(crop.position, crop.velocity, stamp_ns, end_ns) - start - beam_travel
        length_sq = float(sweep @ sweep)
        along = 0.0 if length_sq == 0 else min(max(float((point - start) @ sweep) / length_sq, 0.0), 1.0)
        # A negative radius counts as none; a NaN anywhere (unusable crop data) as no clearance at all.
        distance = float(np.linalg.norm(point - (start + along * sweep))) - max(crop.radius, 0.0)
        if math.isnan(distance):
            distance = -math.inf
        if distance < clearance or nearest is None:
            clearance, nearest = distance, crop
    return clearance, nearest


@dataclass(frozen=True)
class Aim:
    """Point the axes at `angles` (pan, tilt; commanded rad) for target `track_id`."""

    angles: tuple[float, float]
    track_id: int


@dataclass(frozen=True)
class Fire:
    """Switch the laser on for `duration_s` at target `track_id`, measured in the frame captured at `stamp_ns`.

    `rates` (pan, tilt; rad/s): the axes move at these while the beam is on (a SWEEP); zero: a FIRE.
    `start_in_s`: send it this long from now (less than one step), when the shot is due.
    """

    duration_s: float
    track_id: int
    stamp_ns: int
    rates: tuple[float, float] = (0.0, 0.0)
    start_in_s: float = 0.0


@dataclass(frozen=True)
class MakeSafe:
    """Laser off and disarmed, because of `reason`."""

    reason: str


@dataclass(frozen=True)
class Reconnect:
    """Open the link again: the back-off since the last attempt has passed."""


@dataclass(frozen=True)
class StopBeam:
    """Laser off now, staying armed, because of `reason`."""

    reason: str


@dataclass(frozen=True)
class CalibrationAim:
    """Calibrating mode: point the axes at `angles` (pan, tilt; commanded rad), the beam off."""

    angles: tuple[float, float]


@dataclass(frozen=True)
class CalibrationPulse:
    """Calibrating mode: the beam on for `duration_s` where the axes are."""

    duration_s: float


class CalibrationRefused(Exception):
    """A calibration command the rules do not allow now; the message says why."""


Decision = Aim | Fire | MakeSafe | Reconnect | None


@dataclass(frozen=True)
class _Plan:
    """The target being aimed at.

    Where (laser frame, m), since when (clock ns), when its shot is due to start (stamp clock ns; a
    moving target aimed ahead, else None) and whether the shot sweeps with it.
    """

    candidate: Candidate
    aim_point: np.ndarray
    aimed_ns: int
    due_ns: int | None
    sweeping: bool = False


class Report(Protocol):
    """Where the controller's diagnostics go."""

    def count(self, key: str, n: int = 1) -> None:
        """Count an event."""

    def error(self, key: str, text: str) -> None:
        """Count an error under `key`; `text` says what happened."""

    def set_value(self, key: str, value: object) -> None:
        """A state value shown as is."""


@dataclass
class Tally:
    """A Report kept in memory."""

    counts: Counter[str] = field(default_factory=Counter)
    errors: list[tuple[str, str]] = field(default_factory=list)
    values: dict[str, object] = field(default_factory=dict)

    def count(self, key: str, n: int = 1) -> None:
        self.counts[key] += n

    def error(self, key: str, text: str) -> None:
        self.counts[key] += 1
        self.errors.append((key, text))

    def set_value(self, key: str, value: object) -> None:
        self.values[key] = value


class ShotController:
    """The shot rules of one laser unit; see the module's docstring.

    Feed it `receive` (targets), `estop`, and once per control period `step` with the device's
    status; carry out what it decides, and tell it what became of the device: `connected`,
    `connect_failed`, `link_lost`, `refused`, `protocol_error`, `set_fault`, and `may_arm` then
    `armed` around arming. `make_safe` is for the runner's own reasons (a lifecycle transition).
    Calibration: `enter_calibration`, `calibration_aim`, `calibration_pulse`, `calibration_off`,
    `leave_calibration`.
    """

    def __init__(self, settings: ControllerSettings = DEFAULTS, *, clock: Callable[[], int] = time.monotonic_ns,
                 stamp_clock: Callable[[], int] | None = None, report: Report | None = None) -> None:
        self.settings = settings
        self.clock = clock
        self.stamp_clock = stamp_clock or clock
        self.report = report if report is not None else Tally()
        self.geometry: PanTiltGeometry | GalvoGeometry | None = None   # the unit's pointing model, from `connected`
        self.slew_rate_rad_s = 1.0
        self.fault: tuple[int, str] = (FaultCode.NONE, '')
        self.estop_pressed = False
        self._targets: TargetFrame | None = None
        self._targets_received_ns = 0
        self._shot: set[int] = set()
        # Track id: consecutive target frames it is in, up to the newest. Kept across arming: it is what
        # the perception saw, and a slow pipeline (seconds a frame) would otherwise need two more frames
        # after every re-arm.
        self._sightings: dict[int, int] = {}
        # Every sighting of a crop within `crop_memory_s`: (the frame's stamp, the crop then).
        self._crops: list[tuple[int, Target]] = []
        # Where the shots since arming were aimed, by track id: (stamp clock ns, aim point, the target's velocity).
        self._shot_points: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}
        self._plan: _Plan | None = None
        self._skipped_near_crop: set[int] = set()   # track ids counted as skipped near a crop since arming
        self._firing_until_ns = 0
        self._reconnect_delay_s = RECONNECT_FIRST_S
        self._next_reconnect_ns = 0
        self.calibrating = False

    @property
    def aiming_at(self) -> int | None:
        """The track id of the target the axes are being aimed at, if any."""
        return None if self._plan is None else self._plan.candidate.track_id

    # --- inputs ----------------------------------------------------------------------------
    def receive(self, frame: TargetFrame) -> None:
        """The newest targets; they replace the previous frame's."""
        self._sightings = {t.track_id: self._sightings.get(t.track_id, 0) + 1 for t in frame.targets}
        oldest_ns = frame.stamp_ns - self.settings.crop_memory_s * 1e9
        self._crops = [seen for seen in self._crops if seen[0] >= oldest_ns]
        self._crops.extend((frame.stamp_ns, crop) for crop in frame.crops)
        self._targets = frame
        self._targets_received_ns = self.clock()

    def estop(self, pressed: bool) -> MakeSafe | None:
        """The e-stop input: pressing it makes safe and latches FAULT_ESTOP."""
        decision = None
        if pressed and not self.estop_pressed:
            decision = self.make_safe('e-stop pressed')
            self.set_fault(FaultCode.ESTOP, 'e-stop topic pressed: disarmed')
        self.estop_pressed = pressed
        return decision

    def step(self, status: DeviceStatus | None, faults: Sequence[tuple[int, str]] = (), *,
             active: bool = True) -> Decision:
        """One control period: what to do now.

        `status`: the device's status read just now, None while the link is down; `faults`: the
        (code, text) FAULT frames it sent since the last step; `active`: the runner allows shooting
        (the node's lifecycle state is active).
        """
        now = self.clock()
        if status is None:
            return Reconnect() if now >= self._next_reconnect_ns else None
        decision = self._check_faults(status, faults)
        if (decision is not None or not (active and status.armed) or self.fault[0] != FaultCode.NONE
                or self.calibrating):
            return decision
        return self._engage(status, now)

    # --- calibrating mode ------------------------------------------------------------------
    def enter_calibration(self) -> StopBeam:
        """Calibrating mode: targets are no longer aimed at or shot; the shot in progress ends."""
        self.calibrating = True
        self._plan = None
        self._firing_until_ns = 0
        self.report.set_value('mode', 'calibrating')
        return StopBeam('calibrating mode')

    def leave_calibration(self) -> StopBeam:
        """Back to shooting; only targets received from now on count (as after arming)."""
        self.calibrating = False
        self._targets = None
        self.report.set_value('mode', 'shooting')
        return StopBeam('calibrating mode left')

    def calibration_aim(self, pan: float, tilt: float, status: DeviceStatus | None, *,
                        active: bool = True) -> CalibrationAim:
        """Aim at commanded (pan, tilt) with the beam off; CalibrationRefused unless the rules allow it."""
        self._check_calibration(status, active)
        for name, value, (low, high) in (('pan', pan, self.geometry.pan_limits),
                                         ('tilt', tilt, self.geometry.tilt_limits)):
            if not low <= value <= high:   # NaN fails too
                raise CalibrationRefused(f"{name} {value} rad is outside the unit's limits [{low:.4f}, {high:.4f}]")
        return CalibrationAim((float(pan), float(tilt)))

    def calibration_pulse(self, duration_s: float, status: DeviceStatus | None, *,
                          active: bool = True) -> CalibrationPulse:
        """The beam on for `duration_s` where the axes are; CalibrationRefused unless the rules allow it."""
        self._check_calibration(status, active)
        longest = self.settings.calibration_pulse_max_s
        if not 0 < duration_s <= longest:
            raise CalibrationRefused(f'a calibration pulse must last more than 0 s and at most '
                                     f'calibration_pulse_max_s = {longest:g} s, got {duration_s!r}')
        if status.moving:
            raise CalibrationRefused(f'the axes are still moving (at pan {status.pan:.4f}, tilt {status.tilt:.4f} '
                                     'rad): wait for them to settle')
        if status.firing:
            raise CalibrationRefused('the beam is on: wait for the pulse to end, or switch it off')
        return CalibrationPulse(float(duration_s))

    def calibration_off(self, status: DeviceStatus | None) -> StopBeam:
        """The beam off now, in calibrating mode (where no shot can be on that it would cut short)."""
        if not self.calibrating:
            raise CalibrationRefused('not in calibrating mode (call ~/calibrating with true first)')
        if status is None:
            raise CalibrationRefused('the laser unit is not connected')
        return StopBeam('calibration beam off')

    def _check_calibration(self, status: DeviceStatus | None, active: bool) -> None:
        """The interlocks of a shot, and the mode: CalibrationRefused naming the first that fails."""
        if not self.calibrating:
            reason = 'not in calibrating mode (call ~/calibrating with true first)'
        elif status is None:
            reason = 'the laser unit is not connected'
        elif self.estop_pressed or status.estop:
            reason = 'the e-stop is pressed'
        elif self.fault[0] != FaultCode.NONE:
            reason = f'a fault is latched ({self.fault[1]}): arm again to clear it'
        elif status.fault_code != FaultCode.NONE:
            reason = f'the laser unit reports a fault: {status.fault_text}'
        elif not status.interlock_closed:
            reason = 'the interlock is open'
        elif not active:
            reason = 'the driver is not active'
        elif not status.armed:
            reason = 'the laser unit is not armed (arm through ~/arm)'
        else:
            return
        raise CalibrationRefused(reason)

    # --- what became of the device ---------------------------------------------------------
    def connected(self, geometry: PanTiltGeometry | GalvoGeometry, slew_rate_rad_s: float) -> None:
        """The link is up, the device disarmed; `geometry` is limited to what it reports it can reach."""
        self.geometry = geometry
        self.slew_rate_rad_s = slew_rate_rad_s
        self._reconnect_delay_s = RECONNECT_FIRST_S
        if self.fault[0] == FaultCode.LINK_LOST:
            self.fault = (FaultCode.NONE, '')

    def connect_failed(self) -> None:
        """An attempt to open the link failed: the next waits twice as long, up to `reconnect_max_s`."""
        self._reconnect_delay_s = min(2 * self._reconnect_delay_s, self.settings.reconnect_max_s)
        self._schedule_reconnect()

    def link_lost(self, text: str) -> None:
        """The link failed (`text` says how): latches FAULT_LINK_LOST, drops the shot being aimed."""
        self.set_fault(FaultCode.LINK_LOST, text)
        self._plan = None
        self._schedule_reconnect()

    def refused(self, decision: Decision, text: str, reason: int | None = None) -> None:
        """The device refused a request (a NAK, `reason` its NakReason) while carrying out `decision`.

        The aim is given up, and a refused shot does not count, so its target is chosen again. A sweep
        refused as an unknown command (a unit without SWEEP) turns sweeping off for good.
        """
        self.report.error('refused', f'the laser unit refused a request: {text}')
        self._plan = None
        if isinstance(decision, Fire) and any(decision.rates) and reason == NakReason.UNKNOWN_COMMAND:
            self.settings = replace(self.settings, sweep=False)
            self.report.set_value('sweep', 'the laser unit has no SWEEP: fixed shots')
        if isinstance(decision, Fire):
            self._shot.discard(decision.track_id)
            self._shot_points.pop(decision.track_id, None)
            self._firing_until_ns = 0

    def protocol_error(self, text: str) -> MakeSafe:
        """The device answered something unreadable: make safe and latch FAULT_PROTOCOL."""
        decision = self.make_safe('protocol error')
        self.set_fault(FaultCode.PROTOCOL, text)
        return decision

    def set_fault(self, code: int, text: str) -> None:
        """Latch a fault (shown until arming or, for a lost link, until the link is back)."""
        self.fault = (code, text)
        self.report.error(f'fault {code}', text)

    def may_arm(self, status: DeviceStatus | None) -> bool:
        """Whether arming may go ahead, given the device's status read just now (None: the link is down).

        A refusal is latched as the fault.
        """
        if status is None:
            self.set_fault(FaultCode.LINK_LOST, 'cannot arm: the laser unit is not connected')
        elif self.estop_pressed:
            self.set_fault(FaultCode.ESTOP, 'cannot arm: the e-stop topic is pressed')
        elif not status.interlock_closed:
            self.set_fault(FaultCode.INTERLOCK_OPEN, 'cannot arm: the interlock is open')
        else:
            return True
        return False

    def armed(self) -> None:
        """The device accepted ARM: the fault is cleared, no track counts as shot, only newer targets count."""
        self.fault = (FaultCode.NONE, '')
        self._shot.clear()
        self._shot_points.clear()
        self._skipped_near_crop.clear()
        self._targets = None

    def make_safe(self, reason: str) -> MakeSafe:
        """Give up the aim and the shot in progress; the decision to carry out."""
        self._plan = None
        self._firing_until_ns = 0
        return MakeSafe(reason)

    # --- the rules -------------------------------------------------------------------------
    def _check_faults(self, status: DeviceStatus, faults: Sequence[tuple[int, str]]) -> MakeSafe | None:
        decision = None
        for code, text in faults:
            decision = self.make_safe(f'device fault {code}')
            self.set_fault(code, f'device fault: {text}')
        # The device reports its fault until it is armed again: latch it once.
        if status.fault_code != FaultCode.NONE and status.fault_code != self.fault[0]:
            decision = self.make_safe(f'device fault {status.fault_code}')
            self.set_fault(status.fault_code, f'device reports: {status.fault_text}')
        return decision

    def _engage(self, status: DeviceStatus, now: int) -> Decision:
        s = self.settings
        if now < self._firing_until_ns or self._targets is None:
            return None
        if now - self._targets_received_ns > s.stale_after_s * 1e9:
            self.report.error('stale targets', f'no targets for {s.stale_after_s} s: disarmed')
            return self.make_safe('target data stale')
        if self._plan is None:
            return self._aim(status, now)
        plan = self._plan
        candidate = plan.candidate
        if status.moving:
            if now - plan.aimed_ns > s.settle_timeout_s * 1e9:
                self.report.error('settle timeout', f'target {candidate.track_id}: axes did not settle')
                self._plan = None
            return None
        # A moving target was aimed where it will be in the middle (or, sweeping, at the start) of a shot
        # starting then: the axes may settle sooner than the plan allowed for, and a shot fired early
        # lands ahead of the plant. Due within the next step, it starts exactly then (`Fire.start_in_s`):
        # at the bed's speed a step's lateness is millimetres.
        now_stamp_ns = self.stamp_clock()
        start_in_ns = 0 if plan.due_ns is None else max(0, plan.due_ns - now_stamp_ns)
        if start_in_ns >= s.step_period_s * 1e9:
            return None
        start_ns = now_stamp_ns + start_in_ns
        rates, beam_velocity = (0.0, 0.0), None
        if plan.sweeping:
            try:
                rates, beam_velocity = self._sweep_rates(candidate, plan.aim_point, (status.pan, status.tilt),
                                                         start_ns)
            except OutOfReach as exc:
                self._out_of_reach(exc)
                self._plan = None
                return None
        # Checked again as the shot starts now: newer crops may have come in since the aim, and the
        # settle may have taken longer than the aim assumed.
        if self._near_crop(candidate.track_id, plan.aim_point, start_ns, beam_velocity):
            self._plan = None
            return None
        self._firing_until_ns = now + start_in_ns + int(s.dwell_s * 1e9)
        self._shot.add(candidate.track_id)
        self._shot_points[candidate.track_id] = (start_ns, np.asarray(plan.aim_point, float),
                                                 np.asarray(candidate.velocity))
        self._plan = None
        return Fire(s.dwell_s, candidate.track_id, candidate.stamp_ns, rates, start_in_ns / 1e9)

    def _sweep_rates(self, candidate: Candidate, start_point: np.ndarray, pointing: tuple[float, float],
                     start_ns: int) -> tuple[tuple[float, float], np.ndarray]:
        """The axis rates (rad/s) of a sweep starting at `start_ns`, and the beam point's velocity (laser frame, m/s).

        They take the beam from `pointing` (and its point from `start_point`) to where the target is when
        the shot ends; OutOfReach if that lies beyond the limits.
        """
        dwell_s = self.settings.dwell_s
        end_point = predict(candidate.position, candidate.velocity, candidate.stamp_ns,
                            start_ns + int(dwell_s * 1e9))
        end = self.geometry.angles_for(end_point)
        rates = ((end[0] - pointing[0]) / dwell_s, (end[1] - pointing[1]) / dwell_s)
        return rates, (end_point - np.asarray(start_point, float)) / dwell_s

    def _out_of_reach(self, exc: OutOfReach) -> None:
        self.report.count('targets out of reach')
        self.report.set_value('last out of reach', str(exc))

    def _aim(self, status: DeviceStatus, now: int) -> Aim | None:
        pointing = (status.pan, status.tilt)
        now_stamp_ns = self.stamp_clock()
        aimable: list[_Plan] = []
        for target in self._targets.targets:
            if target.track_id in self._shot or self._sightings.get(target.track_id, 0) < self.settings.min_sightings:
                continue
            if self._shot_near(target, self._targets.stamp_ns, now_stamp_ns):
                self._shot.add(target.track_id)
                self.report.count('targets where a shot was aimed already')
                continue
            try:
                candidate, aim_point, start_ns = self._candidate(target, self._targets.stamp_ns, now_stamp_ns,
                                                                 pointing)
            except OutOfReach as exc:
                self._out_of_reach(exc)
                continue
            moving = self.settings.predict and bool(np.any(target.velocity))
            sweeping = moving and self.settings.sweep
            if not self._near_crop(target.track_id, aim_point, start_ns, target.velocity if sweeping else None):
                aimable.append(_Plan(candidate, aim_point, now, start_ns if moving else None, sweeping))
        chosen = choose([plan.candidate for plan in aimable], self.settings.policy, pointing)
        if chosen is None:
            return None
        self._plan = next(plan for plan in aimable if plan.candidate is chosen)
        return Aim(chosen.angles, chosen.track_id)

    def _candidate(self, target: Target, stamp_ns: int, now_stamp_ns: int,
                   pointing: tuple[float, float]) -> tuple[Candidate, np.ndarray, int]:
        """The target with the angles of where it will be in the middle of the shot (predicted) or was seen.

        Sweeping, where it will be at the start of the shot, and where it will be at its end must be
        in reach too. Also that aim point (laser frame, m) and when the shot would start (stamp clock ns).
        """
        s = self.settings
        angles = self.geometry.angles_for(target.position)
        start_ns = shot_middle_ns(now_stamp_ns, pointing, angles, self.slew_rate_rad_s, s.step_period_s, 0.0)
        aim_point = np.asarray(target.position, float)
        if s.predict and np.any(target.velocity):
            if s.sweep:
                aim_point = predict(target.position, target.velocity, stamp_ns, start_ns)
                self.geometry.angles_for(predict(target.position, target.velocity, stamp_ns,
                                                 start_ns + int(s.dwell_s * 1e9)))
            else:
                middle_ns = shot_middle_ns(now_stamp_ns, pointing, angles, self.slew_rate_rad_s, s.step_period_s,
                                           s.dwell_s)
                aim_point = predict(target.position, target.velocity, stamp_ns, middle_ns)
            angles = self.geometry.angles_for(aim_point)
        candidate = Candidate(target.track_id, target.score, target.position, target.velocity, stamp_ns, angles)
        return candidate, aim_point, start_ns

    def _shot_near(self, target: Target, stamp_ns: int, now_ns: int) -> bool:
        """Whether an earlier shot since arming was aimed within `min_shot_spacing_m` of the target (both now)."""
        here = predict(target.position, target.velocity, stamp_ns, now_ns)
        spacing = self.settings.min_shot_spacing_m
        return any(np.linalg.norm(predict(point, velocity, shot_ns, now_ns) - here) < spacing
                   for shot_ns, point, velocity in self._shot_points.values())

    def _near_crop(self, track_id: int, aim_point: np.ndarray, start_ns: int,
                   beam_velocity: np.ndarray | None = None) -> bool:
        """Whether a shot at `aim_point` starting at `start_ns` (stamp clock) comes within `crop_margin_m` of a crop.

        `beam_velocity`: a sweep's (the beam point moves from `aim_point` at it). The crops are every sighting
        of the last `crop_memory_s`, each predicted from its frame. A target skipped for it is counted once per
        track id.
        """
        s = self.settings
        clearance, crop = math.inf, None
        for stamp_ns in sorted({seen for seen, _ in self._crops}):
            crops = [c for seen, c in self._crops if seen == stamp_ns]
            found = crop_clearance_m(aim_point, crops, stamp_ns, start_ns, start_ns + int(s.dwell_s * 1e9),
                                     beam_velocity)
            if found[0] < clearance or crop is None:
                clearance, crop = found
        if clearance >= s.crop_margin_m:
            return False
        if track_id not in self._skipped_near_crop:
            self._skipped_near_crop.add(track_id)
            self.report.count('targets skipped near a crop')
            if math.isfinite(clearance):
                text = (f'target {track_id}: the beam would come {clearance * 1e3:.0f} mm from the edge of crop '
                        f'{crop.track_id}, under the margin of {s.crop_margin_m * 1e3:.0f} mm')
            else:
                text = f'target {track_id}: crop {crop.track_id} has no usable position, velocity or radius'
            self.report.set_value('last skipped near a crop', text)
        return True

    def _schedule_reconnect(self) -> None:
        self._next_reconnect_ns = self.clock() + int(self._reconnect_delay_s * 1e9)
