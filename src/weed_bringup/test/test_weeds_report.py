"""The weeds report's annotated image: targets in their class colour with the aim cross, crops in white."""
from __future__ import annotations

import numpy as np

from weed_bringup.weeds_report import annotate
from weed_msgs.msg import WeedTarget, WeedTargetArray


def test_targets_get_a_cross_at_the_aim_point_and_crops_a_white_no_fire_box():
    rgb = np.full((200, 320, 3), 60, np.uint8)
    weed = WeedTarget(track_id=1, class_id=0, label='crabgrass', score=0.9, x_min=20.0, y_min=20.0, x_max=60.0,
                      y_max=60.0, depth=0.3, aim_method='keypoint')
    weed.position_camera.x, weed.position_camera.y, weed.position_camera.z = 0.0, 0.0, 0.3
    crop = WeedTarget(label='crop', score=0.8, x_min=200.0, y_min=100.0, x_max=240.0, y_max=140.0, radius=0.03)
    projection = np.array([[190.0, 0, 159.5, 0], [0, 190.0, 99.5, 0], [0, 0, 1, 0]])
    image = annotate(rgb, WeedTargetArray(targets=[weed], crops=[crop]), projection, aimed_track=1)
    zoom = image.shape[1] / 320
    assert (image[int(120 * zoom), int(200 * zoom) + 1] == 255).all()                # the crop's white box
    centre = image[int(100 * zoom) - 3:int(100 * zoom) + 4, int(160 * zoom) - 3:int(160 * zoom) + 4]
    assert ((centre[..., 2] > 200) & (centre[..., 0] < 60)).any()                     # the red aim cross
