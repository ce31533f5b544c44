r"""The laser unit's serial line protocol: frames, checksums, argument formats, a streaming decoder.

A frame is one ASCII line (doc/PROTOCOL.md is the full specification):

    $<seq>,<CMD>[,<arg>...]*<CRC>\n

`seq` is a decimal 0..65535 chosen by the sender, CMD 1..8 upper-case letters, each argument
printable ASCII without `$`, `*` and `,` (it may be empty), and CRC the CRC-16/CCITT-FALSE of
the bytes between `$` and `*` as exactly 4 upper-case hex digits. A frame is at most
MAX_FRAME_LENGTH bytes including `$` and the line end; a `\r` before the `\n` is tolerated.

This module knows no device state: `device.py` (host) and `simulator.py` (device) build on it.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import enum
import re

PROTOCOL_VERSION = 1
MAX_FRAME_LENGTH = 128          # bytes, from '$' to '\n' inclusive
MAX_TEXT_LENGTH = 64            # characters of a free-text argument (fault and refusal texts)
SEQ_MODULUS = 65536

_COMMAND = re.compile(r'[A-Z]{1,8}')
_SEQ = re.compile(r'0|[1-9][0-9]{0,4}')
_CRC = re.compile(rb'[0-9A-F]{4}')
_ARG_FORBIDDEN = re.compile(r'[^\x20-\x7e]|[$*,]')
_INTEGER = re.compile(r'-?(0|[1-9][0-9]{0,8})')
_REAL = re.compile(r'-?(0|[1-9][0-9]{0,8})(\.[0-9]{1,9})?')


class Command(enum.StrEnum):
    """Frame commands. Host -> device first, then device -> host."""

    HELLO = 'HELLO'      # <protocol_version>
    HB = 'HB'            # heartbeat
    STATUS = 'STATUS'
    ARM = 'ARM'
    DISARM = 'DISARM'
    AIM = 'AIM'          # <pan_rad> <tilt_rad>
    FIRE = 'FIRE'        # <duration_ms>
    SWEEP = 'SWEEP'      # <duration_ms> <pan_rate_rad_s> <tilt_rate_rad_s>: fire while the axes move
    STOP = 'STOP'
    ACK = 'ACK'          # <acked_seq> [fields...]
    NAK = 'NAK'          # <refused_seq> <reason> <text>
    FAULT = 'FAULT'      # <fault_code> <text>


class NakReason(enum.IntEnum):
    """Why the device refused a frame (NAK). A refused frame has had no effect at all."""

    CHECKSUM = 1          # the CRC does not match: the frame was damaged on the line
    SYNTAX = 2            # not a well-formed frame (seq readable, the rest not)
    UNKNOWN_COMMAND = 3
    BAD_ARGUMENTS = 4     # wrong number or format of arguments
    VERSION = 5           # HELLO with a protocol version the device does not speak
    NOT_ARMED = 6
    MOVING = 7            # FIRE while the axes have not settled
    INTERLOCK_OPEN = 8
    ESTOP = 9
    OUT_OF_RANGE = 10     # AIM beyond the axis limits
    FIRING = 11           # FIRE while a shot is still on


class FaultCode(enum.IntEnum):
    """Device fault codes; the values equal weed_msgs/LaserState FAULT_* (a test checks it)."""

    NONE = 0
    LINK_LOST = 1
    HEARTBEAT_TIMEOUT = 2
    INTERLOCK_OPEN = 3
    ESTOP = 4
    PROTOCOL = 5
    ON_TIME_EXCEEDED = 6
    DEVICE = 7


class FrameError(ValueError):
    """A frame that cannot be accepted; the message says why.

    `reason` is the NAK reason a device answers with, `seq` the sequence number as read from
    the frame when it could be read (None: the frame is dropped without an answer). After a
    checksum failure `seq` is unverified; a host ignores a NAK for a seq it is not waiting for.
    """

    def __init__(self, message: str, reason: NakReason = NakReason.SYNTAX, seq: int | None = None) -> None:
        super().__init__(message)
        self.reason = reason
        self.seq = seq


@dataclass(frozen=True)
class Frame:
    """One frame. Construction validates every field, so any Frame can be encoded."""

    seq: int
    command: str
    args: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not (isinstance(self.seq, int) and 0 <= self.seq < SEQ_MODULUS):
            raise FrameError(f'seq must be an integer 0..{SEQ_MODULUS - 1}, got {self.seq!r}')
        if not (isinstance(self.command, str) and _COMMAND.fullmatch(self.command)):
            raise FrameError(f'command must be 1..8 upper-case letters, got {self.command!r}', seq=self.seq)
        object.__setattr__(self, 'args', tuple(self.args))
        for index, arg in enumerate(self.args):
            if not isinstance(arg, str) or _ARG_FORBIDDEN.search(arg):
                raise FrameError(f'argument {index + 1} of {self.command} must be printable ASCII without '
                                 f'"$", "*" or ",", got {arg!r}', NakReason.BAD_ARGUMENTS, self.seq)


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE: polynomial 0x1021, initial 0xFFFF, no reflection, no final XOR.

    Its check value: crc16(b'123456789') == 0x29B1.
    """
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def encode(frame: Frame) -> bytes:
    r"""The frame's bytes, '$' to '\n'. Raises FrameError if it exceeds MAX_FRAME_LENGTH."""
    body = ','.join((str(frame.seq), frame.command, *frame.args)).encode('ascii')
    data = b'$' + body + b'*' + f'{crc16(body):04X}'.encode('ascii') + b'\n'
    if len(data) > MAX_FRAME_LENGTH:
        raise FrameError(f'{frame.command} frame is {len(data)} bytes, longer than {MAX_FRAME_LENGTH}', seq=frame.seq)
    return data


def _leading_seq(body: bytes) -> int | None:
    """The seq field of an unverified body, if it is a well-formed seq."""
    head = body.split(b',', 1)[0]
    try:
        text = head.decode('ascii')
    except UnicodeDecodeError:
        return None
    return int(text) if _SEQ.fullmatch(text) and int(text) < SEQ_MODULUS else None


def decode(line: bytes) -> Frame:
    """Parse one line ('$' .. CRC, with or without the line end). Raises FrameError naming the problem.

    The checksum is checked before the fields are parsed, so a damaged frame is reported as
    CHECKSUM rather than by whatever the damage made of its fields.
    """
    line = line.removesuffix(b'\n').removesuffix(b'\r')
    if not line.startswith(b'$'):
        raise FrameError('frame does not start with "$"')
    star = line.rfind(b'*')
    if star < 0:
        raise FrameError('frame has no "*" before its checksum', seq=_leading_seq(line[1:]))
    body, crc_text = line[1:star], line[star + 1:]
    seq = _leading_seq(body)
    if not _CRC.fullmatch(crc_text):
        raise FrameError(f'checksum must be 4 upper-case hex digits, got {crc_text!r}', seq=seq)
    expected = crc16(body)
    if int(crc_text, 16) != expected:
        raise FrameError(f'bad checksum {crc_text.decode()} (content gives {expected:04X})', NakReason.CHECKSUM, seq)
    try:
        text = body.decode('ascii')
    except UnicodeDecodeError:
        raise FrameError('frame contains non-ASCII bytes', seq=seq) from None
    fields = text.split(',')
    if len(fields) < 2:
        raise FrameError('frame needs a seq and a command', seq=seq)
    if seq is None:
        raise FrameError(f'seq must be a decimal 0..{SEQ_MODULUS - 1} without leading zeros, got {fields[0]!r}')
    return Frame(seq, fields[1], tuple(fields[2:]))


class LineDecoder:
    r"""Turns a byte stream, in chunks of any size, into frames and errors, in order.

    A frame runs from '$' to '\n'. Bytes outside frames (line noise, a boot banner) come out
    as one FrameError per run, blank line ends excepted; a '$' inside a frame abandons the
    partial frame (an error) and starts a new one; a frame that grows beyond MAX_FRAME_LENGTH
    is an error and everything up to its line end is skipped. `line_filter`, if given, sees
    each complete raw frame line before it is decoded and may change it or return None to drop
    it (the simulator injects line damage this way).
    """

    def __init__(self, line_filter: Callable[[bytes], bytes | None] | None = None) -> None:
        self._line_filter = line_filter
        self._frame = bytearray()     # bytes of the frame being received, from its '$'
        self._in_frame = False
        self._skipping = False        # inside an overlong line, until its end
        self._garbage = 0             # non-blank bytes outside any frame, since the last frame or error

    def feed(self, chunk: bytes) -> list[Frame | FrameError]:
        """Consume `chunk`; return the frames and errors completed by it."""
        out: list[Frame | FrameError] = []
        for byte in chunk:
            if byte == 0x24:                      # '$'
                self._flush_garbage(out)
                if self._in_frame:
                    out.append(FrameError('frame interrupted by a new "$"', seq=_leading_seq(bytes(self._frame[1:]))))
                self._frame[:] = b'$'
                self._in_frame, self._skipping = True, False
            elif byte == 0x0A:                    # '\n'
                if self._in_frame:
                    self._finish(out)
                self._flush_garbage(out)
                self._in_frame = self._skipping = False
            elif self._in_frame:
                self._frame.append(byte)
                if len(self._frame) >= MAX_FRAME_LENGTH:    # no room left for the '\n'
                    out.append(FrameError(f'line longer than {MAX_FRAME_LENGTH} bytes'))
                    self._in_frame, self._skipping = False, True
            elif not self._skipping and byte not in (0x0D, 0x20):
                self._garbage += 1
        return out

    def _finish(self, out: list[Frame | FrameError]) -> None:
        line = bytes(self._frame)
        if self._line_filter is not None:
            line = self._line_filter(line)
            if line is None:
                return
        try:
            out.append(decode(line))
        except FrameError as error:
            out.append(error)

    def _flush_garbage(self, out: list[Frame | FrameError]) -> None:
        if self._garbage:
            out.append(FrameError(f'{self._garbage} bytes outside any frame'))
            self._garbage = 0


# --- argument formats shared by both ends ------------------------------------------------------

def format_real(value: float) -> str:
    """A real argument: fixed point with 6 decimals (radians: 1 microradian resolution)."""
    return f'{value:.6f}'


def format_flag(value: bool) -> str:
    return '1' if value else '0'


def text_arg(text: str) -> str:
    """Free text made safe as an argument: ',' becomes ';', other forbidden characters '?'; cut to MAX_TEXT_LENGTH."""
    return _ARG_FORBIDDEN.sub('?', text.replace(',', ';'))[:MAX_TEXT_LENGTH]


def parse_int(text: str, name: str, minimum: int, maximum: int) -> int:
    """A decimal integer argument within [minimum, maximum]; FrameError (BAD_ARGUMENTS) naming `name`."""
    if not _INTEGER.fullmatch(text) or not minimum <= int(text) <= maximum:
        raise FrameError(f'{name} must be an integer {minimum}..{maximum}: {text!r}', NakReason.BAD_ARGUMENTS)
    return int(text)


def parse_real(text: str, name: str) -> float:
    """A fixed-point decimal argument (no exponent, no nan/inf); FrameError (BAD_ARGUMENTS) naming `name`."""
    if not _REAL.fullmatch(text):
        raise FrameError(f'{name} must be a plain decimal like -0.25: {text!r}', NakReason.BAD_ARGUMENTS)
    return float(text)


def parse_flag(text: str, name: str) -> bool:
    if text not in ('0', '1'):
        raise FrameError(f'{name} must be 0 or 1: {text!r}', NakReason.BAD_ARGUMENTS)
    return text == '1'
