"""Rectify node: raw stereo images and their calibration in, rectified pair out.

Subscribes `left/image_raw`, `right/image_raw` (sensor_msgs/Image, any encoding
weed_common.images reads) and `left/camera_info`, `right/camera_info` (the raw
calibration: K, D, R, P, as a camera driver or a calibration file gives them).
Publishes `left/image_rect`, `right/image_rect` (same encoding) and
`left/camera_info_rect`, `right/camera_info_rect` (the rectified pair the calibration's P
describe, weed_common.stereo: D zero, R identity, K = P[:, :3], left P[3] = 0, right
P[3] = -fx * B), each with its input image's header.
Left and right frames are paired by stamp; a frame without a partner, a pair without
both camera_infos, a size that disagrees with the calibration: counted on /diagnostics
(the errors also logged), dropped.
"""
from __future__ import annotations

import time

import cv2
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from stereo_depth.calibration import CameraModel
from stereo_depth.rectification import StereoRectifier
from weed_common.diagnostics import NodeDiagnostics
from weed_common.images import image_to_numpy, ImageError, numpy_to_image
from weed_common.node_main import main_for
from weed_common.parameters import declare_parameters, Parameter
from weed_common.qos import overridable, publisher_qos, sensor_qos
from weed_common.sync import stamp_ns
from weed_common.synced_inputs import SyncedInput, SyncedInputs

SIDES = ('left', 'right')
INTERPOLATIONS = {'nearest': cv2.INTER_NEAREST, 'linear': cv2.INTER_LINEAR, 'cubic': cv2.INTER_CUBIC}

PARAMETERS = [
    Parameter('sync_tolerance_s', 0.0, 'Largest stamp difference of a left/right pair (s); 0 = exact stamps, '
              'for hardware-synchronised cameras.', minimum=0.0, maximum=1.0, read_only=True),
    Parameter('queue_size', 4, 'Frames per side kept waiting for their partner; older ones are dropped.',
              minimum=1, maximum=100, read_only=True),
    Parameter('interpolation', 'linear', 'Resampling of the rectified images.', choices=list(INTERPOLATIONS)),
]


def camera_model_from_msg(msg: CameraInfo, name: str) -> CameraModel:
    """A CameraModel from a CameraInfo; ValueError when it holds no calibration."""
    return CameraModel.from_camera_info_fields(msg.width, msg.height, msg.k, msg.d, msg.r, msg.p,
                                               msg.distortion_model, name)


class RectifyNode(Node):
    def __init__(self) -> None:
        super().__init__('rectify')
        self.params = declare_parameters(self, PARAMETERS)
        self.infos: dict[str, CameraInfo | None] = dict.fromkeys(SIDES)
        self.rectifier: StereoRectifier | None = None
        self.rectifier_key: tuple | None = None
        self.diagnostics = NodeDiagnostics(self)
        self.image_publishers = {side: self.create_publisher(Image, f'{side}/image_rect', publisher_qos(),
                                                             qos_overriding_options=overridable())
                                 for side in SIDES}
        self.info_publishers = {side: self.create_publisher(CameraInfo, f'{side}/camera_info_rect', publisher_qos(),
                                                            qos_overriding_options=overridable())
                                for side in SIDES}
        self.images = SyncedInputs(
            self, self.diagnostics,
            [SyncedInput(Image, f'{side}/image_raw', sensor_qos(depth=5), f'{side} images in') for side in SIDES],
            self.on_pair, tolerance_ns=int(self.params['sync_tolerance_s'] * 1e9), queue_size=self.params['queue_size'],
            dropped_as='unpaired frames dropped')
        self.images.subscribe()
        for side in SIDES:
            self.create_subscription(CameraInfo, f'{side}/camera_info', self._info_callback(side),
                                     sensor_qos(depth=1), qos_overriding_options=overridable())
        self.get_logger().info('rectifying left/image_raw + right/image_raw with their camera_info')

    def _info_callback(self, side: str):
        def on_info(msg: CameraInfo) -> None:
            self.infos[side] = msg
        return on_info

    def _rectifier(self) -> StereoRectifier | None:
        missing = [side for side in SIDES if self.infos[side] is None]
        if missing:
            self.diagnostics.error('pairs without camera_info', f'dropped a pair: no {" or ".join(missing)} '
                                   'camera_info received yet')
            return None
        key = tuple((tuple(i.k), tuple(i.d), tuple(i.r), tuple(i.p), i.width, i.height)
                    for i in (self.infos['left'], self.infos['right']))
        if key != self.rectifier_key:  # calibration changed (or first pair): rebuild the maps once
            try:
                self.rectifier = StereoRectifier(*(camera_model_from_msg(self.infos[s], s) for s in SIDES))
            except (ValueError, cv2.error) as exc:
                self.diagnostics.error('bad camera_info', f'dropped a pair: unusable camera_info: {exc}')
                return None
            self.rectifier_key = key
        return self.rectifier

    def on_pair(self, left: Image, right: Image) -> None:
        started = time.perf_counter()
        rectifier = self._rectifier()
        if rectifier is None:
            return
        try:
            if (left.width, left.height) != (right.width, right.height):
                raise ValueError(f'left {left.width}x{left.height} and right {right.width}x{right.height} '
                                 'images differ in size')
            interpolation = INTERPOLATIONS[self.get_parameter('interpolation').value]
            maps = (rectifier.left, rectifier.right)
            rectified = [side_map.apply(image_to_numpy(msg), interpolation)
                         for side_map, msg in zip(maps, (left, right))]
        except (ValueError, ImageError) as exc:
            self.diagnostics.error('bad pairs', f'dropped a pair: {exc}')
            return
        for side, msg, pixels in zip(SIDES, (left, right), rectified):
            self.image_publishers[side].publish(numpy_to_image(pixels, msg.encoding, msg.header))
            info = CameraInfo(header=msg.header, **rectifier.stereo.camera_info_fields(side))
            self.info_publishers[side].publish(info)
        self.diagnostics.count('pairs out')
        self.diagnostics.latency(stamp_ns(left.header))
        self.diagnostics.set_value('compute (ms)', f'{(time.perf_counter() - started) * 1000:.1f}')


main = main_for(RectifyNode)
