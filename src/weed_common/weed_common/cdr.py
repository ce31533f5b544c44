"""Read a message's header stamp straight from its CDR bytes, without deserialising.

Nodes that pass messages on as bytes (bag player, recorder, relay, monitors) still
need the capture stamp to report latency. Every message whose first field is a
std_msgs/Header starts, after the 4-byte CDR encapsulation header, with the stamp's
int32 seconds and uint32 nanoseconds in the byte order the encapsulation names.
Also: whether bytes a subscriber received are the ones published (`same_payload`).
"""
from __future__ import annotations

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
    copy = bytearray(data)
    struct.pack_into(_byte_order(data) + 'iI', copy, 4, *divmod(stamp_ns, 1_000_000_000))
    return bytes(copy)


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
