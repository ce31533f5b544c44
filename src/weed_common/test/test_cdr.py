import struct

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image
from std_msgs.msg import Header as HeaderMessage, String
from stereo_msgs.msg import DisparityImage

from weed_common.cdr import (CdrError, decode_disparity, decode_image, encode_disparity, encode_image, has_header,
                             Header, header_only, header_stamp_ns, RegionOfInterest, same_payload, with_header_stamp_ns)
from weed_common.sync import stamp_ns


def test_stamp_read_from_serialized_image_matches_header():
    image = Image(height=2, width=3, encoding='mono8', step=3, data=bytes(6))
    image.header.stamp.sec = 1_765_000_123
    image.header.stamp.nanosec = 456_789_012
    assert header_stamp_ns(serialize_message(image)) == 1_765_000_123_456_789_012


def test_a_stamp_written_into_the_bytes_is_the_one_deserialised():
    image = Image(height=2, width=3, encoding='mono8', step=3, data=bytes(range(6)))
    image.header.frame_id = 'left'
    restamped = deserialize_message(with_header_stamp_ns(serialize_message(image), 1_765_000_001_300_000_007), Image)
    assert (restamped.header.stamp.sec, restamped.header.stamp.nanosec) == (1_765_000_001, 300_000_007)
    assert restamped.header.frame_id == 'left' and bytes(restamped.data) == bytes(range(6))
    big_endian = b'\x00\x00\x00\x00' + bytes(16)
    assert header_stamp_ns(with_header_stamp_ns(big_endian, 7_000_000_009)) == 7_000_000_009


@pytest.mark.parametrize('frame_id', ['', 'oak_left_camera_optical_frame'])
def test_a_messages_header_alone_deserialises_as_that_header(frame_id):
    image = Image(height=2, width=3, encoding='mono8', step=3, data=bytes(range(6)))
    image.header.stamp.sec, image.header.stamp.nanosec = 1_765_000_002, 5
    image.header.frame_id = frame_id
    header = deserialize_message(header_only(serialize_message(image)), HeaderMessage)
    assert header == image.header
    with pytest.raises(CdrError, match='runs past'):
        header_only(serialize_message(image)[:16 + len(frame_id)])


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


def _image(height: int, width: int, encoding: str, data: bytes, frame_id: str) -> Image:
    image = Image(height=height, width=width, encoding=encoding, step=len(data) // height, data=data)
    image.header.frame_id = frame_id
    image.header.stamp.sec, image.header.stamp.nanosec = 1_765_000_123, 456_789_012
    return image


def _encoded(image: Image) -> bytes:
    return encode_image(image.header, image.height, image.width, image.encoding, image.step, bytes(image.data))


def _same_up_to_padding(ours: bytes, theirs: bytes) -> bool:
    """Equal but for bytes we zeroed where rclpy leaves its alignment padding unwritten (at most 3 per gap)."""
    differing = [i for i, (a, b) in enumerate(zip(ours, theirs)) if a != b]
    return len(ours) == len(theirs) and all(ours[i] == 0 for i in differing) and len(differing) <= 3 * 4


def test_an_unpadded_image_is_encoded_byte_for_byte_as_rclpy_serializes_it():
    # frame 'abc' + NUL and 'mono16' + NUL + is_bigendian leave no alignment gap anywhere.
    image = _image(2, 3, 'mono16', bytes(range(12)), 'abc')
    assert _encoded(image) == serialize_message(image)


@pytest.mark.parametrize('frame_id, encoding, data', [
    ('oak_left_camera_optical_frame', 'rgb8', bytes(range(2 * 5 * 3))),
    ('', '32FC1', np.linspace(0, 1, 6, dtype=np.float32).tobytes()),
    ('ü', 'mono8', bytes(7 * 2)),
])
def test_images_encode_as_rclpy_serializes_them_and_decode_as_views(frame_id, encoding, data):
    image = _image(2, len(data) // 2 // {'rgb8': 3, '32FC1': 4, 'mono8': 1}[encoding], encoding, data, frame_id)
    ours = _encoded(image)
    assert _same_up_to_padding(ours, serialize_message(image))
    assert deserialize_message(ours, Image) == image
    view = decode_image(ours)
    assert (view.header.stamp.sec, view.header.stamp.nanosec, view.header.frame_id) == (
        1_765_000_123, 456_789_012, frame_id)
    assert (view.height, view.width, view.encoding, view.is_bigendian, view.step) == (
        image.height, image.width, encoding, 0, image.step)
    assert bytes(view.data) == data and view.data.readonly
    assert header_stamp_ns(ours) == stamp_ns(view.header)


def test_a_decoded_image_shares_the_received_buffer():
    received = bytearray(serialize_message(_image(2, 3, 'mono8', bytes(6), 'left')))
    view = decode_image(received)
    received[-1] = 99   # the last pixel
    assert view.data[-1] == 99


def test_a_disparity_round_trips_through_rclpy():
    values = np.arange(12, dtype=np.float32).reshape(3, 4)
    header = Header.at(1_765_000_001_300_000_007, 'left_optical')
    window = RegionOfInterest(x_offset=1, y_offset=2, height=3, width=4, do_rectify=True)
    ours = encode_disparity(header, 3, 4, 16, values.tobytes(), f=760.5, t=0.02, valid_window=window,
                            min_disparity=1.0, max_disparity=96.0, delta_d=0.0625)
    message = deserialize_message(ours, DisparityImage)
    assert _same_up_to_padding(ours, serialize_message(message))
    assert (message.header.stamp.sec, message.header.stamp.nanosec) == (1_765_000_001, 300_000_007)
    assert message.image.header == message.header and message.image.encoding == '32FC1'
    assert bytes(message.image.data) == values.tobytes()
    assert (message.valid_window.x_offset, message.valid_window.width, message.valid_window.do_rectify) == (1, 4, True)
    view = decode_disparity(serialize_message(message))
    assert view.header == header and view.image.header == header and bytes(view.image.data) == values.tobytes()
    assert view.valid_window == window
    assert view.f == pytest.approx(760.5) and view.t == pytest.approx(0.02)
    assert (view.min_disparity, view.max_disparity, view.delta_d) == (1.0, 96.0, 0.0625)


def test_big_endian_cdr_is_read():
    # An image written big-endian by hand: stamp, frame 'a', 1x2, 'mono8', is_bigendian 0, step 2, 2 bytes.
    data = (b'\x00\x00\x00\x00' + struct.pack('>iII', 7, 9, 2) + b'a\x00\x00\x00' + struct.pack('>III', 1, 2, 6)
            + b'mono8\x00' + b'\x00' + b'\x00' + struct.pack('>II', 2, 2) + b'\x05\x06')
    view = decode_image(data)
    assert (view.header.frame_id, view.height, view.width, view.encoding, bytes(view.data)) == (
        'a', 1, 2, 'mono8', b'\x05\x06')


@pytest.mark.parametrize('cut, reason', [
    (2, 'too short'), (10, 'ends inside header.stamp'), (17, 'frame_id of 4 bytes'),
    (-1, 'data of 6 bytes'), (24, 'ends inside height and width'), (30, 'length of encoding'),
])
def test_truncated_images_are_refused_with_the_field(cut, reason):
    data = serialize_message(_image(2, 3, 'mono8', bytes(6), 'abc'))
    with pytest.raises(CdrError, match=reason):
        decode_image(data[:cut])


def test_other_malformed_bytes_are_refused():
    good = bytearray(_encoded(_image(2, 3, 'mono8', bytes(6), 'abc')))
    with pytest.raises(CdrError, match='unknown CDR encapsulation'):
        decode_image(b'\x07\x07' + good[2:])
    no_nul = good.copy()
    no_nul[19] = ord('d')   # the frame_id's NUL
    with pytest.raises(CdrError, match='not a NUL-terminated'):
        decode_image(no_nul)
    with pytest.raises(CdrError, match='DisparityImage: image'):
        decode_disparity(good)   # an Image is not a DisparityImage
