"""OAK-D-SR conversions on depthai's own host-side objects: no device needed."""
from __future__ import annotations

from dataclasses import astuple
import datetime

import cv2
import depthai as dai
import numpy as np
import pytest

from stereo_depth import oakd

S = dai.CameraBoardSocket
# An OAK-D-SR-like calibration at 1280x800: fx about 760 px, 20 mm baseline.
K_LEFT = [[758.0, 0.0, 641.5], [0.0, 757.0, 402.0], [0.0, 0.0, 1.0]]
K_RIGHT = [[762.0, 0.0, 636.0], [0.0, 761.0, 398.0], [0.0, 0.0, 1.0]]


def small_rotation(degrees_about_y: float) -> np.ndarray:
    return cv2.Rodrigues(np.array([0.0, np.radians(degrees_about_y), 0.0]))[0]


def make_calibration(translation_cm=(-2.0, 0.0, 0.0), rotation=np.eye(3), left=S.CAM_B, right=S.CAM_C):
    """A CalibrationHandler filled as a device's EEPROM is: extrinsics left -> right in cm."""
    calibration = dai.CalibrationHandler()
    for socket, k in ((left, K_LEFT), (right, K_RIGHT)):
        calibration.setCameraIntrinsics(socket, k, dai.Size2f(1280, 800))
        calibration.setDistortionCoefficients(socket, [0.0] * 14)
    calibration.setCameraExtrinsics(left, right, np.asarray(rotation).tolist(), list(translation_cm),
                                    [-2.0, 0.0, 0.0])
    # Rectifying rotations: the left one turns the baseline onto the x axis.
    r1 = np.eye(3)
    calibration.setStereoLeft(left, r1.tolist())
    calibration.setStereoRight(right, (r1 @ np.asarray(rotation).T).tolist())
    return calibration


def host_frame(kind: dai.ImgFrame.Type, width: int, height: int, data: np.ndarray, stride: int | None = None):
    frame = dai.ImgFrame()
    frame.setWidth(width)
    frame.setHeight(height)
    frame.setType(kind)
    if stride is not None:
        frame.setStride(stride)
    frame.setData(np.ascontiguousarray(data, np.uint8).ravel())
    frame.setSequenceNum(42)
    frame.setTimestamp(datetime.timedelta(seconds=12, microseconds=345_678))
    return frame


# --- calibration -> rectified geometry -------------------------------------------------

def test_rectified_geometry_uses_the_right_intrinsics_and_a_positive_baseline_in_metres():
    geometry = oakd.rectified_stereo(make_calibration(), 1280, 800)
    np.testing.assert_allclose(geometry.camera_matrix, K_RIGHT)
    assert geometry.baseline_m == pytest.approx(0.020, abs=1e-6)  # 2.0 cm stored -> 0.020 m
    left, right = geometry.projection('left'), geometry.projection('right')
    np.testing.assert_allclose(left[:, :3], K_RIGHT)
    np.testing.assert_allclose(right[:, :3], K_RIGHT)
    assert left[0, 3] == 0.0
    # Standard ROS layout: right Tx = -fx * B, negative; -Tx/fx gives the baseline back.
    assert right[0, 3] == pytest.approx(-762.0 * 0.020, rel=1e-6)
    assert right[0, 3] < 0
    assert -right[0, 3] / right[0, 0] == pytest.approx(0.020, abs=1e-6)
    assert right[1, 3] == right[2, 3] == 0.0


def test_the_baseline_sign_triangulates_a_point_at_its_true_depth():
    # A point 0.30 m ahead of the left camera; its disparity from the two P must give Z back.
    geometry = oakd.rectified_stereo(make_calibration(), 1280, 800)
    point = np.array([0.05, -0.02, 0.30, 1.0])
    x_left = geometry.projection('left') @ point
    x_right = geometry.projection('right') @ point
    disparity = x_left[0] / x_left[2] - x_right[0] / x_right[2]
    assert disparity == pytest.approx(762.0 * 0.020 / 0.30)  # 50.8 px, positive (d = x_l - x_r)
    assert geometry.depth_from_disparity(disparity) == pytest.approx(0.30)


def test_intrinsics_scale_to_the_output_resolution():
    geometry = oakd.rectified_stereo(make_calibration(), 640, 400)
    fx, fy, cx, cy = geometry.fx, geometry.fy, geometry.cx, geometry.cy
    assert (fx, fy, cx, cy) == pytest.approx((381.0, 380.5, 318.0, 199.0))  # half of 1280x800's
    assert geometry.projection('right')[0, 3] == pytest.approx(-381.0 * 0.020)
    assert geometry.baseline_m == pytest.approx(0.020, abs=1e-6)  # the baseline does not scale


def test_a_rotated_pair_keeps_its_calibrated_baseline_length():
    rotation = small_rotation(1.5)
    translation = -rotation @ np.array([2.1, 0.05, -0.02])  # right centre 21 mm to the right, cm in
    geometry = oakd.rectified_stereo(make_calibration(translation, rotation), 1280, 800)
    assert geometry.baseline_m == pytest.approx(np.linalg.norm([0.021, 0.0005, -0.0002]), rel=1e-5)


def test_swapped_sockets_are_refused_rather_than_flipping_every_disparity():
    with pytest.raises(ValueError, match='CAM_C is not to the right of CAM_B'):
        oakd.rectified_stereo(make_calibration(translation_cm=(2.0, 0.0, 0.0)), 1280, 800)


def test_a_calibration_without_the_cameras_is_refused():
    with pytest.raises(ValueError, match='no intrinsics for CAM_B'):
        oakd.rectified_stereo(dai.CalibrationHandler(), 1280, 800)


def test_an_eeprom_json_round_trip_gives_the_same_geometry():
    calibration = dai.CalibrationHandler.fromJson(make_calibration().eepromToJson())
    geometry = oakd.rectified_stereo(calibration, 1280, 800)
    assert geometry.projection('right')[0, 3] == pytest.approx(-762.0 * 0.020, rel=1e-6)


# --- host rectification (the colour path) -------------------------------------------------

# Lens distortion of the 14-coefficient rational model depthai stores (k1 k2 p1 p2 k3 k4 k5 k6 s1-s4 tx ty).
D_LEFT = [-0.11, 0.045, 0.0006, -0.0004, -0.009, 0.012, 0.0, 0.0] + [0.0] * 6
D_RIGHT = [-0.095, 0.038, -0.0005, 0.0007, -0.006, 0.008, 0.0, 0.0] + [0.0] * 6


def distorted_calibration():
    """A tilted, distorted OAK-D-SR-like pair with R1/R2 from cv2.stereoRectify, as a device calibration stores.

    Right camera 20.1 mm to the right, 0.4 mm up and 0.3 mm back, turned 1.2 deg about y, 0.5 deg about x, 0.3 deg
    about z. Extrinsics left -> right (x_right = R x_left + t) in cm, as in the EEPROM.
    """
    rotation = cv2.Rodrigues(np.radians([0.5, 1.2, 0.3]))[0]
    translation_cm = -rotation @ np.array([2.01, -0.04, -0.03])
    r1, r2, *_ = cv2.stereoRectify(np.array(K_LEFT), np.array(D_LEFT), np.array(K_RIGHT), np.array(D_RIGHT),
                                   (1280, 800), rotation, translation_cm.reshape(3, 1), flags=0)
    calibration = dai.CalibrationHandler()
    for socket, k, d in ((S.CAM_B, K_LEFT, D_LEFT), (S.CAM_C, K_RIGHT, D_RIGHT)):
        calibration.setCameraIntrinsics(socket, k, dai.Size2f(1280, 800))
        calibration.setDistortionCoefficients(socket, d)
    calibration.setCameraExtrinsics(S.CAM_B, S.CAM_C, rotation.tolist(), translation_cm.tolist(), [-2.0, 0.0, 0.0])
    calibration.setStereoLeft(S.CAM_B, r1.tolist())
    calibration.setStereoRight(S.CAM_C, r2.tolist())
    return calibration, rotation, translation_cm / 100.0


def spot_scene(geometry):
    """35 points on a 7x5 grid of directions, depths 0.2-0.8 m along the rectified left optical axis (m)."""
    slopes_x, slopes_y = np.meshgrid(np.linspace(-0.45, 0.45, 7), np.linspace(-0.3, 0.3, 5))
    depths = np.resize([0.2, 0.3, 0.45, 0.6, 0.8], slopes_x.size)
    return np.column_stack([slopes_x.ravel() * depths, slopes_y.ravel() * depths, depths])


def render_spots(pixels, width, height, sigma=1.5):
    """A uint8 rgb image of Gaussian spots (peak 250) centred on the sub-pixel `pixels` (N x 2)."""
    image = np.zeros((height, width), np.float64)
    rows, columns = np.mgrid[0:height, 0:width]
    for u, v in pixels:
        window = (np.abs(columns - u) < 6 * sigma) & (np.abs(rows - v) < 6 * sigma)
        image[window] += 250.0 * np.exp(-((columns[window] - u) ** 2 + (rows[window] - v) ** 2) / (2 * sigma ** 2))
    return np.repeat(np.rint(np.minimum(image, 255)).astype(np.uint8)[..., None], 3, axis=2)


def spot_centres(image, near, radius=5):
    """Intensity-weighted centre of the spot within `radius` px of each of `near` (N x 2), from channel 0."""
    centres = []
    for u, v in np.rint(near).astype(int):
        patch = image[v - radius:v + radius + 1, u - radius:u + radius + 1, 0].astype(np.float64)
        dv, du = np.mgrid[-radius:radius + 1, -radius:radius + 1]
        centres.append((u + (patch * du).sum() / patch.sum(), v + (patch * dv).sum() / patch.sum()))
    return np.array(centres)


@pytest.mark.parametrize('width,height', [(1280, 800), (640, 400)])
def test_host_rectified_points_share_rows_and_give_their_depth_back(width, height):
    calibration, rotation, translation_m = distorted_calibration()
    rectifier = oakd.host_rectifier(calibration, width, height)
    geometry = oakd.rectified_stereo(calibration, width, height)
    scene_rectified = spot_scene(geometry)
    # The same points in each raw camera's frame, imaged through its own scaled intrinsics and distortion.
    scene_left = scene_rectified @ oakd.rectifying_rotations(calibration)[0]  # R1^T applied to each row
    raw, raw_pixels = {}, {}
    for side, socket, d, r, t in (('left', S.CAM_B, D_LEFT, np.eye(3), np.zeros(3)),
                                  ('right', S.CAM_C, D_RIGHT, rotation, translation_m)):
        k = np.array(calibration.getCameraIntrinsics(socket, width, height))
        raw_pixels[side] = cv2.projectPoints(scene_left, cv2.Rodrigues(r)[0], t, k, np.array(d))[0].reshape(-1, 2)
        raw[side] = render_spots(raw_pixels[side], width, height)
    # Where the rectified geometry (the published CameraInfo) says each point is.
    homogeneous = np.column_stack([scene_rectified, np.ones(len(scene_rectified))])
    expected = {side: (geometry.projection(side) @ homogeneous.T).T for side in ('left', 'right')}
    expected = {side: p[:, :2] / p[:, 2:] for side, p in expected.items()}
    rectified = dict(zip(('left', 'right'), rectifier.rectify(raw['left'], raw['right'])))
    found = {side: spot_centres(rectified[side], expected[side]) for side in ('left', 'right')}

    row_error = np.abs(found['left'][:, 1] - found['right'][:, 1])
    disparity = found['left'][:, 0] - found['right'][:, 0]
    depth_error = np.abs(geometry.depth_from_disparity(disparity) / scene_rectified[:, 2] - 1)
    # Measured at 1280x800 / 640x400 (disparities 19-77 / 10-38 px): rows within 0.033 / 0.053 px, depth within
    # 0.24 / 0.29 %, spot centres within 0.027 / 0.030 px of where the CameraInfo puts them.
    assert row_error.max() < 0.5
    assert depth_error.max() < 0.01
    assert np.abs(np.concatenate([found[s] - expected[s] for s in found])).max() < 0.1
    # The raw pair is far from row-aligned (measured up to 13.9 / 6.9 px): the check above is not vacuous.
    assert np.abs(raw_pixels['left'][:, 1] - raw_pixels['right'][:, 1]).max() > 1.0


def test_the_host_rectified_cameras_are_the_camera_info_geometry():
    calibration = distorted_calibration()[0]
    device = oakd.rectified_stereo(calibration, 640, 400)
    rectifier = oakd.host_rectifier(calibration, 640, 400)
    np.testing.assert_allclose(astuple(rectifier.stereo), astuple(device), rtol=1e-12)
    np.testing.assert_allclose(rectifier.left.camera.p, device.projection('left'))
    np.testing.assert_allclose(rectifier.right.camera.p, device.projection('right'))


def test_an_nv12_frame_becomes_a_rectified_rgb8_image_with_its_colours():
    bgr = np.zeros((400, 640, 3), np.uint8)
    bgr[:, :320] = (40, 160, 60)  # green soil-and-leaf tone on the left half, orange on the right
    bgr[:, 320:] = (30, 120, 230)
    frame = dai.ImgFrame()
    frame.setCvFrame(bgr, dai.ImgFrame.Type.NV12)
    pixels, encoding = oakd.frame_to_numpy(frame)
    rectified = oakd.host_rectifier(distorted_calibration()[0], 640, 400).left.apply(pixels)
    assert encoding == 'rgb8' and rectified.shape == (400, 640, 3) and rectified.dtype == np.uint8
    # Away from the colour edge and the border the colours are the source's, in RGB order; the NV12 round trip
    # moves them by a level or two (measured at most 1).
    np.testing.assert_allclose(rectified[150:250, 60:240], np.broadcast_to([60, 160, 40], (100, 180, 3)), atol=6)
    np.testing.assert_allclose(rectified[150:250, 400:580], np.broadcast_to([230, 120, 30], (100, 180, 3)), atol=6)


def test_host_rectification_refuses_a_wrong_size_and_an_unsupported_lens_model():
    rectifier = oakd.host_rectifier(distorted_calibration()[0], 640, 400)
    with pytest.raises(ValueError, match='right image is 1280x800, its calibration is for 640x400'):
        rectifier.right.apply(np.zeros((800, 1280, 3), np.uint8))
    calibration = distorted_calibration()[0]
    calibration.setCameraType(S.CAM_C, dai.CameraModel.Fisheye)
    with pytest.raises(ValueError, match='CAM_C is calibrated with the Fisheye lens model'):
        oakd.host_rectifier(calibration, 640, 400)


# --- frames -------------------------------------------------------------------------------

def test_gray8_with_row_padding_becomes_mono8_without_the_padding():
    rows = np.arange(6 * 8, dtype=np.uint8).reshape(6, 8)  # 5 pixels + 3 padding bytes a row
    pixels, encoding = oakd.frame_to_numpy(host_frame(dai.ImgFrame.Type.GRAY8, 5, 6, rows, stride=8))
    assert encoding == 'mono8'
    np.testing.assert_array_equal(pixels, rows[:, :5])


@pytest.mark.parametrize('kind,encoding', [(dai.ImgFrame.Type.RGB888i, 'rgb8'), (dai.ImgFrame.Type.BGR888i, 'bgr8')])
def test_interleaved_colour_keeps_its_channel_order(kind, encoding):
    image = np.random.default_rng(0).integers(0, 256, (4, 6, 3), dtype=np.uint8)
    pixels, got = oakd.frame_to_numpy(host_frame(kind, 6, 4, image, stride=18))
    assert got == encoding
    np.testing.assert_array_equal(pixels, image)


def test_planar_rgb_is_interleaved():
    image = np.random.default_rng(1).integers(0, 256, (4, 6, 3), dtype=np.uint8)
    planar = np.transpose(image, (2, 0, 1))
    pixels, encoding = oakd.frame_to_numpy(host_frame(dai.ImgFrame.Type.RGB888p, 6, 4, planar, stride=6))
    assert encoding == 'rgb8'
    np.testing.assert_array_equal(pixels, image)


def test_nv12_becomes_rgb8_with_the_colours_of_the_source():
    # depthai builds the NV12 frame from a BGR image itself (setCvFrame); grey and pure red survive the trip.
    bgr = np.zeros((8, 8, 3), np.uint8)
    bgr[:, :4] = 128
    bgr[:, 4:] = (0, 0, 255)
    frame = dai.ImgFrame()
    frame.setCvFrame(bgr, dai.ImgFrame.Type.NV12)
    pixels, encoding = oakd.frame_to_numpy(frame)
    assert encoding == 'rgb8' and pixels.shape == (8, 8, 3)
    np.testing.assert_allclose(pixels[:, :4], 128, atol=3)
    np.testing.assert_allclose(pixels[:, 4:], np.broadcast_to([255, 0, 0], (8, 4, 3)), atol=6)


def test_unsupported_and_truncated_frames_are_refused_with_the_reason():
    with pytest.raises(ValueError, match='unsupported ImgFrame type RAW10'):
        oakd.frame_to_numpy(host_frame(dai.ImgFrame.Type.RAW10, 4, 4, np.zeros(20)))
    with pytest.raises(ValueError, match='cannot hold 4 rows of 4 bytes'):
        oakd.frame_to_numpy(host_frame(dai.ImgFrame.Type.GRAY8, 4, 4, np.zeros(10)))
    with pytest.raises(ValueError, match='empty frame'):
        oakd.frame_to_numpy(host_frame(dai.ImgFrame.Type.GRAY8, 0, 4, np.zeros(0)))


def test_device_disparity_is_scaled_by_the_fractional_bits_and_zero_is_invalid():
    raw = np.array([[0, 8, 404], [760, 1, 0]], dtype='<u2')  # 3 fractional bits
    frame = host_frame(dai.ImgFrame.Type.RAW16, 3, 2, raw.view(np.uint8), stride=6)
    disparity = oakd.disparity_to_numpy(frame, fractional_bits=3)
    assert disparity.dtype == np.float32
    np.testing.assert_array_equal(np.isnan(disparity), raw == 0)
    np.testing.assert_allclose(disparity[raw > 0], [1.0, 50.5, 95.0, 0.125])


def test_frame_stamps_are_whole_nanoseconds_of_the_steady_clock():
    frame = host_frame(dai.ImgFrame.Type.GRAY8, 2, 2, np.zeros(4))
    # No exposure recorded in a host-built frame, so the middle of it is the stamp itself.
    assert oakd.capture_steady_ns(frame) == 12_345_678_000
    assert oakd.timedelta_ns(datetime.timedelta(days=1, microseconds=1)) == 86_400_000_001_000


def test_capture_skew_shows_a_pair_that_is_not_one_capture():
    left = host_frame(dai.ImgFrame.Type.GRAY8, 2, 2, np.zeros(4))
    right = host_frame(dai.ImgFrame.Type.GRAY8, 2, 2, np.zeros(4))
    assert oakd.capture_skew_ns(left, right) == 0
    right.setTimestamp(datetime.timedelta(seconds=12, microseconds=345_678 + 33_333))  # one frame later at 30 fps
    assert oakd.capture_skew_ns(left, right) == oakd.capture_skew_ns(right, left) == 33_333_000


def test_steady_to_ros_clock_applies_the_measured_offset():
    steady = iter(range(1_000, 10**9, 10))  # ticks 10 ns per read
    clock = oakd.SteadyToRosClock(ros_now_ns=lambda: 5_000_000_000, steady_now_ns=lambda: next(steady))
    offset = clock.measure()
    assert offset == 5_000_000_000 - 1_005  # midpoint of the first (steady 1000, ros, steady 1010) bracket
    assert clock.to_ros_ns(2_000) == 2_000 + offset


def test_the_real_steady_clock_is_depthais_frame_clock():
    # dai.Clock.now() is std::chrono::steady_clock, the clock getTimestamp() refers to; on Linux CLOCK_MONOTONIC.
    import time
    difference_ms = abs(oakd.timedelta_ns(dai.Clock.now()) - time.monotonic_ns()) / 1e6
    assert difference_ms < 50  # measured about 0.01 ms


# --- pairing and search -----------------------------------------------------------------

def test_the_pairer_completes_groups_by_sequence_and_drops_the_orphans():
    pairer = oakd.SequencePairer(['left', 'right'])
    assert pairer.add('left', 1, 'L1') is None
    assert pairer.add('left', 2, 'L2') is None
    assert pairer.add('right', 2, 'R2') == {'left': 'L2', 'right': 'R2'}
    assert pairer.dropped == 1  # L1 can never be completed once 2 is
    assert pairer.add('right', 3, 'R3') is None
    assert pairer.add('left', 3, 'L3') == {'left': 'L3', 'right': 'R3'}
    assert pairer.dropped == 1
    with pytest.raises(ValueError, match="unknown stream 'depth'"):
        pairer.add('depth', 4, None)


def test_the_pairer_keeps_a_bounded_backlog():
    pairer = oakd.SequencePairer(['left', 'right'], keep=4)
    for sequence in range(10):
        pairer.add('left', sequence, sequence)
    assert pairer.dropped == 6


def test_search_timeout_comes_from_depthais_variable_when_set(monkeypatch):
    monkeypatch.delenv(oakd.SEARCH_TIMEOUT_ENV, raising=False)
    assert oakd.search_timeout_s(2000) == 2.0
    monkeypatch.setenv(oakd.SEARCH_TIMEOUT_ENV, '500')
    assert oakd.search_timeout_s(2000) == 0.5
    monkeypatch.setenv(oakd.SEARCH_TIMEOUT_ENV, 'soon')
    with pytest.raises(ValueError, match="DEPTHAI_SEARCH_TIMEOUT='soon'"):
        oakd.search_timeout_s(2000)


def test_resolutions_are_the_supported_modes_only():
    assert oakd.parse_resolution('640x400') == (640, 400)
    with pytest.raises(ValueError, match="resolution '1920x1080' is not one of 1280x800, 640x400"):
        oakd.parse_resolution('1920x1080')
