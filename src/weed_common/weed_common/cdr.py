"""Messages read from and written to their CDR bytes without rclpy: header stamps, images, disparities.

Nodes that pass messages on as bytes (bag player, recorder, relay, monitors) still
need the capture stamp to report latency. Every message whose first field is a
std_msgs/Header starts, after the 4-byte CDR encapsulation header, with the stamp's
int32 seconds and uint32 nanoseconds in the byte order the encapsulation names.
Also: whether bytes a subscriber received are the ones published (`same_payload`), and a
message's header alone (`header_only`: what a recorder keeps of a message it only times).

Image hops skip rclpy's message conversion, which copies every pixel into a Python
array and back: `decode_image`/`decode_disparity` read sensor_msgs/Image and
stereo_msgs/DisparityImage bytes into views whose pixels are the received buffer
itself, and `encode_image`/`encode_disparity` write the bytes with one copy of the
pixels. `weed_common.images` turns views into numpy arrays and arrays into bytes.
"""
from __future__ import annotations

from dataclasses import dataclass
import struct

_ENCAPSULATION = {
    b'\x00\x00': '>',  # CDR_BE
    b'\x00\x01': '<',  # CDR_LE
    b'\x00\x02': '>',  # PL_CDR_BE
    b'\x00\x03': '<',  # PL_CDR_LE
}


class CdrError(ValueError):
    """The bytes are not a CDR message this module can read."""


def _byte_order(data: bytes | memoryview) -> str:
    if len(data) < 12:
        raise CdrError(f'message of {len(data)} bytes is too short to hold a header stamp')
    order = _ENCAPSULATION.get(bytes(data[:2]))
    if order is None:
        raise CdrError(f'unknown CDR encapsulation {bytes(data[:2]).hex()}')
    return order


def header_stamp_ns(data: bytes | memoryview) -> int:
    """Return header.stamp in nanoseconds of a serialized message that starts with a Header."""
    sec, nanosec = struct.unpack_from(_byte_order(data) + 'iI', data, 4)
    return sec * 1_000_000_000 + nanosec


def with_header_stamp_ns(data: bytes, stamp_ns: int) -> bytes:
    """A copy of a serialized message that starts with a Header, its header.stamp set to `stamp_ns`.

    What a player needs to replay a bag's frames again as new ones, without deserialising them.
    """
    stamp = struct.pack(_byte_order(data) + 'iI', *divmod(stamp_ns, 1_000_000_000))
    view = memoryview(data)
    return b''.join((view[:4], stamp, view[12:]))   # one copy of the payload


def header_only(data: bytes | memoryview) -> bytes:
    """The std_msgs/Header a serialized message starts with, as a serialized std_msgs/Header of its own.

    The header's bytes are the start of the message's (stamp, then frame_id, a string: the last
    field), so a recorder that only times messages keeps these and drops the payload.
    """
    order = _byte_order(data)
    if len(data) < 16:
        raise CdrError(f'message of {len(data)} bytes is too short to hold a header')
    (length,) = struct.unpack_from(order + 'I', data, 12)
    end = 16 + length
    if end > len(data):
        raise CdrError(f'header.frame_id of {length} bytes runs past the {len(data)}-byte message')
    return bytes(data[:end])


def has_header(message_class: type) -> bool:
    """True when a generated message class's first field is a std_msgs/Header."""
    fields = getattr(message_class, '_fields_and_field_types', None)
    if not fields:
        return False
    first_type = next(iter(fields.values()))
    return first_type == 'std_msgs/Header'


def same_payload(published: bytes, received: bytes) -> bool:
    """The bytes a subscriber got are the ones published, up to DDS's alignment padding.

    Fast DDS pads a serialized payload with zeros to a multiple of 4 bytes; a message
    already padded crosses unchanged.
    """
    padding = received[len(published):]
    return received[:len(published)] == published and len(padding) < 4 and not any(padding)


@dataclass(frozen=True, slots=True)
class Time:
    """builtin_interfaces/Time's fields."""

    sec: int
    nanosec: int


@dataclass(frozen=True, slots=True)
class Header:
    """std_msgs/Header's fields under std_msgs' names, so that code reading a Header reads this too."""

    stamp: Time
    frame_id: str

    @classmethod
    def at(cls, stamp_ns: int, frame_id: str) -> Header:
        return cls(Time(*divmod(stamp_ns, 1_000_000_000)), frame_id)


@dataclass(frozen=True, slots=True)
class ImageView:
    """sensor_msgs/Image's fields; `data` is a read-only memoryview of the received bytes, not a copy."""

    header: Header
    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: memoryview


@dataclass(frozen=True, slots=True)
class RegionOfInterest:
    """sensor_msgs/RegionOfInterest's fields."""

    x_offset: int = 0
    y_offset: int = 0
    height: int = 0
    width: int = 0
    do_rectify: bool = False


@dataclass(frozen=True, slots=True)
class DisparityView:
    """stereo_msgs/DisparityImage's fields; its `image` an `ImageView` over the received bytes."""

    header: Header
    image: ImageView
    f: float
    t: float
    valid_window: RegionOfInterest
    min_disparity: float
    max_disparity: float
    delta_d: float


# Plain CDR (XCDR1) as rmw_fastrtps writes it: each primitive aligned to its own size, counted from the
# payload's start after the 4-byte encapsulation header; a string is a uint32 length that counts its NUL,
# then the bytes and the NUL; a sequence is a uint32 element count, then the elements.

class _Reader:
    def __init__(self, data: bytes | memoryview, kind: str) -> None:
        self.data = memoryview(data).cast('B')
        self.kind = kind
        if len(self.data) < 4:
            raise CdrError(f'{kind} of {len(self.data)} bytes is too short for a CDR encapsulation header')
        self.order = _ENCAPSULATION.get(bytes(self.data[:2]))
        if self.order is None:
            raise CdrError(f'{kind}: unknown CDR encapsulation {bytes(self.data[:2]).hex()}')
        self.offset = 4

    def unpack(self, field: str, fmt: str, alignment: int = 4) -> tuple:
        self.offset += -(self.offset - 4) % alignment
        try:
            values = struct.unpack_from(self.order + fmt, self.data, self.offset)
        except struct.error:
            raise CdrError(f'{self.kind} of {len(self.data)} bytes ends inside {field} (byte {self.offset})') from None
        self.offset += struct.calcsize(fmt)
        return values

    def octets(self, field: str) -> memoryview:
        (count,) = self.unpack(f'the length of {field}', 'I')
        end = self.offset + count
        if end > len(self.data):
            raise CdrError(f'{self.kind}: {field} of {count} bytes from byte {self.offset} overruns the '
                           f'{len(self.data)}-byte message')
        view, self.offset = self.data[self.offset:end], end
        return view

    def string(self, field: str) -> str:
        raw = self.octets(field)
        if not raw or raw[-1] != 0:
            raise CdrError(f'{self.kind}: {field} is not a NUL-terminated CDR string')
        try:
            return str(raw[:-1], 'utf-8')
        except UnicodeDecodeError as exc:
            raise CdrError(f'{self.kind}: {field} is not UTF-8 ({exc.reason})') from None

    def header(self, prefix: str) -> Header:
        sec, nanosec = self.unpack(f'{prefix}header.stamp', 'iI')
        return Header(Time(sec, nanosec), self.string(f'{prefix}header.frame_id'))

    def image(self, prefix: str = '') -> ImageView:
        header = self.header(prefix)
        height, width = self.unpack(f'{prefix}height and width', '2I')
        encoding = self.string(f'{prefix}encoding')
        (is_bigendian,) = self.unpack(f'{prefix}is_bigendian', 'B', 1)
        (step,) = self.unpack(f'{prefix}step', 'I')
        data = self.octets(f'{prefix}data').toreadonly()
        return ImageView(header, height, width, encoding, is_bigendian, step, data)


def decode_image(data: bytes | memoryview) -> ImageView:
    """A serialized sensor_msgs/Image as an `ImageView` over `data`; CdrError when the bytes cannot be one.

    Only the CDR structure is checked here; whether the fields describe the pixels is
    `weed_common.images.image_to_numpy`'s to check.
    """
    return _Reader(data, 'Image').image()


def decode_disparity(data: bytes | memoryview) -> DisparityView:
    """A serialized stereo_msgs/DisparityImage as a `DisparityView` over `data`; CdrError when it cannot be one."""
    reader = _Reader(data, 'DisparityImage')
    header = reader.header('')
    image = reader.image('image.')
    f, t = reader.unpack('f and t', '2f')
    x_offset, y_offset, height, width = reader.unpack('valid_window', '4I')
    (do_rectify,) = reader.unpack('valid_window.do_rectify', '?', 1)
    window = RegionOfInterest(x_offset, y_offset, height, width, do_rectify)
    return DisparityView(header, image, f, t, window, *reader.unpack('min_disparity, max_disparity, delta_d', '3f'))


class _Writer:
    """Little-endian CDR; a byte sequence is kept as the caller's buffer until the one copy that joins it all."""

    def __init__(self) -> None:
        self.chunks: list[bytes | bytearray | memoryview] = []
        self.tail = bytearray(b'\x00\x01\x00\x00')   # CDR_LE, no options
        self.size = len(self.tail)

    def pack(self, fmt: str, *values, alignment: int = 4) -> None:
        padding = -(self.size - 4) % alignment
        try:
            packed = struct.pack('<' + fmt, *values)
        except struct.error as exc:
            raise CdrError(f'cannot write {values} as CDR {fmt}: {exc}') from None
        self.tail += bytes(padding) + packed
        self.size += padding + len(packed)

    def octets(self, data: bytes | bytearray | memoryview) -> None:
        view = memoryview(data).cast('B')
        self.pack('I', len(view))
        self.chunks += [self.tail, view]
        self.tail = bytearray()
        self.size += len(view)

    def string(self, text: str) -> None:
        self.octets(text.encode() + b'\x00')

    def header(self, header) -> None:
        self.pack('iI', header.stamp.sec, header.stamp.nanosec)
        self.string(header.frame_id)

    def image(self, header, height: int, width: int, encoding: str, step: int, data) -> None:
        self.header(header)
        self.pack('2I', height, width)
        self.string(encoding)
        self.pack('B', 0, alignment=1)   # is_bigendian: this machine's numpy arrays are little-endian
        self.pack('I', step)
        self.octets(data)

    def result(self) -> bytes:
        return b''.join([*self.chunks, self.tail])


def encode_image(header, height: int, width: int, encoding: str, step: int,
                 data: bytes | bytearray | memoryview) -> bytes:
    """A sensor_msgs/Image's CDR bytes (little-endian, as rclpy's serialize_message writes them, padding zeroed).

    `header` is a std_msgs/Header or a `Header`; `data` any C-contiguous buffer of the rows, copied once.
    """
    writer = _Writer()
    writer.image(header, height, width, encoding, step, data)
    return writer.result()


def encode_disparity(header, height: int, width: int, step: int, data: bytes | bytearray | memoryview, *,
                     f: float, t: float, valid_window, min_disparity: float, max_disparity: float,
                     delta_d: float) -> bytes:
    """A stereo_msgs/DisparityImage's CDR bytes: a 32FC1 image under the message's own header, then its fields.

    `valid_window` is a sensor_msgs/RegionOfInterest or a `RegionOfInterest`.
    """
    writer = _Writer()
    writer.header(header)
    writer.image(header, height, width, '32FC1', step, data)
    writer.pack('2f', f, t)
    writer.pack('4I', valid_window.x_offset, valid_window.y_offset, valid_window.height, valid_window.width)
    writer.pack('?', bool(valid_window.do_rectify), alignment=1)
    writer.pack('3f', min_disparity, max_disparity, delta_d)
    return writer.result()
