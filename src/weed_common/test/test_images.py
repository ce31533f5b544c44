import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Image
from stereo_msgs.msg import DisparityImage

from weed_common.cdr import decode_disparity, decode_image, Header, RegionOfInterest
from weed_common.images import (disparity_bytes, image_bytes, image_to_numpy, ImageError, numpy_to_image,
                                ros_header, to_rgb)


def test_round_trip_and_channel_orders():
    rgb = np.random.default_rng(0).integers(0, 255, (4, 6, 3), dtype=np.uint8)
    msg = numpy_to_image(rgb, 'rgb8')
    assert np.array_equal(image_to_numpy(msg), rgb) and np.array_equal(to_rgb(msg), rgb)
    assert np.array_equal(to_rgb(numpy_to_image(rgb[..., ::-1], 'bgr8')), rgb)
    grey = rgb[..., 0]
    assert np.array_equal(to_rgb(numpy_to_image(grey, 'mono8'))[..., 2], grey)
    depth = np.linspace(0.2, 1.0, 12, dtype=np.float32).reshape(3, 4)
    assert np.array_equal(image_to_numpy(numpy_to_image(depth, '32FC1')), depth)


def test_padded_rows_are_handled():
    msg = Image(height=2, width=3, encoding='mono8', step=4, data=bytes([1, 2, 3, 0, 4, 5, 6, 0]))
    assert image_to_numpy(msg).tolist() == [[1, 2, 3], [4, 5, 6]]


@pytest.mark.parametrize('msg, reason', [
    (Image(height=2, width=2, encoding='yuv422', step=4, data=bytes(8)), 'unsupported encoding'),
    (Image(height=0, width=2, encoding='mono8', step=2, data=b''), 'empty image'),
    (Image(height=2, width=2, encoding='rgb8', step=6, data=bytes(10)), 'data holds 10 bytes'),
    (Image(height=2, width=4, encoding='rgb8', step=6, data=bytes(12)), 'step 6 is shorter'),
])
def test_malformed_images_are_refused_with_the_reason(msg, reason):
    with pytest.raises(ImageError, match=reason):
        image_to_numpy(msg)


def test_views_of_received_bytes_convert_as_messages_do():
    rgb = np.random.default_rng(1).integers(0, 255, (4, 6, 3), dtype=np.uint8)
    header = Header.at(5_000_000_007, 'left')
    data = image_bytes(rgb[..., ::-1], 'bgr8', header)
    assert data == image_bytes(np.ascontiguousarray(rgb[..., ::-1]), 'bgr8', header)
    view = decode_image(data)
    assert np.array_equal(to_rgb(view), rgb)
    assert np.array_equal(to_rgb(deserialize_message(data, Image)), rgb)
    assert deserialize_message(image_bytes(rgb, 'rgb8', header), Image) == numpy_to_image(rgb, 'rgb8',
                                                                                          ros_header(header))
    with pytest.raises(ImageError, match='unsupported encoding'):
        image_to_numpy(decode_image(image_bytes(rgb[..., 0], 'mono8', header).replace(b'mono8', b'yuv42')))


def test_disparity_bytes_carry_the_map_and_the_header():
    disparity = np.linspace(1, 64, 12, dtype=np.float32).reshape(3, 4)
    header = ros_header(Header.at(7_000_000_009, 'left'))
    data = disparity_bytes(disparity, header, f=760.0, t=0.02, valid_window=RegionOfInterest(height=3, width=4),
                           min_disparity=0.0, max_disparity=64.0, delta_d=0.25)
    message = deserialize_message(data, DisparityImage)
    assert message.header == header and np.array_equal(image_to_numpy(message.image), disparity)
    assert np.array_equal(image_to_numpy(decode_disparity(data).image), disparity)
    assert ros_header(decode_disparity(data).header) == header


@pytest.mark.parametrize('pixels, encoding', [
    (np.zeros((2, 3), np.float64), '32FC1'), (np.zeros((2, 3, 4), np.uint8), 'rgb8'),
    (np.zeros((2, 3), np.uint8), 'rgb8'), (np.zeros((2, 3), np.uint8), 'yuv422'),
])
def test_arrays_that_are_not_the_encoding_are_refused(pixels, encoding):
    with pytest.raises(ImageError):
        image_bytes(pixels, encoding, Header.at(0, ''))
    with pytest.raises(ImageError):
        numpy_to_image(pixels, encoding)
