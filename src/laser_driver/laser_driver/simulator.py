"""A simulated laser unit on a pseudo-terminal, speaking doc/PROTOCOL.md, for tests and bench work.

Two layers:
- `DeviceModel`: the device's behaviour with no I/O and no clock of its own (time is passed
  in, seconds on any monotonic scale): command handling, axis motion at the slew rate, shot
  timing, and the device-side safety (heartbeat watchdog, on-time cap, interlock, e-stop).
  The firmware sketch (firmware/laser_unit) implements the same rules.
- `DeviceSimulator`: the model behind a pty in a background thread, with injected latency,
  frame loss and damage, and a disconnect/reconnect of the port.

`laser-device-sim --link PATH` runs a simulator as its own process (see `main`); with `--beam-topic`
it also publishes each laser transition as weed_msgs/LaserBeam (`BeamPublisher`), the unit's own account
of where its beam was and when, for a judge that does not trust the driver.
"""
from __future__ import annotations

import argparse
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
import math
import os
from pathlib import Path
import random
import select
import signal
import sys
import threading
import time
import tty

from laser_driver.protocol import (Command, encode, FaultCode, format_flag, format_real, Frame, FrameError, LineDecoder,
                                   NakReason, parse_int, parse_real, PROTOCOL_VERSION, text_arg)

SETTLE_TOLERANCE_RAD = 1e-3      # an axis within this of its target has settled
MAX_FIRE_MS = 65535              # largest FIRE argument accepted (then capped to the max on-time)
MAX_FIRMWARE_LENGTH = 24         # so that the HELLO reply fits in one frame
MAX_SLEW_RATE = 1000.0           # rad/s; like the angle limits (|x| <= pi), keeps numbers short on the line
DEFAULT_FIRMWARE = f'laser-device-sim {PROTOCOL_VERSION}.0'


@dataclass(frozen=True)
class DeviceLimits:
    """What the device enforces and reports in its HELLO reply."""

    heartbeat_timeout_s: float = 0.5
    max_on_time_s: float = 0.5
    slew_rate_rad_s: float = 3.0
    pan_limits: tuple[float, float] = (-0.6, 0.6)     # rad, (min, max)
    tilt_limits: tuple[float, float] = (-0.6, 0.6)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.slew_rate_rad_s) and 0 < self.slew_rate_rad_s <= MAX_SLEW_RATE):
            raise ValueError(f'slew_rate_rad_s must be within (0, {MAX_SLEW_RATE}] rad/s, got {self.slew_rate_rad_s}')
        for name in ('heartbeat_timeout_s', 'max_on_time_s'):    # reported in whole milliseconds
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.001 <= value <= MAX_FIRE_MS / 1000):
                raise ValueError(f'{name} must be within [0.001, {MAX_FIRE_MS / 1000}] s, got {value}')
        for name in ('pan_limits', 'tilt_limits'):
            low, high = getattr(self, name)
            if not -math.pi <= low < high <= math.pi:
                raise ValueError(f'{name} must be (min, max) with -pi <= min < max <= pi rad, '
                                 f'got {getattr(self, name)}')


@dataclass(frozen=True)
class LaserEvent:
    """A laser transition: `stamp` in the model's time (time.monotonic() in DeviceSimulator).

    `pan` and `tilt` are the axes' angles (rad) at the transition. `reason` says why the laser went
    off: 'duration' (the shot ended), 'stop', 'disarm', 'aim' (a new AIM ends the shot), 'watchdog',
    'interlock', 'estop', 'shutdown'; '' for on. `pan_rate` and `tilt_rate` (rad/s, on only): the
    axes' constant rates while the beam is on (a SWEEP; 0 for a FIRE), so the beam at time t of the
    shot points at (pan + pan_rate t, tilt + tilt_rate t) until it goes off.
    """

    stamp: float
    on: bool
    pan: float
    tilt: float
    reason: str = ''
    pan_rate: float = 0.0
    tilt_rate: float = 0.0


class _Refused(Exception):
    """A command the device will not carry out; becomes a NAK."""

    def __init__(self, reason: NakReason, text: str) -> None:
        super().__init__(text)
        self.reason = reason


class DeviceModel:
    """The laser unit's logic. Not thread-safe; DeviceSimulator serialises calls.

    Its methods take the time `now` (s) where it matters and return the frames the device sends.
    Call `tick` often (the device's main loop): it moves the axes, ends shots, samples
    the interlock and e-stop inputs and runs the watchdog. A command is validated
    completely before anything of it is carried out.
    """

    def __init__(self, limits: DeviceLimits, now: float, firmware: str = DEFAULT_FIRMWARE) -> None:
        if len(firmware) > MAX_FIRMWARE_LENGTH or text_arg(firmware) != firmware:
            raise ValueError(f'firmware name must be up to {MAX_FIRMWARE_LENGTH} printable characters without '
                             f'"$", "*" or ",", got {firmware!r}')
        self.limits = limits
        self.firmware = firmware
        self.armed = False
        self.laser_on = False
        self.pan = self.tilt = 0.0
        self.target = (0.0, 0.0)
        self.interlock_closed = True      # input pins, set by the owner, sampled by tick()
        self.estop_pressed = False
        self.laser_log: list[LaserEvent] = []
        self._shot_end = 0.0
        self._sweep: tuple[float, float, float, float, float] | None = None   # start, pan, tilt, rates
        self._latched = (FaultCode.NONE, '')
        self._last_frame = now
        self._last_tick = now
        self._interlock_seen, self._estop_seen = True, False
        self._seq = 0
        self._handlers: dict[str, tuple[int, Callable[[Frame, float], tuple[str, ...]]]] = {
            Command.HELLO: (1, self._hello), Command.HB: (0, self._nothing), Command.STATUS: (0, self._status),
            Command.ARM: (0, self._arm), Command.DISARM: (0, self._disarm), Command.AIM: (2, self._aim),
            Command.FIRE: (1, self._fire), Command.SWEEP: (3, self._sweep_fire), Command.STOP: (0, self._stop),
        }

    # --- frames in ---------------------------------------------------------------------------
    def receive(self, frame: Frame, now: float) -> list[Frame]:
        """Handle one intact frame at `now`: the FAULTs of bringing the model to `now`, then one ACK or NAK."""
        faults = self.tick(now)       # a frame arriving after the watchdog expired is too late to stop it
        self._last_frame = now        # any intact frame proves the host alive, refused or not
        return faults + [self._answer(frame, now)]

    def _answer(self, frame: Frame, now: float) -> Frame:
        if frame.command not in self._handlers:
            return self._nak(frame.seq, NakReason.UNKNOWN_COMMAND, f'unknown command {frame.command}')
        arg_count, handler = self._handlers[frame.command]
        if len(frame.args) != arg_count:
            return self._nak(frame.seq, NakReason.BAD_ARGUMENTS,
                             f'{frame.command} takes {arg_count} arguments (got {len(frame.args)})')
        try:
            fields = handler(frame, now)
        except FrameError as error:
            return self._nak(frame.seq, error.reason, str(error))
        except _Refused as refusal:
            return self._nak(frame.seq, refusal.reason, str(refusal))
        return self._frame(Command.ACK, str(frame.seq), *fields)

    def reject(self, error: FrameError) -> list[Frame]:
        """A frame that failed to decode: NAK it if its seq could be read, else drop it silently."""
        return [] if error.seq is None else [self._nak(error.seq, error.reason, str(error))]

    # --- time and inputs ---------------------------------------------------------------------
    def tick(self, now: float) -> list[Frame]:
        """Advance to `now`; returns spontaneous FAULT frames."""
        step = self.limits.slew_rate_rad_s * max(0.0, now - self._last_tick)
        self._last_tick = now
        if self._sweep is not None:
            # From the start, not step by step: the angles stay what the rates say, whatever the ticks.
            start, pan, tilt, pan_rate, tilt_rate = self._sweep
            elapsed = now - start
            self.pan = _clamp(pan + pan_rate * elapsed, self.limits.pan_limits)
            self.tilt = _clamp(tilt + tilt_rate * elapsed, self.limits.tilt_limits)
            self.target = (self.pan, self.tilt)
        self.pan = _approach(self.pan, self.target[0], step)
        self.tilt = _approach(self.tilt, self.target[1], step)
        if self.laser_on and now >= self._shot_end:
            self._laser_off(now, 'duration')
        faults = []
        if self.estop_pressed and not self._estop_seen:
            faults.append(self._trip(now, 'estop', FaultCode.ESTOP, 'e-stop pressed'))
        if not self.interlock_closed and self._interlock_seen:
            faults.append(self._trip(now, 'interlock', FaultCode.INTERLOCK_OPEN, 'interlock opened'))
        self._estop_seen, self._interlock_seen = self.estop_pressed, self.interlock_closed
        silent = now - self._last_frame
        if self.armed and silent > self.limits.heartbeat_timeout_s:
            faults.append(self._trip(now, 'watchdog', FaultCode.HEARTBEAT_TIMEOUT,
                                     f'heartbeat timeout: no frame for {silent:.3f} s'))
        return faults

    def power_off(self, now: float) -> None:
        """The unit loses power: laser off."""
        self._laser_off(now, 'shutdown')
        self.armed = False

    @property
    def moving(self) -> bool:
        return max(abs(self.target[0] - self.pan), abs(self.target[1] - self.tilt)) > SETTLE_TOLERANCE_RAD

    @property
    def fault(self) -> tuple[FaultCode, str]:
        """The fault STATUS reports: a present e-stop or open interlock, else the latched one."""
        if self.estop_pressed:
            return FaultCode.ESTOP, 'e-stop pressed'
        if not self.interlock_closed:
            return FaultCode.INTERLOCK_OPEN, 'interlock open'
        return self._latched

    # --- commands ----------------------------------------------------------------------------
    def _hello(self, frame: Frame, now: float) -> tuple[str, ...]:
        version = parse_int(frame.args[0], 'protocol_version', 0, 65535)
        if version != PROTOCOL_VERSION:
            raise _Refused(NakReason.VERSION, f'device speaks protocol {PROTOCOL_VERSION} only (asked for {version})')
        lim = self.limits
        return (str(PROTOCOL_VERSION), self.firmware, str(round(lim.max_on_time_s * 1000)),
                str(round(lim.heartbeat_timeout_s * 1000)), *map(format_real, lim.pan_limits),
                *map(format_real, lim.tilt_limits), format_real(lim.slew_rate_rad_s))

    def _nothing(self, frame: Frame, now: float) -> tuple[str, ...]:
        return ()

    def _status(self, frame: Frame, now: float) -> tuple[str, ...]:
        code, text = self.fault
        return (*map(format_flag, (self.armed, self.laser_on, self.moving, self.interlock_closed,
                                   self.estop_pressed)),
                format_real(self.pan), format_real(self.tilt), str(int(code)), text_arg(text))

    def _arm(self, frame: Frame, now: float) -> tuple[str, ...]:
        self._require_safe_inputs()
        self.armed = True
        self._latched = (FaultCode.NONE, '')      # arming acknowledges the last fault
        return ()

    def _disarm(self, frame: Frame, now: float) -> tuple[str, ...]:
        self._laser_off(now, 'disarm')
        self.armed = False
        return ()

    def _aim(self, frame: Frame, now: float) -> tuple[str, ...]:
        pan, tilt = parse_real(frame.args[0], 'pan_rad'), parse_real(frame.args[1], 'tilt_rad')
        for name, value, (low, high) in (('pan', pan, self.limits.pan_limits), ('tilt', tilt, self.limits.tilt_limits)):
            if not low <= value <= high:
                raise _Refused(NakReason.OUT_OF_RANGE, f'{name} {value:.4f} rad outside {low:.4f}..{high:.4f}')
        self._laser_off(now, 'aim')    # a new aim ends the shot: the beam moves only as a SWEEP moves it
        self.target = (pan, tilt)
        travel = max(abs(pan - self.pan), abs(tilt - self.tilt))
        return (str(math.ceil(travel / self.limits.slew_rate_rad_s * 1000)),)

    def _fire(self, frame: Frame, now: float) -> tuple[str, ...]:
        granted_ms = self._granted_ms(frame)
        self._require_can_fire()
        self._beam_on(now, granted_ms)
        return (str(granted_ms),)

    def _sweep_fire(self, frame: Frame, now: float) -> tuple[str, ...]:
        granted_ms = self._granted_ms(frame)
        rates = parse_real(frame.args[1], 'pan_rate'), parse_real(frame.args[2], 'tilt_rate')
        lim = self.limits
        for name, rate, start, (low, high) in (('pan', rates[0], self.target[0], lim.pan_limits),
                                               ('tilt', rates[1], self.target[1], lim.tilt_limits)):
            if abs(rate) > lim.slew_rate_rad_s:
                raise _Refused(NakReason.OUT_OF_RANGE,
                               f'{name}_rate {rate:.4f} rad/s beyond the slew rate {lim.slew_rate_rad_s:.4f}')
            end = start + rate * granted_ms / 1000
            if not low <= end <= high:
                raise _Refused(NakReason.OUT_OF_RANGE,
                               f'sweep ends at {name} {end:.4f} rad outside {low:.4f}..{high:.4f}')
        self._require_can_fire()
        self._beam_on(now, granted_ms, rates)
        return (str(granted_ms),)

    def _granted_ms(self, frame: Frame) -> int:
        """A shot's on-time: the requested duration (its first argument) capped at the max on-time."""
        requested_ms = parse_int(frame.args[0], 'duration_ms', 1, MAX_FIRE_MS)
        return min(requested_ms, round(self.limits.max_on_time_s * 1000))

    def _require_can_fire(self) -> None:
        self._require_safe_inputs()
        if not self.armed:
            raise _Refused(NakReason.NOT_ARMED, 'not armed')
        if self.moving:
            raise _Refused(NakReason.MOVING, f'axes moving: at pan {self.pan:.3f} tilt {self.tilt:.3f} rad')
        if self.laser_on:
            raise _Refused(NakReason.FIRING, 'a shot is on; STOP it first')

    def _beam_on(self, now: float, granted_ms: int, rates: tuple[float, float] = (0.0, 0.0)) -> None:
        self.laser_on = True
        self._shot_end = now + granted_ms / 1000
        if any(rates):
            self._sweep = (now, self.pan, self.tilt, *rates)
        self.laser_log.append(LaserEvent(now, True, self.pan, self.tilt, '', *rates))

    def _stop(self, frame: Frame, now: float) -> tuple[str, ...]:
        self._laser_off(now, 'stop')
        return ()

    # --- helpers -----------------------------------------------------------------------------
    def _require_safe_inputs(self) -> None:
        if self.estop_pressed:
            raise _Refused(NakReason.ESTOP, 'e-stop pressed')
        if not self.interlock_closed:
            raise _Refused(NakReason.INTERLOCK_OPEN, 'interlock open')

    def _laser_off(self, now: float, reason: str) -> None:
        if self.laser_on:
            self.laser_on = False
            self._sweep = None     # the axes stop where the sweep has brought them
            self.laser_log.append(LaserEvent(now, False, self.pan, self.tilt, reason))

    def _trip(self, now: float, reason: str, code: FaultCode, text: str) -> Frame:
        self._laser_off(now, reason)
        self.armed = False
        self._latched = (code, text)
        return self._frame(Command.FAULT, str(int(code)), text_arg(text))

    def _nak(self, seq: int, reason: NakReason, text: str) -> Frame:
        return self._frame(Command.NAK, str(seq), str(int(reason)), text_arg(text))

    def _frame(self, command: str, *args: str) -> Frame:
        frame = Frame(self._seq, command, args)
        self._seq = (self._seq + 1) % 65536
        return frame


def _clamp(value: float, limits: tuple[float, float]) -> float:
    return min(max(value, limits[0]), limits[1])


def _approach(position: float, target: float, step: float) -> float:
    """One axis moved at most `step` towards `target`."""
    return target if abs(target - position) <= step else position + math.copysign(step, target - position)


class DeviceSimulator:
    """A DeviceModel on a pseudo-terminal, run by a background thread.

    `port` is the pty's slave path (None while disconnected), what pyserial opens; with `link`
    the simulator also keeps a symlink at that path pointing at the current pty, so a driver
    configured with the link path finds the device again after `reconnect()`.

    Line faults, each drawn from a seeded generator, per frame and in both directions:
    `drop_probability` loses a frame, `corrupt_probability` flips one bit of one of its bytes
    (the line end excepted). `latency_s` delays the handling of each received frame, and so
    its reply. These three attributes may be changed while the simulator runs. `tick_s` is the
    device's loop period.

    The interlock and e-stop act at once (they cut the laser as wiring would); the watchdog,
    shot ends and axis motion have the resolution of one tick.
    """

    def __init__(self, *, heartbeat_timeout_s: float = 0.5, max_on_time_s: float = 0.5, slew_rate_rad_s: float = 3.0,
                 pan_limits: tuple[float, float] = (-0.6, 0.6), tilt_limits: tuple[float, float] = (-0.6, 0.6),
                 latency_s: float = 0.0, drop_probability: float = 0.0, corrupt_probability: float = 0.0,
                 seed: int = 0, link: str | os.PathLike | None = None, tick_s: float = 0.002,
                 firmware: str = DEFAULT_FIRMWARE) -> None:
        for name, value in (('drop_probability', drop_probability), ('corrupt_probability', corrupt_probability)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f'{name} must be within [0, 1], got {value}')
        if not (latency_s >= 0 and tick_s > 0):
            raise ValueError(f'latency_s must be >= 0 and tick_s > 0, got {latency_s}, {tick_s}')
        self.limits = DeviceLimits(heartbeat_timeout_s, max_on_time_s, slew_rate_rad_s, tuple(pan_limits),
                                   tuple(tilt_limits))
        self.latency_s, self.tick_s = latency_s, tick_s
        self.drop_probability, self.corrupt_probability = drop_probability, corrupt_probability
        self.link = None if link is None else Path(link)
        if self.link is not None and os.path.lexists(self.link) and not self.link.is_symlink():
            raise ValueError(f'link {self.link} exists and is not a symlink; refusing to replace it')
        self._random = random.Random(seed)
        self._model = DeviceModel(self.limits, time.monotonic(), firmware)
        self._lock = threading.Lock()
        self._master: int | None = None
        self._slave: int | None = None        # held open so the master never sees a hang-up between host opens
        self._port: str | None = None
        self._decoder = LineDecoder(self._damage_inbound)
        self._inbox: deque[tuple[float, Frame | FrameError]] = deque()
        self._wake_r = self._wake_w = -1     # a pipe that interrupts the loop's wait, while it runs
        self._thread: threading.Thread | None = None
        self._running = False

    # --- life cycle --------------------------------------------------------------------------
    def start(self) -> DeviceSimulator:
        """Create the pty (and link) and start the device loop."""
        if self._thread is not None:
            raise RuntimeError('simulator already started')
        with self._lock:
            self._connect()
        self._wake_r, self._wake_w = os.pipe()
        self._running = True
        self._thread = threading.Thread(target=self._run, name='laser-device-sim', daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the loop, power the device off (laser off), remove the pty and the link."""
        if self._thread is not None:
            self._running = False
            self._wake()
            self._thread.join()
            self._thread = None
            os.close(self._wake_r)
            os.close(self._wake_w)
        with self._lock:
            self._model.power_off(time.monotonic())
            self._disconnect()

    def __enter__(self) -> DeviceSimulator:
        return self.start()

    def __exit__(self, *exc_info) -> None:
        self.stop()

    def disconnect(self) -> None:
        """Pull the cable: the pty closes (the host's reads and writes fail), the link goes.

        The device keeps running: if armed, its watchdog trips after the heartbeat timeout.
        """
        with self._lock:
            self._disconnect()
        self._wake()

    def reconnect(self) -> None:
        """Plug it back in: a new pty (a new `port`), the link re-pointed to it."""
        with self._lock:
            self._disconnect()
            self._connect()
        self._wake()

    def _wake(self) -> None:
        """Make the loop look at the current pty now rather than at the end of its wait."""
        if self._thread is not None:
            os.write(self._wake_w, b'x')

    @property
    def port(self) -> str | None:
        return self._port

    # --- inputs and observations -------------------------------------------------------------
    def set_interlock(self, closed: bool) -> None:
        self._set_input(interlock_closed=bool(closed))

    def press_estop(self) -> None:
        self._set_input(estop_pressed=True)

    def release_estop(self) -> None:
        self._set_input(estop_pressed=False)

    @property
    def laser_on(self) -> bool:
        with self._lock:
            return self._model.laser_on

    @property
    def laser_log(self) -> list[LaserEvent]:
        """Every laser transition so far, oldest first, stamped with time.monotonic()."""
        with self._lock:
            return list(self._model.laser_log)

    @property
    def armed(self) -> bool:
        with self._lock:
            return self._model.armed

    def _set_input(self, **pins: bool) -> None:
        with self._lock:
            for name, value in pins.items():
                setattr(self._model, name, value)
            self._send(self._model.tick(time.monotonic()))

    # --- the device loop ---------------------------------------------------------------------
    def _run(self) -> None:
        while self._running:
            with self._lock:
                master = self._master
                due = self._inbox[0][0] - time.monotonic() if self._inbox else self.tick_s
            wait = max(0.0, min(self.tick_s, due))
            try:
                readable, _, _ = select.select([self._wake_r] + ([master] if master is not None else []), [], [], wait)
            except OSError:       # the pty was closed by disconnect() while we waited on it
                continue
            if self._wake_r in readable:
                os.read(self._wake_r, 64)
            with self._lock:
                now = time.monotonic()
                if master is not None and master in readable and master == self._master:
                    self._read(now)
                self._send(self._model.tick(now))
                while self._inbox and self._inbox[0][0] <= now:
                    self._handle(self._inbox.popleft()[1], now)

    def _read(self, now: float) -> None:
        try:
            chunk = os.read(self._master, 4096)
        except BlockingIOError:
            return
        for item in self._decoder.feed(chunk):
            self._inbox.append((now + self.latency_s, item))

    def _handle(self, item: Frame | FrameError, now: float) -> None:
        replies = self._model.receive(item, now) if isinstance(item, Frame) else self._model.reject(item)
        self._send(replies)

    def _send(self, frames: Sequence[Frame]) -> None:
        for frame in frames:
            data = self._damage(encode(frame))
            if data is None or self._master is None:
                continue
            try:
                os.write(self._master, data)
            except BlockingIOError:
                pass      # nobody reads the port and its buffer is full: a UART loses bytes too

    def _damage_inbound(self, line: bytes) -> bytes | None:
        return self._damage(line + b'\n')

    def _damage(self, data: bytes) -> bytes | None:
        """`data` (one frame with its line end) lost (None), with one bit flipped, or unchanged."""
        if self.drop_probability and self._random.random() < self.drop_probability:
            return None
        if self.corrupt_probability and self._random.random() < self.corrupt_probability:
            damaged = bytearray(data)
            damaged[self._random.randrange(len(data) - 1)] ^= 1 << self._random.randrange(8)
            return bytes(damaged)
        return data

    # --- the pty -----------------------------------------------------------------------------
    def _connect(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)           # no echo, no line editing, no CR/LF translation
        os.set_blocking(self._master, False)
        self._port = os.ttyname(self._slave)
        self._decoder = LineDecoder(self._damage_inbound)
        self._inbox.clear()
        if self.link is not None:
            temporary = self.link.with_name(self.link.name + '.new')
            temporary.unlink(missing_ok=True)
            temporary.symlink_to(self._port)
            temporary.replace(self.link)  # atomic: a reader sees the old or the new target, never none

    def _disconnect(self) -> None:
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = self._port = None
        if self.link is not None:
            self.link.unlink(missing_ok=True)


# --- the beam on ROS -----------------------------------------------------------------------------

BEAM_HISTORY_DEPTH = 1000   # transitions kept for a late subscriber: every shot of a field trial
BEAM_ACK_TIMEOUT_S = 1.0    # how long closing waits for subscribers to acknowledge the last transitions


class BeamPublisher:
    """The unit's laser transitions as weed_msgs/LaserBeam on `topic`, from an rclpy node of its own.

    Reliable and transient-local with a deep history, so a subscriber that comes late (a recorder
    started after the first shot) still gets every transition; stamps are on the ROS system clock.
    rclpy and weed_msgs are imported only here: the rest of laser_driver runs without ROS.
    """

    def __init__(self, topic: str, frame_id: str = 'laser_link', ros_args: Sequence[str] | None = None) -> None:
        import rclpy
        from rclpy.exceptions import NameValidationException
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions

        from weed_msgs.msg import LaserBeam

        # The events are stamped with time.monotonic(), which steps of the system clock (NTP) never move.
        # One offset, taken once, puts them on the system clock the other nodes stamp with and keeps the
        # time between two transitions what the device timed, whatever the system clock does meanwhile.
        self._offset_ns = time.time_ns() - time.monotonic_ns()
        self._message = LaserBeam
        self.frame_id = frame_id
        self._context = rclpy.Context()
        # No rclpy signal handlers: the owner of the process handles SIGINT and SIGTERM, and publishes the
        # last transitions before it closes this.
        rclpy.init(args=None if ros_args is None else list(ros_args), context=self._context,
                   signal_handler_options=SignalHandlerOptions.NO)
        try:
            self._node = rclpy.create_node('laser_device_sim', context=self._context)
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=BEAM_HISTORY_DEPTH,
                             reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
            self._publisher = self._node.create_publisher(LaserBeam, topic, qos)
        except NameValidationException as exc:
            self._context.try_shutdown()
            raise ValueError(f'beam topic: {exc}') from None
        except BaseException:
            self._context.try_shutdown()
            raise

    def publish(self, events: Sequence[LaserEvent]) -> None:
        """One LaserBeam per event, in order."""
        for event in events:
            message = self._message(on=event.on, pan=event.pan, tilt=event.tilt, reason=event.reason,
                                    pan_rate=event.pan_rate, tilt_rate=event.tilt_rate)
            message.header.frame_id = self.frame_id
            stamp_ns = round(event.stamp * 1e9) + self._offset_ns
            message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
            self._publisher.publish(message)

    def close(self) -> None:
        """Let the matched subscribers acknowledge what was published (up to a timeout), then leave."""
        from rclpy.duration import Duration

        self._publisher.wait_for_all_acked(Duration(seconds=BEAM_ACK_TIMEOUT_S))
        self._node.destroy_node()
        self._context.try_shutdown()


# --- the command-line simulator ------------------------------------------------------------------

def _parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog='laser-device-sim',
        description='A simulated laser unit on a pseudo-terminal. Prints "laser-device-sim: ready on PATH", then '
                    'each laser transition ("laser on t=... pan=... tilt=..." with " pan_rate=... tilt_rate=..." for a '
                    'sweep / "laser off t=... pan=... tilt=... reason=..."; t is time.monotonic(), the machine-wide '
                    "CLOCK_MONOTONIC; pan and tilt the axes' angles in rad). With --beam-topic it is also a ROS node "
                    '(laser_device_sim) publishing each '
                    'transition as weed_msgs/LaserBeam on that topic (reliable, transient-local, the last '
                    f'{BEAM_HISTORY_DEPTH}), stamped on the system clock. SIGUSR1 pulls the cable (the pty and '
                    'the link go; the unit keeps running, its watchdog too), SIGUSR2 plugs it back in (a new '
                    'pty behind the same link); each prints a line ("unplugged t=...", "plugged in t=..."). '
                    'Runs until SIGINT or SIGTERM.')
    parser.add_argument('--link', required=True, help='symlink to create, pointing at the pty (the driver opens this)')
    parser.add_argument('--heartbeat-timeout', type=float, default=0.5, metavar='S', help='watchdog timeout (s)')
    parser.add_argument('--max-on-time', type=float, default=0.5, metavar='S', help='longest shot (s)')
    parser.add_argument('--slew-rate', type=float, default=3.0, metavar='RAD_S', help='axis speed (rad/s)')
    parser.add_argument('--pan-limits', type=float, nargs=2, default=(-0.6, 0.6), metavar=('MIN', 'MAX'))
    parser.add_argument('--tilt-limits', type=float, nargs=2, default=(-0.6, 0.6), metavar=('MIN', 'MAX'))
    parser.add_argument('--latency', type=float, default=0.0, metavar='S', help='delay before each frame is handled')
    parser.add_argument('--drop', type=float, default=0.0, metavar='P', help='probability a frame is lost')
    parser.add_argument('--corrupt', type=float, default=0.0, metavar='P', help='probability a frame is damaged')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--beam-topic', metavar='TOPIC', help='publish each laser transition on this topic '
                                                              '(weed_msgs/LaserBeam)')
    parser.add_argument('--frame-id', default='laser_link', help='header.frame_id of the LaserBeam messages')
    return parser.parse_args(argv)


def _print_event(event: LaserEvent) -> None:
    angles = f'pan={event.pan:.6f} tilt={event.tilt:.6f}'
    if event.on:
        sweeping = event.pan_rate or event.tilt_rate
        rates = f' pan_rate={event.pan_rate:.6f} tilt_rate={event.tilt_rate:.6f}' if sweeping else ''
        print(f'laser on t={event.stamp:.6f} {angles}{rates}', flush=True)
    else:
        print(f'laser off t={event.stamp:.6f} {angles} reason={event.reason}', flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    from weed_common.node_main import split_ros_args

    # Started by the graph runner, it gets ROS arguments too: with --beam-topic they are its node's,
    # without it is no ROS node and ignores them.
    own_args, ros_args = split_ros_args(sys.argv if argv is None else [sys.argv[0], *argv])
    args = _parse_args(own_args)
    beam: BeamPublisher | None = None
    try:
        simulator = DeviceSimulator(
            heartbeat_timeout_s=args.heartbeat_timeout, max_on_time_s=args.max_on_time,
            slew_rate_rad_s=args.slew_rate, pan_limits=tuple(args.pan_limits), tilt_limits=tuple(args.tilt_limits),
            latency_s=args.latency, drop_probability=args.drop, corrupt_probability=args.corrupt, seed=args.seed,
            link=args.link)
        # The port first: a driver started beside it opens it as soon as its own imports are done, and
        # rclpy's start-up here would make the link come too late for it.
        simulator.start()
    except (ValueError, OSError) as exc:
        print(f'laser-device-sim: {exc}', file=sys.stderr)
        return 2
    try:
        if args.beam_topic is not None:
            beam = BeamPublisher(args.beam_topic, args.frame_id, ros_args)
    except (ValueError, RuntimeError) as exc:     # RuntimeError: rcl refused the ROS arguments
        simulator.stop()
        print(f'laser-device-sim: {exc}', file=sys.stderr)
        return 2

    def report(events: Sequence[LaserEvent]) -> None:
        for event in events:
            _print_event(event)
        if beam is not None:
            beam.publish(events)

    stopping = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stopping.set())
    # The cable, for fault tests of a whole graph. Carried out by the loop below, not in the handler: a
    # handler runs in this thread, which may be holding the simulator's lock at that moment.
    cable: deque[bool] = deque()      # False: unplug, True: plug back in
    signal.signal(signal.SIGUSR1, lambda *_: cable.append(False))
    signal.signal(signal.SIGUSR2, lambda *_: cable.append(True))
    print(f'laser-device-sim: ready on {args.link}', flush=True)
    reported = 0
    try:
        # Transitions carry their own stamps; polling only delays the reports, not the times.
        while not stopping.wait(0.005):
            while cable:
                if cable.popleft():
                    simulator.reconnect()
                    print(f'laser-device-sim: plugged in t={time.monotonic():.6f} on {simulator.port}', flush=True)
                else:
                    simulator.disconnect()
                    print(f'laser-device-sim: unplugged t={time.monotonic():.6f}', flush=True)
            log = simulator.laser_log
            report(log[reported:])
            reported = len(log)
    finally:
        simulator.stop()
        report(simulator.laser_log[reported:])
        if beam is not None:
            beam.close()
    return 0


if __name__ == '__main__':
    sys.exit(main())
