import struct

import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Image
from std_msgs.msg import String

from weed_common.cdr import CdrError, has_header, header_stamp_ns, same_payload, with_header_stamp_ns


def test_stamp_read_from_serialized_image_matches_header():
    image = Image(height=2, width=3, encoding='mono8', step=3, data=bytes(6))
    image.header.stamp.sec = 1_765_000_123
    image.header.stamp.nanosec = 456_789_012
    assert header_stamp_ns(serialize_message(image)) == 1_765_000_123_456_789_012


def test_a_stamp_written_into_the_bytes_is_the_one_deserialised():
    from rclpy.serialization import deserialize_message

    image = Image(height=2, width=3, encoding='mono8', step=3, data=bytes(range(6)))
    image.header.frame_id = 'left'
    restamped = deserialize_message(with_header_stamp_ns(serialize_message(image), 1_765_000_001_300_000_007), Image)
    assert (restamped.header.stamp.sec, restamped.header.stamp.nanosec) == (1_765_000_001, 300_000_007)
    assert restamped.header.frame_id == 'left' and bytes(restamped.data) == bytes(range(6))
    big_endian = b'\x00\x00\x00\x00' + bytes(16)
    assert header_stamp_ns(with_header_stamp_ns(big_endian, 7_000_000_009)) == 7_000_000_009


def test_big_endian_encapsulation_is_honoured():
    data = b'\x00\x00\x00\x00' + struct.pack('>iI', 7, 9) + b'\x00' * 8
    assert header_stamp_ns(data) == 7_000_000_009


@pytest.mark.parametrize('data', [b'', b'\x00\x01\x00\x00', b'\x07\x07\x00\x00' + bytes(12)])
def test_malformed_bytes_raise(data):
    with pytest.raises(CdrError):
        header_stamp_ns(data)
    with pytest.raises(CdrError):
        with_header_stamp_ns(data, 0)


def test_has_header():
    assert has_header(Image)
    assert not has_header(String)


def test_same_payload_allows_only_dds_zero_padding():
    published = b'\x00\x01\x00\x00abcde'
    assert same_payload(published, published)
    assert same_payload(published, published + b'\x00\x00\x00')
    assert not same_payload(published, published + b'\x00\x00\x00\x00')   # 4 bytes more is not padding
    assert not same_payload(published, published + b'\x01')
    assert not same_payload(published, published[:-1] + b'f')
