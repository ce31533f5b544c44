"""OAK-D-SR camera node: the rectified stereo pair and its CameraInfo.

Publishes `stereo/left/image_rect`, `stereo/right/image_rect` (sensor_msgs/Image): rgb8
with `colour` (the default: the cameras' colour frames, rectified on the host with maps
built once from the device's stored calibration), mono8 without it (the device's
StereoDepth rectification, whose outputs are grey; see stereo_depth.oakd). Both paths
give the same geometry, so `stereo/left/camera_info` and `stereo/right/camera_info` are
the same for either (rectified: K = P[:3, :3], D = 0, R = I, left P[3] = 0, right
P[3] = -fx*B with B in metres). With publish_device_disparity, the device's own SGBM as
`stereo/device_disparity` (stereo_msgs/DisparityImage, 32FC1, NaN invalid).
All messages of one capture carry the same stamp: the left frame's mid-exposure time
converted from the host steady clock to ROS time. A pair whose two frames were captured
more than half a frame period apart is not published (counted as 'unsynchronised pairs').
"""
from __future__ import annotations

import threading
import time

import depthai as dai
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header
from stereo_msgs.msg import DisparityImage

from stereo_depth import oakd
from stereo_depth.rectification import StereoRectifier
from weed_common.cdr import RegionOfInterest
from weed_common.diagnostics import NodeDiagnostics
from weed_common.images import disparity_bytes, image_bytes
from weed_common.node_main import main_for, StartupError
from weed_common.parameters import declare_parameters, Parameter
from weed_common.qos import overridable, publisher_qos
from weed_common.stereo import RectifiedStereo

PARAMETERS = [
    Parameter('device_id', '', "Device to open: mxid, name or IP address; '' = the first one found.", read_only=True),
    Parameter('search_timeout_ms', 2000, 'How long to search for the device before giving up (ms); '
              'the DEPTHAI_SEARCH_TIMEOUT environment variable, when set, takes precedence.',
              minimum=0, maximum=600000, read_only=True),
    Parameter('resolution', '1280x800', 'Sensor and output size of both cameras.',
              choices=list(oakd.RESOLUTIONS), read_only=True),
    Parameter('fps', 30.0, 'Frame rate of the synchronised pair (frames/s).', minimum=1.0, maximum=60.0,
              read_only=True),
    Parameter('auto_exposure', True, 'Automatic exposure; false uses exposure_us and iso.', read_only=True),
    Parameter('exposure_us', 8000, 'Manual exposure time (microseconds), when auto_exposure is false.',
              minimum=20, maximum=33000, read_only=True),
    Parameter('iso', 400, 'Manual sensitivity (ISO), when auto_exposure is false.', minimum=100, maximum=1600,
              read_only=True),
    Parameter('colour', True, 'Publish the colour pair (rgb8), rectified on the host from the raw colour frames; '
              "false publishes the device's rectified grey pair (mono8).", read_only=True),
    Parameter('publish_device_disparity', False, "Also publish the device's own SGBM disparity on "
              'stereo/device_disparity, for comparison.', read_only=True),
    Parameter('left_frame_id', 'oak_left_camera_optical_frame', 'frame_id of the left images and camera info.',
              read_only=True),
    Parameter('right_frame_id', 'oak_right_camera_optical_frame', 'frame_id of the right images and camera info.',
              read_only=True),
]


def camera_info_msg(geometry: RectifiedStereo, side: str, header: Header) -> CameraInfo:
    """Rectified CameraInfo in the standard ROS layout for `side` ('left' or 'right')."""
    return CameraInfo(header=header, **geometry.camera_info_fields(side))


def device_disparity_bytes(disparity: np.ndarray, geometry: RectifiedStereo, max_disparity_px: float,
                           delta_d: float, header: Header) -> bytes:
    """The serialized DisparityImage (32FC1, d = x_l - x_r, Z = f*T/d) of the left view."""
    return disparity_bytes(disparity.astype(np.float32, copy=False), header, f=geometry.fx, t=geometry.baseline_m,
                           valid_window=RegionOfInterest(width=geometry.width, height=geometry.height),
                           min_disparity=0.0, max_disparity=float(max_disparity_px), delta_d=float(delta_d))


class CameraNode(Node):
    def __init__(self) -> None:
        super().__init__('oak_camera')
        self.params = declare_parameters(self, PARAMETERS)
        width, height = oakd.parse_resolution(self.params['resolution'])
        self.settings = oakd.CameraSettings(
            width=width, height=height, fps=self.params['fps'], auto_exposure=self.params['auto_exposure'],
            exposure_us=self.params['exposure_us'], iso=self.params['iso'],
            device_disparity=self.params['publish_device_disparity'], colour=self.params['colour'])
        self.rectifier: StereoRectifier | None = None
        self.device: dai.Device | None = None
        self.streams: oakd.StereoStreams | None = None
        try:
            self._open()
        except Exception:
            self._close()  # the node is not constructed, so destroy_node will not run
            raise
        self.clock = oakd.SteadyToRosClock(lambda: self.get_clock().now().nanoseconds)
        self.diagnostics = NodeDiagnostics(self, hardware_id=self.device.getDeviceId())
        self.diagnostics.set_value('device', f'{self.device.getDeviceId()} ({self.device.getProductName()})')
        images = 'rgb8, host-rectified' if self.rectifier else 'mono8, device-rectified'
        self.diagnostics.set_value('images', images)
        qos = {'qos_profile': publisher_qos(depth=2), 'qos_overriding_options': overridable()}
        self.image_publishers = {side: self.create_publisher(Image, f'stereo/{side}/image_rect', **qos)
                                 for side in ('left', 'right')}
        self.info_publishers = {side: self.create_publisher(CameraInfo, f'stereo/{side}/camera_info', **qos)
                                for side in ('left', 'right')}
        self.disparity_publisher = (self.create_publisher(DisparityImage, 'stereo/device_disparity', **qos)
                                    if self.streams.disparity is not None else None)
        self.create_timer(1.0, self._report_temperature)
        self._running = threading.Event()
        self._running.set()
        self._reader = threading.Thread(target=self._read_loop, name='oak-reader', daemon=True)
        self._reader.start()
        self.get_logger().info(
            f'{self.device.getDeviceId()} streaming {width}x{height} at {self.settings.fps:g} fps '
            f'({images}), '
            f'fx {self.geometry.fx:.1f} px, baseline {self.geometry.baseline_m * 1000:.2f} mm')

    def _open(self) -> None:
        try:
            timeout_s = oakd.search_timeout_s(self.params['search_timeout_ms'])
            info = oakd.find_device(self.params['device_id'], timeout_s)
        except (oakd.DeviceNotFound, ValueError) as exc:
            raise StartupError(str(exc)) from None
        try:
            self.device = dai.Device(info)
            calibration = self.device.readCalibration()
        except RuntimeError as exc:
            raise StartupError(f'cannot open OAK device {info.getDeviceId()}: {exc}') from None
        size = (self.settings.width, self.settings.height)
        try:
            self.geometry = oakd.rectified_stereo(calibration, *size)
            if self.settings.colour:
                self.rectifier = oakd.host_rectifier(calibration, *size)
        except (ValueError, RuntimeError) as exc:
            raise StartupError(f'unusable stereo calibration on {info.getDeviceId()}: {exc}') from None
        try:
            self.streams = oakd.start_pipeline(self.device, self.settings)
        except RuntimeError as exc:
            raise StartupError(f'cannot start the stereo pipeline on {info.getDeviceId()}: {exc}') from None

    def _read_loop(self) -> None:
        queues = self.streams.queues()
        pairer = oakd.SequencePairer(list(queues))
        reported_drops = 0
        while self._running.is_set():
            received = False
            try:
                for name, queue in queues.items():
                    for message in queue.tryGetAll():
                        received = True
                        group = pairer.add(name, message.getSequenceNum(), message)
                        if group is not None:
                            self._publish(group)
            except dai.MessageQueue.QueueException:
                return  # closed at shutdown
            except (ValueError, RuntimeError) as exc:
                self.diagnostics.error('frame errors', f'skipped a frame: {exc}')
            if pairer.dropped > reported_drops:
                self.diagnostics.count('dropped', pairer.dropped - reported_drops)
                reported_drops = pairer.dropped
            if not received:
                time.sleep(0.002)

    def _publish(self, group: dict[str, dai.ImgFrame]) -> None:
        skew_ns = oakd.capture_skew_ns(group['left'], group['right'])
        if skew_ns > 0.5e9 / self.settings.fps:
            sequence = group['left'].getSequenceNum()
            self.diagnostics.error('unsynchronised pairs', f'left and right of sequence {sequence} were captured '
                                   f'{skew_ns / 1e6:.1f} ms apart; not published')
            return
        stamp_ns = self.clock.to_ros_ns(oakd.capture_steady_ns(group['left']))
        (left, left_encoding), (right, right_encoding) = map(oakd.frame_to_numpy, (group['left'], group['right']))
        if self.rectifier is not None:
            left, right = self.rectifier.rectify(left, right)
        for side, pixels, encoding, frame_id in (('left', left, left_encoding, self.params['left_frame_id']),
                                                 ('right', right, right_encoding, self.params['right_frame_id'])):
            header = Header(frame_id=frame_id)
            header.stamp.sec, header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
            self.image_publishers[side].publish(image_bytes(pixels, encoding, header))
            self.info_publishers[side].publish(camera_info_msg(self.geometry, side, header))
            if side == 'left' and self.disparity_publisher is not None:
                disparity = oakd.disparity_to_numpy(group['disparity'], self.streams.fractional_bits)
                self.disparity_publisher.publish(device_disparity_bytes(
                    disparity, self.geometry, self.streams.max_disparity_px,
                    2.0 ** -self.streams.fractional_bits, header))
        self.diagnostics.count('stereo pairs out')
        self.diagnostics.latency(stamp_ns)

    def _report_temperature(self) -> None:
        try:
            self.diagnostics.set_value('chip temperature (C)', f'{self.device.getChipTemperature().average:.1f}')
        except RuntimeError as exc:
            self.diagnostics.error('device errors', f'device not answering: {exc}')

    def _close(self) -> None:
        if self.streams is not None:
            self.streams.pipeline.stop()
            self.streams = None
        if self.device is not None:
            self.device.close()
            self.device = None

    def destroy_node(self) -> None:
        self._running.clear()
        self._reader.join(timeout=2.0)
        self._close()
        super().destroy_node()


main = main_for(CameraNode)
