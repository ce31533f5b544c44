"""Rectify node: raw stereo images and their calibration in, rectified pair out.

Subscribes `left/image_raw`, `right/image_raw` (sensor_msgs/Image, any encoding
weed_common.images reads) and `left/camera_info`, `right/camera_info` (the raw
calibration: K, D, R, P, as a camera driver or a calibration file gives them).
Publishes `left/image_rect`, `right/image_rect` (same encoding) and
`left/camera_info_rect`, `right/camera_info_rect` (D zero, R identity, K = P[:, :3],
P unchanged: left P[3] = 0, right P[3] = -fx * B), each with its input image's header.
Left and right frames are paired by stamp; a frame without a partner, a pair without
both camera_infos, a size that disagrees with the calibration: logged, counted on
/diagnostics, dropped.
"""
from __future__ import annotations

import time

import cv2
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from stereo_depth.calibration import CameraModel
from stereo_depth.rectification import StereoRectifier
from weed_common.diagnostics import NodeDiagnostics
from weed_common.images import ImageError, image_to_numpy, numpy_to_image
from weed_common.node_main import main_for
from weed_common.parameters import Parameter, declare_parameters
from weed_common.qos import overridable, publisher_qos, sensor_qos
from weed_common.sync import StampSynchronizer, stamp_ns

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


def camera_info_msg(camera: CameraModel, header) -> CameraInfo:
    fields = camera.camera_info_fields()
    msg = CameraInfo(header=header, width=fields['width'], height=fields['height'],
                     distortion_model=fields['distortion_model'])
    msg.d, msg.k, msg.r, msg.p = fields['d'], fields['k'], fields['r'], fields['p']
    return msg


class RectifyNode(Node):
    def __init__(self) -> None:
        super().__init__('rectify')
        self.params = declare_parameters(self, PARAMETERS)
        self.sync = StampSynchronizer(2, int(self.params['sync_tolerance_s'] * 1e9), self.params['queue_size'])
        self.infos: dict[str, CameraInfo | None] = {side: None for side in SIDES}
        self.rectifier: StereoRectifier | None = None
        self.rectifier_key: tuple | None = None
        self.diagnostics = NodeDiagnostics(self)
        self.image_publishers = {side: self.create_publisher(Image, f'{side}/image_rect', publisher_qos(),
                                                             qos_overriding_options=overridable())
                                 for side in SIDES}
        self.info_publishers = {side: self.create_publisher(CameraInfo, f'{side}/camera_info_rect', publisher_qos(),
                                                            qos_overriding_options=overridable())
                                for side in SIDES}
        for index, side in enumerate(SIDES):
            self.create_subscription(Image, f'{side}/image_raw', self._image_callback(index), sensor_qos(depth=5),
                                     qos_overriding_options=overridable())
            self.create_subscription(CameraInfo, f'{side}/camera_info', self._info_callback(side),
                                     sensor_qos(depth=1), qos_overriding_options=overridable())
        self.get_logger().info('rectifying left/image_raw + right/image_raw with their camera_info')

    def _info_callback(self, side: str):
        def on_info(msg: CameraInfo) -> None:
            self.infos[side] = msg
        return on_info

    def _image_callback(self, index: int):
        def on_image(msg: Image) -> None:
            self.diagnostics.count(f'{SIDES[index]} images in')
            paired = self.sync.add(index, stamp_ns(msg.header), msg)
            self._report_drops()
            if paired is not None:
                self.on_pair(*paired[1])
        return on_image

    def _report_drops(self) -> None:
        new = self.sync.take_drops()
        if new:
            self.diagnostics.error('unpaired frames dropped', f'dropped {new} frame(s) without a partner of '
                                   f'matching stamp ({self.sync.counters.dropped} so far)')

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
        for side, msg, pixels, camera in zip(SIDES, (left, right), rectified, rectifier.rectified_cameras()):
            self.image_publishers[side].publish(numpy_to_image(pixels, msg.encoding, msg.header))
            self.info_publishers[side].publish(camera_info_msg(camera, msg.header))
        self.diagnostics.count('pairs out')
        self.diagnostics.latency(stamp_ns(left.header))
        self.diagnostics.set_value('compute (ms)', f'{(time.perf_counter() - started) * 1000:.1f}')


main = main_for(RectifyNode)
