"""OAK-D-SR on depthai 3.x without ROS: device search, the pipeline, frames and calibration.

The OAK-D-SR has two colour OV9782 sensors, CAM_B (left) and CAM_C (right), 20 mm
apart, hardware-synchronised. Two ways to a rectified pair (`CameraSettings.colour`):

- colour (the default): each camera's NV12 output comes to the host raw and is
  rectified there (`host_rectifier`, OpenCV maps built once from the device's stored
  calibration), published rgb8. The detector is trained on colour images, as in the paper.
- grey: the device's StereoDepth engine rectifies; its rectified outputs are GRAY8 on
  the OAK-D-SR's RVC2 chip (the stereo engine works on luma), published mono8.

Both give the same geometry: the stereo-right camera's intrinsics, scaled to the output
size, as the common camera matrix of both rectified images (depthai's rectification:
`initUndistortRectifyMap` of each camera's own intrinsics and distortion, rotations R1/R2
from the stored calibration, the right camera matrix as the new one for both sides).
`rectified_stereo` rebuilds that geometry (weed_common.stereo's `RectifiedStereo`) from a
`CalibrationHandler`, `rectifying_rotations` the stored R1/R2; `host_camera_models` gives each
raw camera's K, D, R, P in it, and `host_rectifier` their remap tables
(stereo_depth.rectification). The device's own SGBM disparity (optional, for
comparison) needs StereoDepth in either path; in the colour path it is fed a second,
GRAY8 output of the same two Camera nodes (one capture, two outputs), so it sees the
same exposures as the colour pair.

Units: depthai's extrinsics and baselines are centimetres; everything here returns
metres. Times: depthai's `ImgFrame.getTimestamp()` is the capture time on the host's
steady clock (`dai.Clock.now()`), already corrected for the device-host clock offset;
`SteadyToRosClock` maps it to ROS time.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
import datetime
import os
import time

import cv2
import depthai as dai
import numpy as np

from stereo_depth.calibration import CameraModel
from stereo_depth.rectification import StereoRectifier
from weed_common.stereo import RectifiedStereo

LEFT_SOCKET = dai.CameraBoardSocket.CAM_B
RIGHT_SOCKET = dai.CameraBoardSocket.CAM_C
RESOLUTIONS = {'1280x800': (1280, 800), '640x400': (640, 400)}
SEARCH_TIMEOUT_ENV = 'DEPTHAI_SEARCH_TIMEOUT'  # depthai's own variable, milliseconds


class DeviceNotFound(LookupError):
    """No OAK device answered within the search time."""


def parse_resolution(text: str) -> tuple[int, int]:
    """'1280x800' -> (1280, 800); only the OV9782 modes the node supports."""
    if text not in RESOLUTIONS:
        raise ValueError(f"resolution '{text}' is not one of {', '.join(RESOLUTIONS)}")
    return RESOLUTIONS[text]


# --- time ---------------------------------------------------------------------------

def timedelta_ns(delta: datetime.timedelta) -> int:
    """A timedelta as integer nanoseconds (exact: timedelta holds whole microseconds)."""
    return ((delta.days * 86_400 + delta.seconds) * 1_000_000 + delta.microseconds) * 1_000


def capture_steady_ns(frame: dai.ImgFrame) -> int:
    """Middle of the exposure on the host's steady clock, ns.

    The middle is the instant a moving scene is best represented at; depthai shifts
    its end-of-exposure stamp by half the exposure time recorded in the frame.
    """
    return timedelta_ns(frame.getTimestamp(dai.CameraExposureOffset.MIDDLE))


class SteadyToRosClock:
    """Maps host steady-clock times (depthai's frame stamps) to ROS time.

    offset = ros_now - steady_now, sampled as the tightest of a few brackets
    (steady, ros, steady) so the read of one clock sits between two of the other.
    It is re-measured every `refresh_s`, since the ROS (system) clock may be slewed or
    stepped by NTP while the steady clock is not.
    """

    def __init__(self, ros_now_ns: Callable[[], int], steady_now_ns: Callable[[], int] | None = None,
                 refresh_s: float = 1.0, samples: int = 5) -> None:
        self._ros_now_ns = ros_now_ns
        self._steady_now_ns = steady_now_ns or (lambda: timedelta_ns(dai.Clock.now()))
        self._refresh_ns = int(refresh_s * 1e9)
        self._samples = samples
        self._offset_ns = 0
        self._measured_at_ns: int | None = None

    def measure(self) -> int:
        """Measure and keep the offset ros - steady (ns); returns it."""
        best_width, best_offset = None, 0
        for _ in range(self._samples):
            before = self._steady_now_ns()
            ros = self._ros_now_ns()
            after = self._steady_now_ns()
            if best_width is None or after - before < best_width:
                best_width, best_offset = after - before, ros - (before + after) // 2
        self._offset_ns = best_offset
        self._measured_at_ns = self._steady_now_ns()
        return best_offset

    def to_ros_ns(self, steady_ns: int) -> int:
        if self._measured_at_ns is None or self._steady_now_ns() - self._measured_at_ns > self._refresh_ns:
            self.measure()
        return steady_ns + self._offset_ns


# --- frames -------------------------------------------------------------------------

_INTERLEAVED = {dai.ImgFrame.Type.GRAY8: ('mono8', 1), dai.ImgFrame.Type.RAW8: ('mono8', 1),
                dai.ImgFrame.Type.RGB888i: ('rgb8', 3), dai.ImgFrame.Type.BGR888i: ('bgr8', 3)}
_PLANAR = {dai.ImgFrame.Type.RGB888p: 'rgb8', dai.ImgFrame.Type.BGR888p: 'bgr8'}
SUPPORTED_TYPES = [*(t.name for t in _INTERLEAVED), *(t.name for t in _PLANAR), 'NV12']


def _plane(data: np.ndarray, offset: int, rows: int, stride: int, row_bytes: int, what: str) -> np.ndarray:
    end = offset + rows * stride
    if stride < row_bytes or len(data) < end - (stride - row_bytes):
        raise ValueError(f'{what}: {len(data)} bytes cannot hold {rows} rows of {row_bytes} bytes '
                         f'at stride {stride} from offset {offset}')
    padded = np.zeros(end, np.uint8) if len(data) < end else None
    if padded is not None:  # the last row may stop at its pixels, without the stride's padding
        padded[:len(data)] = data
        data = padded
    return data[offset:end].reshape(rows, stride)[:, :row_bytes]


def frame_to_numpy(frame: dai.ImgFrame) -> tuple[np.ndarray, str]:
    """Pixels of an ImgFrame and their ROS encoding: (H, W) mono8 or (H, W, 3) rgb8/bgr8.

    GRAY8/RAW8 -> mono8; RGB888i/BGR888i -> rgb8/bgr8 (a view of the frame's buffer
    where the stride allows); RGB888p/BGR888p (planar) and NV12 are converted to
    interleaved rgb8/bgr8 (a copy). Any other type is refused with ValueError.
    """
    kind, width, height = frame.getType(), frame.getWidth(), frame.getHeight()
    if width <= 0 or height <= 0:
        raise ValueError(f'empty frame ({width}x{height})')
    data = frame.getData()
    stride = frame.getStride() or width
    if kind in _INTERLEAVED:
        encoding, channels = _INTERLEAVED[kind]
        pixels = _plane(data, 0, height, stride, width * channels, kind.name)
        return (pixels if channels == 1 else pixels.reshape(height, width, channels)), encoding
    # Planes may start past the previous plane's rows (device buffers are aligned).
    plane_stride = max(frame.getPlaneStride(0), stride * height)
    if kind in _PLANAR:
        planes = [_plane(data, i * plane_stride, height, stride, width, kind.name) for i in range(3)]
        return np.stack(planes, axis=2), _PLANAR[kind]
    if kind == dai.ImgFrame.Type.NV12:
        if width % 2 or height % 2:
            raise ValueError(f'NV12 frame of odd size {width}x{height}')
        luma = _plane(data, 0, height, stride, width, 'NV12 luma')
        chroma = _plane(data, plane_stride, height // 2, stride, width, 'NV12 chroma')
        return cv2.cvtColorTwoPlane(luma, chroma.reshape(height // 2, width // 2, 2), cv2.COLOR_YUV2RGB_NV12), 'rgb8'
    raise ValueError(f"unsupported ImgFrame type {kind.name} (supported: {', '.join(SUPPORTED_TYPES)})")


def disparity_to_numpy(frame: dai.ImgFrame, fractional_bits: int) -> np.ndarray:
    """The device's disparity frame as (H, W) float32 px, NaN where the device has none.

    RAW16 holds sub-pixel disparity times 2**fractional_bits; RAW8 whole pixels. The
    device writes 0 for pixels it rejected (confidence, left-right check).
    """
    kind = frame.getType()
    if kind not in (dai.ImgFrame.Type.RAW16, dai.ImgFrame.Type.RAW8):
        raise ValueError(f'disparity frame of type {kind.name}; expected RAW16 or RAW8')
    width, height = frame.getWidth(), frame.getHeight()
    itemsize = 2 if kind == dai.ImgFrame.Type.RAW16 else 1
    rows = _plane(frame.getData(), 0, height, frame.getStride() or width * itemsize, width * itemsize, kind.name)
    raw = np.ascontiguousarray(rows).view('<u2' if itemsize == 2 else np.uint8)
    scale = 2.0 ** fractional_bits if itemsize == 2 else 1.0
    disparity = raw.astype(np.float32) / np.float32(scale)
    disparity[raw == 0] = np.nan
    return disparity


# --- calibration --------------------------------------------------------------------

def rectified_stereo(calibration: dai.CalibrationHandler, width: int, height: int,
                     left: dai.CameraBoardSocket = LEFT_SOCKET,
                     right: dai.CameraBoardSocket = RIGHT_SOCKET) -> RectifiedStereo:
    """The rectified geometry the device's StereoDepth produces from `calibration`.

    Both rectified images share the `right` camera's intrinsics, scaled from the calibration's
    resolution to width x height (by depthai's own `getCameraIntrinsics`); the baseline is the
    calibrated (not the design) translation, converted from centimetres to metres, the right
    camera lying at +baseline along the rectified x axis of the left one. Raises ValueError when
    the calibration lacks a camera, or when `right` is not to the right of `left`
    (swapped sockets would flip the sign of every disparity).
    """
    for socket in (left, right):
        if not calibration.hasCameraCalibration(socket):
            raise ValueError(f'the calibration has no intrinsics for {socket.name}')
    camera_matrix = np.array(calibration.getCameraIntrinsics(right, width, height), dtype=np.float64)
    extrinsics = np.array(calibration.getCameraExtrinsics(left, right, False, dai.LengthUnit.METER))
    rotation, translation = extrinsics[:3, :3], extrinsics[:3, 3]
    stored = (calibration.getStereoLeftCameraId(), calibration.getStereoRightCameraId())
    if stored != (left, right):
        raise ValueError(f'the calibration rectifies {stored[0].name}/{stored[1].name} as its stereo pair, '
                         f'not {left.name}/{right.name}')
    r1, _ = rectifying_rotations(calibration)
    # Right optical centre in left camera coordinates, then in the rectified frame.
    right_centre = r1 @ (-rotation.T @ translation)
    baseline = float(np.linalg.norm(translation))
    if baseline <= 0 or right_centre[0] <= 0:
        raise ValueError(f'{right.name} is not to the right of {left.name} in the calibration '
                         f'(its centre is at x = {right_centre[0] * 1000:.1f} mm); swapped sockets?')
    return RectifiedStereo(width, height, camera_matrix[0, 0], camera_matrix[1, 1], camera_matrix[0, 2],
                           camera_matrix[1, 2], baseline)


def rectifying_rotations(calibration: dai.CalibrationHandler) -> tuple[np.ndarray, np.ndarray]:
    """R1, R2 of the calibration's stereo pair: each raw camera's rays into the rectified frame."""
    return (np.array(calibration.getStereoLeftRectificationRotation()),
            np.array(calibration.getStereoRightRectificationRotation()))


def host_camera_models(calibration: dai.CalibrationHandler, width: int, height: int,
                       left: dai.CameraBoardSocket = LEFT_SOCKET,
                       right: dai.CameraBoardSocket = RIGHT_SOCKET) -> tuple[CameraModel, CameraModel]:
    """The raw left/right cameras at width x height as K, D, R, P models, in `rectified_stereo`'s geometry.

    Each side keeps its own intrinsics (scaled by depthai to width x height) and its 14
    rational-model distortion coefficients; R is its rectifying rotation (R1 or R2) and P
    the rectified projection the CameraInfo carries. So `StereoRectifier(*models)` remaps
    raw frames into exactly the images the CameraInfo describes. Raises ValueError as
    `rectified_stereo` does, and for a lens model other than Perspective.
    """
    geometry = rectified_stereo(calibration, width, height, left, right)
    models = []
    for side, socket, rotation in zip(('left', 'right'), (left, right), rectifying_rotations(calibration)):
        lens = calibration.getDistortionModel(socket)
        if lens != dai.CameraModel.Perspective:
            # OpenCV's perspective maps take the rational model; another lens model would need
            # its own map and its own check against the device.
            raise ValueError(f'{socket.name} is calibrated with the {lens.name} lens model; '
                             'host rectification supports Perspective only (use colour:=false)')
        models.append(CameraModel(
            width, height, np.array(calibration.getCameraIntrinsics(socket, width, height), dtype=np.float64),
            np.array(calibration.getDistortionCoefficients(socket), dtype=np.float64), rotation,
            geometry.projection(side), name=side, distortion_model='rational_polynomial'))
    return models[0], models[1]


def host_rectifier(calibration: dai.CalibrationHandler, width: int, height: int) -> StereoRectifier:
    """Remap tables, built once, from raw CAM_B/CAM_C frames to the device's rectified geometry.

    Bilinear; rectified pixels whose ray leaves the raw image are 0, as the device's
    `setRectifyEdgeFillColor(0)` makes them. Any channel count (rgb8 or grey).
    """
    return StereoRectifier(*host_camera_models(calibration, width, height))


# --- device -------------------------------------------------------------------------

def search_timeout_s(default_ms: int) -> float:
    """The device search time: $DEPTHAI_SEARCH_TIMEOUT (ms) when set, else `default_ms`."""
    text = os.environ.get(SEARCH_TIMEOUT_ENV, '').strip()
    if not text:
        return default_ms / 1000.0
    try:
        return max(int(text), 0) / 1000.0
    except ValueError:
        raise ValueError(f'{SEARCH_TIMEOUT_ENV}={text!r} is not a whole number of milliseconds') from None


def find_device(device_id: str, timeout_s: float) -> dai.DeviceInfo:
    """The device named `device_id` (mxid, name or IP; '' = the first one found).

    Polls until `timeout_s` has passed (each depthai scan takes about 0.5 s), then
    raises DeviceNotFound with what was searched and what to do.
    """
    started = time.monotonic()
    while True:
        available = dai.Device.getAllAvailableDevices()
        for info in available:
            if not device_id or device_id in (info.getDeviceId(), info.name):
                return info
        if device_id:
            found, info = dai.Device.getDeviceByIdOrName(device_id)
            if found:
                return info
        elapsed = time.monotonic() - started
        if elapsed >= timeout_s:
            break
        time.sleep(min(0.1, timeout_s - elapsed))
    wanted = f"OAK device '{device_id}'" if device_id else 'OAK device'
    others = ', '.join(f'{i.getDeviceId()} ({i.name})' for i in available)
    raise DeviceNotFound(
        f'no {wanted} found (searched {elapsed:.1f} s); connect one (USB3 cable, or PoE on this network) or '
        f"set device_id to one that is present{f' (found: {others})' if others else ''}; "
        f'{SEARCH_TIMEOUT_ENV} (ms) sets the search time')


@dataclass(frozen=True)
class CameraSettings:
    """What the node asks of the camera; exposure_us/iso only apply when auto_exposure is off.

    colour: raw NV12 pairs for host rectification (rgb8); false: the device-rectified
    GRAY8 pair. device_disparity adds StereoDepth's SGBM to either.
    """

    width: int = 1280
    height: int = 800
    fps: float = 30.0
    auto_exposure: bool = True
    exposure_us: int = 8000
    iso: int = 400
    device_disparity: bool = False
    colour: bool = True


@dataclass
class StereoStreams:
    """Host queues of a started pipeline.

    `left`/`right` deliver raw NV12 frames (colour) or device-rectified GRAY8 frames
    (grey). `disparity` is None unless asked for; `fractional_bits` and
    `max_disparity_px` describe it, and are 0 without StereoDepth in the pipeline.
    """

    pipeline: dai.Pipeline
    left: dai.MessageQueue
    right: dai.MessageQueue
    disparity: dai.MessageQueue | None
    fractional_bits: int = 0
    max_disparity_px: float = 0.0

    def queues(self) -> dict[str, dai.MessageQueue]:
        named = {'left': self.left, 'right': self.right}
        if self.disparity is not None:
            named['disparity'] = self.disparity
        return named


def _stereo_depth(pipeline: dai.Pipeline, left: dai.Node.Output, right: dai.Node.Output) -> dai.node.StereoDepth:
    stereo = pipeline.create(dai.node.StereoDepth).build(left, right)
    stereo.setRectification(True)
    stereo.setRectifyEdgeFillColor(0)
    # Left-right check and left alignment: the disparity is of the left view, as ours are.
    stereo.setLeftRightCheck(True)
    stereo.setDepthAlign(dai.StereoDepthConfig.AlgorithmControl.DepthAlign.RECTIFIED_LEFT)
    stereo.setSubpixel(True)
    return stereo


def start_pipeline(device: dai.Device, settings: CameraSettings) -> StereoStreams:
    """Build and start: CAM_B/CAM_C at the requested size -> host queues, through StereoDepth where needed.

    colour: each camera's NV12 output goes to the host (NV12 is the ISP's own format,
    1.5 bytes a pixel: half of what RGB888i would put on the link). StereoDepth gets GRAY8
    outputs of the same Camera nodes, requested only for the grey pair or the device
    disparity; a Camera node serves several outputs of one capture, so the colour and
    grey frames of a capture share its sequence number and exposure. Queues are small and
    non-blocking: a slow host drops old frames rather than stalling the device.
    """
    pipeline = dai.Pipeline(device)
    size = (settings.width, settings.height)
    colour_outputs, grey_outputs = [], []
    for socket in (LEFT_SOCKET, RIGHT_SOCKET):
        camera = pipeline.create(dai.node.Camera).build(socket, size, settings.fps)
        if not settings.auto_exposure:
            camera.initialControl.setManualExposure(settings.exposure_us, settings.iso)
        if settings.colour:
            colour_outputs.append(camera.requestOutput(size, dai.ImgFrame.Type.NV12, fps=settings.fps))
        if not settings.colour or settings.device_disparity:
            grey_outputs.append(camera.requestOutput(size, dai.ImgFrame.Type.GRAY8, fps=settings.fps))
    stereo = _stereo_depth(pipeline, *grey_outputs) if grey_outputs else None
    left, right = colour_outputs if settings.colour else (stereo.rectifiedLeft, stereo.rectifiedRight)
    streams = StereoStreams(pipeline=pipeline, left=left.createOutputQueue(4, False),
                            right=right.createOutputQueue(4, False), disparity=None)
    if settings.device_disparity:
        config = stereo.initialConfig
        streams.disparity = stereo.disparity.createOutputQueue(4, False)
        streams.fractional_bits = config.getSubpixelFractionalBits()
        streams.max_disparity_px = config.getMaxDisparity() / 2.0 ** streams.fractional_bits
    pipeline.start()
    return streams


def capture_skew_ns(left: dai.ImgFrame, right: dai.ImgFrame) -> int:
    """|left - right| capture time (ns, end of exposure) of two frames paired by sequence number.

    Hardware-synchronised sensors make it microseconds; a camera that skipped or started
    a frame late would pair every frame with its neighbour's, which this exposes.
    """
    return abs(timedelta_ns(left.getTimestamp()) - timedelta_ns(right.getTimestamp()))


# --- pairing ------------------------------------------------------------------------

class SequencePairer:
    """Groups messages of several streams by sequence number.

    The left/right frames (raw colour or device-rectified) and the disparity of one
    capture carry the same sequence number. A group is complete when every stream has delivered it; incomplete groups
    older than a completed one can never complete and are dropped (counted).
    """

    def __init__(self, streams: Sequence[str], keep: int = 8) -> None:
        self._streams = tuple(streams)
        self._keep = keep
        self._pending: dict[int, dict[str, object]] = {}
        self.dropped = 0

    def add(self, stream: str, sequence: int, message: object) -> dict[str, object] | None:
        """Add one message; return the complete group {stream: message} when this completes it."""
        if stream not in self._streams:
            raise ValueError(f"unknown stream '{stream}' (expected one of {self._streams})")
        group = self._pending.setdefault(sequence, {})
        group[stream] = message
        if len(group) < len(self._streams):
            while len(self._pending) > self._keep:
                del self._pending[min(self._pending)]
                self.dropped += 1
            return None
        del self._pending[sequence]
        stale = [s for s in self._pending if s < sequence]
        for old in stale:
            del self._pending[old]
        self.dropped += len(stale)
        return group
