"""Weeds report node: what the graph found, printed per frame and drawn onto the left image.

Subscribes `weeds/targets`, `stereo/left/image_rect`, `stereo/left/camera_info` and
`laser/state`. For each targets message it prints one line per weed (track id, class,
score, aim point in mm in the laser frame, aim method, depth, age since capture) and one per crop,
and every `annotate_every`-th frame it writes `<output_dir>/frame_<stamp>.png`: the left image
drawn by `weed_bringup.annotation` (boxes, labels, aim crosses, crops' no-fire zones, the laser's
target and state), the picture the live view publishes.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from weed_bringup.annotation import annotate, ImagesByStamp
from weed_common.cdr import CdrError, decode_image
from weed_common.images import ImageError, to_rgb
from weed_common.node_main import main_for
from weed_common.parameters import declare_parameters, Parameter
from weed_common.qos import overridable, publisher_qos, sensor_qos
from weed_common.sync import stamp_ns
from weed_msgs.msg import LaserState, WeedTargetArray

IMAGES_KEPT = 8   # left images waiting for their targets (the targets come some stages later)
MIN_DRAWN_WIDTH = 960   # smaller images are enlarged first, so the labels stay legible

PARAMETERS = [
    Parameter('output_dir', '', 'Folder for the annotated images; empty = print only.', read_only=True),
    # The robot's: a picture every few seconds (a PNG of every frame would take a tenth of a core and fill the
    # disk; the live view shows every frame). A replay draws every frame (lossless.yaml).
    Parameter('annotate_every', 10, 'Draw every N-th frame with targets.', minimum=1, maximum=100000, read_only=True),
]


class WeedsReportNode(Node):
    def __init__(self) -> None:
        super().__init__('weeds_report')
        self.params = declare_parameters(self, PARAMETERS)
        self.output = Path(self.params['output_dir']) if self.params['output_dir'] else None
        if self.output is not None:
            self.output.mkdir(parents=True, exist_ok=True)
        self.images = ImagesByStamp(IMAGES_KEPT)
        self.projection: np.ndarray | None = None
        self.laser: LaserState | None = None
        self.frames = 0
        self.create_subscription(WeedTargetArray, 'weeds/targets', self.on_targets, publisher_qos())
        # Overridable: a lossless replay (lossless.yaml) makes them reliable, so that every frame is drawn.
        # Raw: an image is decoded (weed_common.cdr) only when its frame is drawn.
        self.create_subscription(Image, 'stereo/left/image_rect', self.on_image, sensor_qos(depth=IMAGES_KEPT),
                                 qos_overriding_options=overridable(), raw=True)
        self.create_subscription(CameraInfo, 'stereo/left/camera_info', self.on_info, sensor_qos(depth=1),
                                 qos_overriding_options=overridable())
        self.create_subscription(LaserState, 'laser/state', self.on_laser, publisher_qos())

    def on_image(self, data: bytes) -> None:
        try:
            self.images.add(data)
        except CdrError as exc:
            self.get_logger().error(f'dropped an image: {exc}')

    def on_info(self, msg: CameraInfo) -> None:
        self.projection = np.array(msg.p, dtype=np.float64).reshape(3, 4)

    def on_laser(self, msg: LaserState) -> None:
        self.laser = msg

    def on_targets(self, msg: WeedTargetArray) -> None:
        stamp = stamp_ns(msg.header)
        self.frames += 1
        lines = [f'frame {stamp / 1e9:.3f}: {len(msg.targets)} weed target(s), {len(msg.crops)} crop(s)']
        for t in msg.targets:
            p = t.position_laser
            age_ms = t.age.sec * 1e3 + t.age.nanosec / 1e6
            lines.append(f'  #{t.track_id:<3d} {t.label:<18s} {t.score:.2f}  '
                         f'laser ({p.x * 1000:7.1f}, {p.y * 1000:7.1f}, {p.z * 1000:7.1f}) mm in {msg.laser_frame_id}  '
                         f'{t.aim_method or "?":<8s} depth {t.depth * 1000:5.1f} mm  age {age_ms:.0f} ms')
        for t in msg.crops:
            p = t.position_laser
            lines.append(f'  crop {t.score:.2f}  laser ({p.x * 1000:7.1f}, {p.y * 1000:7.1f}, {p.z * 1000:7.1f}) mm  '
                         f'radius {t.radius * 1000:.0f} mm: no fire')
        self.get_logger().info('\n'.join(lines))
        image = self.images.get(stamp)
        if self.output is None or image is None or (self.frames - 1) % self.params['annotate_every']:
            return
        try:
            rgb = to_rgb(decode_image(image))
        except (CdrError, ImageError) as exc:
            self.get_logger().error(f'cannot annotate frame {stamp}: {exc}')
            return
        path = self.output / f'frame_{stamp}.png'
        zoom = max(1.0, MIN_DRAWN_WIDTH / rgb.shape[1])
        picture = annotate(rgb, msg, self.projection, self.laser, zoom)
        cv2.imwrite(str(path), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))


main = main_for(WeedsReportNode)
