import numpy as np
import pytest
from sensor_msgs.msg import Image

from weed_common.images import image_to_numpy, ImageError, numpy_to_image, to_rgb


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
