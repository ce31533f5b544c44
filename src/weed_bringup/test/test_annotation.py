"""The annotated picture (weeds report and live view): targets, aim crosses, crops' no-fire zones, the laser."""
from __future__ import annotations

import numpy as np
import pytest

from weed_bringup.annotation import annotate, ImagesByStamp, laser_status
from weed_common.cdr import CdrError, decode_image, Header, Time
from weed_common.images import image_bytes
from weed_msgs.msg import LaserState, WeedTarget, WeedTargetArray

PROJECTION = np.array([[190.0, 0, 159.5, 0], [0, 190.0, 99.5, 0], [0, 0, 1, 0]])   # 320x200, f 190 px
ACTIVE = 3


def frame() -> WeedTargetArray:
    weed = WeedTarget(track_id=1, class_id=0, label='crabgrass', score=0.9, x_min=20.0, y_min=20.0, x_max=60.0,
                      y_max=60.0, depth=0.3, aim_method='keypoint')
    weed.position_camera.x, weed.position_camera.y, weed.position_camera.z = 0.0, 0.0, 0.3   # the image centre
    crop = WeedTarget(label='crop', score=0.8, x_min=200.0, y_min=100.0, x_max=240.0, y_max=140.0, radius=0.03)
    # The crop's base 0.3 m ahead, 32 px right of and 21 px below the centre: pixel (192, 121).
    crop.position_camera.x, crop.position_camera.y, crop.position_camera.z = 0.3 * 32 / 190, 0.3 * 21 / 190, 0.3
    return WeedTargetArray(targets=[weed], crops=[crop])


def laser(**fields) -> LaserState:
    return LaserState(**{'lifecycle_state': ACTIVE, 'armed': True, **fields})


def red(pixels: np.ndarray) -> np.ndarray:
    return (pixels[..., 0] > 200) & (pixels[..., 1] < 60) & (pixels[..., 2] < 60)


@pytest.mark.parametrize('zoom', [1.0, 0.5, 3.0])
def test_targets_get_a_cross_at_the_aim_point_and_crops_a_white_box_and_no_fire_circle(zoom):
    rgb = np.full((200, 320, 3), 60, np.uint8)
    image = annotate(rgb, frame(), PROJECTION, laser(has_target=True, target_id=1), zoom)
    assert image.shape == (round(200 * zoom), round(320 * zoom), 3) and (rgb == 60).all()   # a copy, resized

    def at(x: float, y: float, radius: int = 2) -> np.ndarray:
        u, v = int(x * zoom), int(y * zoom)
        return image[v - radius:v + radius + 1, u - radius:u + radius + 1]

    assert (at(200, 120, 0) == 255).all()                          # the crop's white box (left edge)
    assert red(at(160, 100)).any() and not red(at(100, 150)).any()   # the red cross at the weed's base only
    # The no-fire circle: 0.03 m at 0.3 m is 19 px around the crop's base, white; inside it the image is untouched.
    assert (at(192 + 19, 121, 1) > 200).all(axis=-1).any() and (at(192, 121, 1) == 60).all()


def test_without_a_projection_there_are_boxes_but_no_crosses_or_circles():
    image = annotate(np.full((200, 320, 3), 60, np.uint8), frame(), None, None)
    assert (image[120, 200] == 255).all() and not red(image[90:110, 150:170]).any()
    assert (image[121, 211] == 60).all()


def test_the_banner_says_whether_the_laser_fires_and_why_not():
    assert laser_status(None) == ('laser: no state received (is the laser driver running?)', False)
    assert laser_status(laser(firing=True, has_target=True, target_id=4)) == ('laser: FIRING at #4', True)
    assert laser_status(laser(armed=False)) == ('laser: not firing: not armed', False)
    assert laser_status(laser(lifecycle_state=2))[0] == 'laser: not firing: driver inactive (activate it to shoot)'
    assert laser_status(laser(fault_code=3, fault_text='interlock open'))[0] == \
        'laser: not firing: fault 3: interlock open'
    assert laser_status(laser())[0] == 'laser: armed, no target'
    assert laser_status(laser(has_target=True, target_id=2))[0].startswith('laser: aimed at #2, not firing')
    # The banner is drawn: the top rows darkened, with light text on them.
    image = annotate(np.full((200, 320, 3), 150, np.uint8), WeedTargetArray(), None, laser(armed=False))
    assert (image[1, :] == 50).all() and (image[:20] > 200).all(axis=-1).any()


def test_the_newest_images_wait_by_stamp_for_their_targets_as_bytes():
    store = ImagesByStamp(kept=2)
    frames = {}
    for k in range(3):
        pixels = np.full((4, 6, 3), k, np.uint8)
        frames[k] = image_bytes(pixels, 'rgb8', Header(Time(10, k), 'cam'))
        store.add(frames[k])
    assert store.get(10_000_000_000) is None   # the oldest made room
    assert store.get(10_000_000_002) is frames[2] and decode_image(store.get(10_000_000_001)).width == 6
    with pytest.raises(CdrError):
        store.add(b'not an image')
