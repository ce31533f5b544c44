"""Live view node: the annotated left image as a topic, for Foxglove or any image viewer.

Subscribes `stereo/left/image_rect` (raw bytes, decoded with weed_common.cdr without copying the
pixels), `stereo/left/camera_info`, `weeds/targets` and `laser/state`; publishes `view/annotated`
(sensor_msgs/Image, rgb8, the left image's header, `scale` times its size): the picture the weeds
report writes (`weed_bringup.annotation`: boxes, class, score, aim points, crops' no-fire zones, the
laser's target and why it does not fire), one per targets message whose image it still holds.

The targets of a frame come some stages after its image, so the newest `images_kept` images wait for
them. Drawing runs in a thread of its own, one frame at a time; a frame that comes while one is being
drawn replaces any frame still waiting (newest wins), so a slow drawing never queues frames or delays
the node's subscriptions.
"""
from __future__ import annotations

import threading
import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from weed_bringup.annotation import annotate, ImagesByStamp
from weed_common.cdr import CdrError, decode_image
from weed_common.diagnostics import NodeDiagnostics
from weed_common.images import image_bytes, ImageError, to_rgb
from weed_common.node_main import main_for
from weed_common.parameters import declare_parameters, Parameter
from weed_common.qos import overridable, publisher_qos, sensor_qos
from weed_common.sync import stamp_ns
from weed_msgs.msg import LaserState, WeedTargetArray

PARAMETERS = [
    Parameter('scale', 0.5, 'Size of view/annotated relative to the camera image (1 = full size); the labels are '
              'drawn at the published size. Half size keeps a 1280x800 camera under 1 MB a frame for a viewer '
              'on the network.', minimum=0.1, maximum=2.0, read_only=True),
    Parameter('images_kept', 8, 'Newest left images kept waiting for their targets, which come some stages later '
              '(on the robot at most 2 frames are inside the pipeline).', minimum=1, maximum=100, read_only=True),
]


class NewestFrame:
    """A one-slot mailbox between the node's callbacks and its drawing thread: the newest frame wins."""

    def __init__(self) -> None:
        self._changed = threading.Condition()
        self._frame = None
        self._closed = False

    def put(self, frame) -> bool:
        """Leave `frame` for the drawing thread; True when it replaced one not yet taken."""
        with self._changed:
            replaced = self._frame is not None
            self._frame = frame
            self._changed.notify()
        return replaced

    def take(self):
        """The waiting frame, once there is one; None once closed."""
        with self._changed:
            while self._frame is None and not self._closed:
                self._changed.wait()
            frame, self._frame = self._frame, None
            return frame

    def close(self) -> None:
        with self._changed:
            self._closed = True
            self._changed.notify_all()


class LiveViewNode(Node):
    def __init__(self) -> None:
        super().__init__('live_view')
        self.params = declare_parameters(self, PARAMETERS)
        self.diagnostics = NodeDiagnostics(self)
        self.images = ImagesByStamp(self.params['images_kept'])
        self.projection: np.ndarray | None = None
        self.laser: LaserState | None = None
        self.publisher = self.create_publisher(Image, 'view/annotated', publisher_qos(),
                                               qos_overriding_options=overridable())
        self.create_subscription(Image, 'stereo/left/image_rect', self.on_image, sensor_qos(depth=2),
                                 qos_overriding_options=overridable(), raw=True)
        self.create_subscription(CameraInfo, 'stereo/left/camera_info', self.on_info, sensor_qos(depth=1),
                                 qos_overriding_options=overridable())
        self.create_subscription(WeedTargetArray, 'weeds/targets', self.on_targets, publisher_qos())
        self.create_subscription(LaserState, 'laser/state', self.on_laser, publisher_qos())
        self.pending = NewestFrame()
        self.drawer = threading.Thread(target=self._draw_frames, name='live_view_draw', daemon=True)
        self.drawer.start()

    def on_image(self, data: bytes) -> None:
        try:
            self.images.add(data)
        except CdrError as exc:
            self.diagnostics.error('bad images', f'dropped an image: {exc}')

    def on_info(self, msg: CameraInfo) -> None:
        self.projection = np.array(msg.p, dtype=np.float64).reshape(3, 4)

    def on_laser(self, msg: LaserState) -> None:
        self.laser = msg

    def on_targets(self, msg: WeedTargetArray) -> None:
        image = self.images.get(stamp_ns(msg.header))
        if image is None:
            self.diagnostics.count('targets without their image')
            return
        if self.pending.put((image, msg, self.projection, self.laser)):
            self.diagnostics.count('frames replaced by a newer one')

    def _draw_frames(self) -> None:
        while (frame := self.pending.take()) is not None:
            image, targets, projection, laser = frame
            started = time.perf_counter()
            try:
                view = decode_image(image)
                picture = annotate(to_rgb(view), targets, projection, laser, self.params['scale'])
            except (CdrError, ImageError) as exc:
                self.diagnostics.error('bad images', f'cannot draw frame {stamp_ns(targets.header)}: {exc}')
                continue
            self.publisher.publish(image_bytes(picture, 'rgb8', view.header))
            self.diagnostics.duration('draw', (time.perf_counter() - started) * 1e3)
            self.diagnostics.count('frames drawn')
            self.diagnostics.latency(stamp_ns(targets.header))

    def destroy_node(self) -> None:
        self.pending.close()
        self.drawer.join(timeout=5.0)
        super().destroy_node()


main = main_for(LiveViewNode)
