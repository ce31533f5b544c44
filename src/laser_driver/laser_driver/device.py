"""Host-side client of the laser unit (doc/PROTOCOL.md) over a serial port (pyserial).

Each request is one frame with a fresh seq; the client waits for the ACK or NAK carrying
that seq and ignores replies to earlier requests that arrive late. A request unanswered
within `timeout_s` is sent again, with the same seq, up to `retries` times, but only if it
is idempotent (HB, STATUS, STOP, DISARM, AIM): FIRE, SWEEP, ARM and HELLO are sent once, so a
lost reply can never make a second shot. After a DeviceTimeout on FIRE the shot's state
is unknown; send STOP (idempotent) to be sure.

Errors: DeviceRefused (a NAK: the device did not act), DeviceTimeout (no reply),
LinkLost (the port vanished or failed; the client is then closed and must be re-opened),
DeviceProtocolError (a reply the client cannot read). All are DeviceError.

FAULT frames the device sends on its own are collected as they arrive and handed out by
`pending_faults()`. All methods are thread-safe: one request at a time holds a lock.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace
import math
import select
import threading
import time
from typing import NamedTuple

import serial

from laser_driver.protocol import (Command, encode, format_real, Frame, FrameError, LineDecoder, NakReason, parse_flag,
                                   parse_int, parse_real, PROTOCOL_VERSION, SEQ_MODULUS)

IDEMPOTENT = frozenset({Command.HB, Command.STATUS, Command.STOP, Command.DISARM, Command.AIM})
# A NAK for these reasons means the frame was damaged in transit, so a retry is worth it.
_TRANSMISSION_ERRORS = frozenset({NakReason.CHECKSUM, NakReason.SYNTAX})


class DeviceError(Exception):
    """Any failure talking to the laser unit."""


class DeviceRefused(DeviceError):
    """The device answered NAK: it did not carry out the request. `code` is a NakReason value."""

    def __init__(self, code: int, text: str, command: str = '') -> None:
        try:
            name = NakReason(code).name
        except ValueError:        # a newer device's reason this driver does not know
            name = str(code)
        super().__init__(f'{command} refused ({name}): {text}' if command else f'refused ({name}): {text}')
        self.code = code
        self.text = text


class DeviceTimeout(DeviceError):
    """No reply within the timeout (after the retries an idempotent request gets)."""


class LinkLost(DeviceError):
    """The serial port is gone or failing (unplugged, removed, I/O error), or was never opened."""


class DeviceProtocolError(DeviceError):
    """The device's reply does not follow the protocol (wrong field count or format, other version)."""


@dataclass(frozen=True)
class DeviceInfo:
    """The device's HELLO reply."""

    protocol_version: int
    firmware: str
    max_on_time_s: float                   # longest shot the device allows
    heartbeat_timeout_s: float             # silence after which the device disarms
    pan_limits: tuple[float, float]        # rad, (min, max)
    tilt_limits: tuple[float, float]       # rad, (min, max)
    slew_rate_rad_s: float                 # axis speed

    @classmethod
    def from_fields(cls, fields: tuple[str, ...]) -> DeviceInfo:
        version, firmware, on_ms, hb_ms, pan_lo, pan_hi, tilt_lo, tilt_hi, slew = fields
        reals = [parse_real(text, name) for text, name in ((pan_lo, 'pan_min'), (pan_hi, 'pan_max'),
                                                           (tilt_lo, 'tilt_min'), (tilt_hi, 'tilt_max'),
                                                           (slew, 'slew_rate'))]
        return cls(parse_int(version, 'protocol_version', 0, 65535), firmware,
                   parse_int(on_ms, 'max_on_time_ms', 1, 65535) / 1000,
                   parse_int(hb_ms, 'heartbeat_timeout_ms', 1, 65535) / 1000,
                   (reals[0], reals[1]), (reals[2], reals[3]), reals[4])


@dataclass(frozen=True)
class DeviceStatus:
    """The device's STATUS reply. `pan`, `tilt`: where the axes are now (rad), not their target."""

    armed: bool
    firing: bool
    moving: bool
    interlock_closed: bool
    estop: bool
    pan: float
    tilt: float
    fault_code: int          # a FaultCode (= weed_msgs/LaserState FAULT_*), 0 when healthy
    fault_text: str

    @classmethod
    def from_fields(cls, fields: tuple[str, ...]) -> DeviceStatus:
        armed, firing, moving, interlock, estop, pan, tilt, code, text = fields
        return cls(parse_flag(armed, 'armed'), parse_flag(firing, 'firing'), parse_flag(moving, 'moving'),
                   parse_flag(interlock, 'interlock_closed'), parse_flag(estop, 'estop'),
                   parse_real(pan, 'pan'), parse_real(tilt, 'tilt'), parse_int(code, 'fault_code', 0, 65535), text)


class DeviceFault(NamedTuple):
    """A FAULT frame the device sent on its own."""

    code: int                # a FaultCode
    text: str


@dataclass(frozen=True)
class LinkStats:
    """Counters since the client was made, for diagnostics."""

    requests: int = 0
    retries: int = 0               # re-sent idempotent requests
    timeouts: int = 0              # requests that ended in DeviceTimeout
    refusals: int = 0              # requests that ended in DeviceRefused
    rejected_frames: int = 0       # received bytes that were no valid frame (damage, noise)
    stale_replies: int = 0         # replies to no request in flight (late, or to a damaged seq)


def _duration_ms(duration_s: float) -> str:
    """A shot's duration as FIRE and SWEEP take it: whole milliseconds, 1..65535."""
    duration_ms = round(duration_s * 1000) if math.isfinite(duration_s) else 0
    if not 1 <= duration_ms <= 65535:
        raise ValueError(f'duration_s must be within [0.001, 65.535] s, got {duration_s!r}')
    return str(duration_ms)


def _milliseconds(fields: tuple[str, ...], name: str) -> float:
    """The one field of an ACK that carries a time in ms, in seconds."""
    (text,) = fields
    return parse_int(text, name, 0, 10**9) / 1000


class LaserDevice:
    """The laser unit on serial `port` (a path; a symlink such as /dev/serial/by-id/... works).

    `timeout_s` is the wait for each reply (s), `retries` how often an unanswered idempotent
    request is re-sent. The port is opened exclusively (no second driver on the same unit).
    """

    def __init__(self, port: str, *, baudrate: int = 115200, timeout_s: float = 0.2, retries: int = 2) -> None:
        if not port:
            raise ValueError('port must name a serial device, got an empty string')
        if not (isinstance(baudrate, int) and baudrate > 0):
            raise ValueError(f'baudrate must be a positive integer, got {baudrate!r}')
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f'timeout_s must be a positive number of seconds, got {timeout_s!r}')
        if not (isinstance(retries, int) and retries >= 0):
            raise ValueError(f'retries must be a non-negative integer, got {retries!r}')
        self.port, self.baudrate, self.timeout_s, self.retries = port, baudrate, timeout_s, retries
        self.info: DeviceInfo | None = None          # set by handshake()
        self._lock = threading.Lock()
        self._serial: serial.Serial | None = None
        self._decoder = LineDecoder()
        self._received: deque[Frame | FrameError] = deque()    # decoded, not yet looked at
        self._faults: list[DeviceFault] = []
        self._seq = 0
        self._stats = LinkStats()

    # --- the port ----------------------------------------------------------------------------
    def open(self) -> None:  # noqa: A003 (pyserial's name for it, beside close())
        """Open the port (no-op if open) and drop whatever was waiting in it. Raises LinkLost."""
        with self._lock:
            if self._serial is not None:
                return
            try:
                port = serial.Serial(self.port, self.baudrate, timeout=0, write_timeout=self.timeout_s,
                                     exclusive=True)
                port.reset_input_buffer()
            except (serial.SerialException, OSError) as exc:
                raise LinkLost(f'cannot open {self.port}: {exc}') from None
            self._serial = port
            self._decoder = LineDecoder()
            self._received.clear()

    def close(self) -> None:
        """Close the port (no-op if closed). Collected faults are kept."""
        with self._lock:
            self._close()

    @property
    def is_open(self) -> bool:
        return self._serial is not None

    @property
    def stats(self) -> LinkStats:
        return self._stats

    def __enter__(self) -> LaserDevice:
        self.open()
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    # --- requests ----------------------------------------------------------------------------
    def handshake(self) -> DeviceInfo:
        """HELLO: check the protocol version and read the device's limits (also kept as `info`)."""
        fields = self._request(Command.HELLO, str(PROTOCOL_VERSION))
        info = self._parse(DeviceInfo.from_fields, fields, Command.HELLO)
        if info.protocol_version != PROTOCOL_VERSION:
            raise DeviceProtocolError(f'device on {self.port} answered HELLO with protocol {info.protocol_version}, '
                                      f'this driver speaks {PROTOCOL_VERSION}')
        self.info = info
        return info

    def heartbeat(self) -> None:
        """HB: keeps the device's watchdog from disarming it (every valid frame does, in fact)."""
        self._request(Command.HB)

    def status(self) -> DeviceStatus:
        """STATUS: the device's state now (flags, where the axes are, the fault it reports)."""
        return self._parse(DeviceStatus.from_fields, self._request(Command.STATUS), Command.STATUS)

    def arm(self) -> None:
        """ARM: allow firing; refused (DeviceRefused) while the interlock is open or the e-stop pressed."""
        self._request(Command.ARM)

    def disarm(self) -> None:
        """DISARM: laser off and no firing until armed again."""
        self._request(Command.DISARM)

    def aim(self, pan: float, tilt: float) -> float:
        """AIM the axes at (pan, tilt) rad; returns the device's estimate of the time to settle (s).

        A shot in progress ends. Refused (OUT_OF_RANGE) beyond the device's limits.
        """
        for name, value in (('pan', pan), ('tilt', tilt)):
            if not math.isfinite(value):
                raise ValueError(f'{name} must be a finite angle in radians, got {value!r}')
        fields = self._request(Command.AIM, format_real(pan), format_real(tilt))
        return self._parse(lambda f: _milliseconds(f, 'settle_ms'), fields, Command.AIM)

    def fire(self, duration_s: float) -> float:
        """FIRE for `duration_s` (rounded to whole ms, at least 1 ms); returns the on-time granted (s).

        The device caps the duration at its max on-time, and refuses (DeviceRefused) unless
        armed, the interlock closed, no e-stop, the axes settled and no shot on. Never re-sent.
        """
        fields = self._request(Command.FIRE, _duration_ms(duration_s))
        return self._parse(lambda f: _milliseconds(f, 'granted_ms'), fields, Command.FIRE)

    def sweep(self, duration_s: float, pan_rate: float, tilt_rate: float) -> float:
        """SWEEP: fire for `duration_s` while the axes move at (pan_rate, tilt_rate) rad/s; the on-time granted (s).

        As FIRE, and also refused (OUT_OF_RANGE) for a rate beyond the slew rate or a sweep that would
        end beyond the axis limits; a device without SWEEP refuses it as UNKNOWN_COMMAND. Never re-sent.
        """
        for name, value in (('pan_rate', pan_rate), ('tilt_rate', tilt_rate)):
            if not math.isfinite(value):
                raise ValueError(f'{name} must be a finite rate in rad/s, got {value!r}')
        fields = self._request(Command.SWEEP, _duration_ms(duration_s), format_real(pan_rate), format_real(tilt_rate))
        return self._parse(lambda f: _milliseconds(f, 'granted_ms'), fields, Command.SWEEP)

    def stop(self) -> None:
        """STOP: laser off now (stays armed)."""
        self._request(Command.STOP)

    def pending_faults(self) -> list[DeviceFault]:
        """The FAULT frames received since the last call, oldest first.

        Also reads what is waiting on the port, so it notices a vanished port (LinkLost) too.
        """
        with self._lock:
            if self._serial is not None:
                self._read(timeout_s=0.0)
                self._take_reply(None)
            faults, self._faults = self._faults, []
            return faults

    # --- internals (called with the lock held) -----------------------------------------------
    def _request(self, command: Command, *args: str) -> tuple[str, ...]:
        """Send one request, wait for its reply; the ACK's fields after the acked seq."""
        with self._lock:
            if self._serial is None:
                raise LinkLost(f'{self.port} is not open')
            seq, self._seq = self._seq, (self._seq + 1) % SEQ_MODULUS
            data = encode(Frame(seq, command, args))
            attempts = 1 + (self.retries if command in IDEMPOTENT else 0)
            self._count(requests=1)
            refusal: DeviceRefused | None = None
            for attempt in range(attempts):
                if attempt:
                    self._count(retries=1)
                self._write(data)
                reply = self._await_reply(seq)
                if reply is None:
                    refusal = None
                    continue
                if reply.command == Command.ACK:
                    return reply.args[1:]
                refusal = self._refusal(reply, command)
                if refusal.code not in _TRANSMISSION_ERRORS:
                    break
            if refusal is not None:
                self._count(refusals=1)
                raise refusal
            self._count(timeouts=1)
            raise DeviceTimeout(f'{command} (seq {seq}) to {self.port}: no reply within {self.timeout_s:g} s'
                                f'{f" in {attempts} attempts" if attempts > 1 else ""}')

    def _await_reply(self, seq: int) -> Frame | None:
        deadline = time.monotonic() + self.timeout_s
        while True:
            reply = self._take_reply(seq)
            if reply is not None:
                return reply
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._read(remaining)

    def _take_reply(self, seq: int | None) -> Frame | None:
        """Sort the received frames: faults collected, noise and stale replies counted; the reply to `seq`."""
        while self._received:
            item = self._received.popleft()
            if isinstance(item, FrameError):
                self._count(rejected_frames=1)
            elif item.command == Command.FAULT and len(item.args) == 2 and item.args[0].isdigit():
                self._faults.append(DeviceFault(int(item.args[0]), item.args[1]))
            elif (seq is not None and item.command in (Command.ACK, Command.NAK) and item.args
                  and item.args[0] == str(seq)):
                return item
            else:
                self._count(stale_replies=1)
        return None

    def _read(self, timeout_s: float) -> None:
        """Wait up to `timeout_s` for bytes and decode what came. LinkLost on a port error or hang-up."""
        try:
            ready, _, _ = select.select([self._serial.fileno()], [], [], timeout_s)
            if ready:
                chunk = self._serial.read(max(1, self._serial.in_waiting))
                self._received.extend(self._decoder.feed(chunk))
        except (serial.SerialException, OSError, ValueError) as exc:     # ValueError: select on a closed fd
            self._lost(exc)

    def _write(self, data: bytes) -> None:
        try:
            self._serial.write(data)
        except (serial.SerialException, OSError) as exc:
            self._lost(exc)

    def _lost(self, exc: Exception) -> None:
        self._close()
        raise LinkLost(f'serial link to {self.port} lost: {exc}') from None

    def _close(self) -> None:
        if self._serial is not None:
            try:
                self._serial.close()
            except (serial.SerialException, OSError):
                pass      # closing a port whose device has vanished may fail; it is closed either way
            self._serial = None

    def _refusal(self, reply: Frame, command: Command) -> DeviceRefused:
        if len(reply.args) != 3 or not reply.args[1].isdigit():
            raise DeviceProtocolError(f'malformed NAK to {command}: {reply.args}')
        return DeviceRefused(int(reply.args[1]), reply.args[2], command)

    def _parse(self, parse, fields: tuple[str, ...], command: Command):
        """Apply a reply parser; any mismatch becomes DeviceProtocolError naming the command."""
        try:
            return parse(fields)
        except (FrameError, ValueError, TypeError) as exc:
            raise DeviceProtocolError(f'unreadable ACK to {command} from {self.port}: {fields} ({exc})') from None

    def _count(self, **increments: int) -> None:
        self._stats = replace(self._stats, **{k: getattr(self._stats, k) + v for k, v in increments.items()})
