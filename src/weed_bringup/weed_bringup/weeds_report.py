"""Weeds report node: what the graph found, printed per frame and drawn onto the left image.

Subscribes `weeds/targets`, `stereo/left/image_rect`, `stereo/left/camera_info` and
`laser/state`. For each targets message it prints one line per weed (track id, class,
score, aim point in mm in the laser frame, aim method, depth, age since capture) and one per crop,
and every `annotate_every`-th frame it writes `<output_dir>/frame_<stamp>.png`: the left image
with each target's box and label in its class colour, its depth and laser-frame coordinates, a
cross at its aim point (the plant's base) and a ring on the target the laser is aimed at; each
crop's box in white, labelled "crop: no fire".
"""
from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import cv2
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from weed_common.colours import class_colour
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
    Parameter('annotate_every', 1, 'Draw every N-th frame with targets.', minimum=1, maximum=100000, read_only=True),
]


def annotate(rgb: np.ndarray, targets: WeedTargetArray, projection: np.ndarray | None,
             aimed_track: int | None) -> np.ndarray:
    """A BGR copy of the image (enlarged to MIN_DRAWN_WIDTH if narrower) with the targets drawn in."""
    zoom = max(1.0, MIN_DRAWN_WIDTH / rgb.shape[1])
    canvas = np.ascontiguousarray(rgb[..., ::-1])
    canvas = cv2.resize(canvas, None, fx=zoom, fy=zoom, interpolation=cv2.INTER_LINEAR) if zoom > 1 else canvas.copy()
    scale = max(0.8, canvas.shape[1] / 1600)
    for t in targets.targets:
        r, g, b = class_colour(t.class_id)
        colour = (b, g, r)
        x0, y0, x1, y1 = (int(round(v * zoom)) for v in (t.x_min, t.y_min, t.x_max, t.y_max))
        cv2.rectangle(canvas, (x0, y0), (x1 - 1, y1 - 1), colour, 2)
        p = t.position_laser
        lines = [f'#{t.track_id} {t.label} {t.score:.2f}', f'z {t.depth * 1000:.0f} mm',
                 f'({p.x * 1000:.0f}, {p.y * 1000:.0f}, {p.z * 1000:.0f}) mm']
        for k, text in enumerate(lines):
            y = max(y0 - 6 - int((len(lines) - 1 - k) * 22 * scale), 12)
            for ink, width in (((0, 0, 0), 3), (colour, 1)):   # a dark outline keeps it legible on leaves
                cv2.putText(canvas, text, (x0, y), cv2.FONT_HERSHEY_SIMPLEX, 0.5 * scale, ink, width, cv2.LINE_AA)
        _aim_marker(canvas, t, projection, zoom, scale, t.track_id == aimed_track)
    for t in targets.crops:
        x0, y0, x1, y1 = (int(round(v * zoom)) for v in (t.x_min, t.y_min, t.x_max, t.y_max))
        cv2.rectangle(canvas, (x0, y0), (x1 - 1, y1 - 1), (255, 255, 255), 2)
        for ink, width in (((0, 0, 0), 3), ((255, 255, 255), 1)):
            cv2.putText(canvas, f'crop: no fire {t.score:.2f}', (x0, max(y0 - 6, 12)), cv2.FONT_HERSHEY_SIMPLEX,
                        0.5 * scale, ink, width, cv2.LINE_AA)
    return canvas


def _aim_marker(canvas: np.ndarray, t, projection: np.ndarray | None, zoom: float, scale: float,
                aimed: bool) -> None:
    """A cross at the target's aim point, ringed when the laser is aimed at it."""
    if projection is None:
        return
    c = t.position_camera
    u, v, w = projection @ np.array([c.x, c.y, c.z, 1.0])
    if w > 0:
        # Pixel centres: OpenCV u is edge coordinate u + 0.5 before zooming.
        centre = (int(round((u / w + 0.5) * zoom)), int(round((v / w + 0.5) * zoom)))
        cv2.drawMarker(canvas, centre, (0, 0, 255), cv2.MARKER_CROSS, int(16 * scale) + 4, 2)
        if aimed:
            cv2.circle(canvas, centre, int(14 * scale) + 4, (0, 0, 255), 2)


class WeedsReportNode(Node):
    def __init__(self) -> None:
        super().__init__('weeds_report')
        self.params = declare_parameters(self, PARAMETERS)
        self.output = Path(self.params['output_dir']) if self.params['output_dir'] else None
        if self.output is not None:
            self.output.mkdir(parents=True, exist_ok=True)
        self.images: OrderedDict[int, Image] = OrderedDict()
        self.projection: np.ndarray | None = None
        self.aimed_track: int | None = None
        self.frames = 0
        self.create_subscription(WeedTargetArray, 'weeds/targets', self.on_targets, publisher_qos())
        # Overridable: a lossless replay (lossless.yaml) makes them reliable, so that every frame is drawn.
        self.create_subscription(Image, 'stereo/left/image_rect', self.on_image, sensor_qos(depth=IMAGES_KEPT),
                                 qos_overriding_options=overridable())
        self.create_subscription(CameraInfo, 'stereo/left/camera_info', self.on_info, sensor_qos(depth=1),
                                 qos_overriding_options=overridable())
        self.create_subscription(LaserState, 'laser/state', self.on_laser, publisher_qos())

    def on_image(self, msg: Image) -> None:
        self.images[stamp_ns(msg.header)] = msg
        while len(self.images) > IMAGES_KEPT:
            self.images.popitem(last=False)

    def on_info(self, msg: CameraInfo) -> None:
        self.projection = np.array(msg.p, dtype=np.float64).reshape(3, 4)

    def on_laser(self, msg: LaserState) -> None:
        self.aimed_track = msg.target_id if msg.has_target else None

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
            rgb = to_rgb(image)
        except ImageError as exc:
            self.get_logger().error(f'cannot annotate frame {stamp}: {exc}')
            return
        path = self.output / f'frame_{stamp}.png'
        cv2.imwrite(str(path), annotate(rgb, msg, self.projection, self.aimed_track))


main = main_for(WeedsReportNode)
