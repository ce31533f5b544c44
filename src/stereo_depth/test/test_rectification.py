"""Rectification maps from a calibration and from CameraInfo fields, on a real pair."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from stereo_depth.calibration import CameraModel, load_calibration
from stereo_depth.rectification import RectifyMap, StereoRectifier

# Written by `stereo-calibrate --inner-corners 9x6 --square-size 0.025` on the shared stereo-calib-chessboard pairs.
CALIBRATION = Path(__file__).parent / 'data' / 'calib'


@pytest.fixture(scope='module')
def calibration():
    return load_calibration(CALIBRATION)


def corners(image: np.ndarray) -> np.ndarray:
    found, points = cv2.findChessboardCorners(image, (9, 6))
    assert found
    return cv2.cornerSubPix(image, points, (11, 11), (-1, -1),
                            (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)).reshape(-1, 2)


def test_rectified_pair_has_row_aligned_corners(calibration, shared_data):
    folder = shared_data / 'stereo-calib-chessboard'
    left = cv2.imread(str(folder / 'left03.jpg'), cv2.IMREAD_GRAYSCALE)
    right = cv2.imread(str(folder / 'right03.jpg'), cv2.IMREAD_GRAYSCALE)
    raw_offset = np.abs(corners(left)[:, 1] - corners(right)[:, 1]).mean()
    rect_left, rect_right = StereoRectifier.from_calibration(calibration).rectify(left, right)
    assert rect_left.shape == left.shape and rect_left.dtype == np.uint8
    rect_l, rect_r = corners(rect_left), corners(rect_right)
    # Measured: mean vertical offset of the 54 corners 13.2 px raw, 0.10 px rectified (largest 0.28 px).
    assert raw_offset > 10.0
    assert np.abs(rect_l[:, 1] - rect_r[:, 1]).mean() < 0.3
    assert np.abs(rect_l[:, 1] - rect_r[:, 1]).max() < 0.8
    assert (rect_l[:, 0] - rect_r[:, 0]).min() > 0  # positive disparity: x_right = x_left - d


def test_maps_from_camera_info_fields_equal_those_from_the_calibration(calibration):
    from_fields = [RectifyMap.for_camera(CameraModel.from_camera_info_fields(**camera.camera_info_fields()))
                   for camera in (calibration.left, calibration.right)]
    rectifier = StereoRectifier.from_calibration(calibration)
    for direct, via_fields in zip((rectifier.left, rectifier.right), from_fields):
        np.testing.assert_array_equal(direct.map1, via_fields.map1)
        np.testing.assert_array_equal(direct.map2, via_fields.map2)


def test_rectified_cameras_are_distortion_free_with_k_from_p(calibration):
    stereo = StereoRectifier.from_calibration(calibration).stereo
    for side, raw in (('left', calibration.left), ('right', calibration.right)):
        info = stereo.camera_info_fields(side)
        assert info['d'] == [0.0] * 5 and info['r'] == np.eye(3).ravel().tolist()
        np.testing.assert_allclose(np.reshape(info['k'], (3, 3)), raw.p[:, :3], rtol=1e-12)
        np.testing.assert_allclose(np.reshape(info['p'], (3, 4)), raw.p, rtol=1e-12)
    assert stereo.projection('left')[0, 3] == 0 and stereo.projection('right')[0, 3] < 0


def test_an_identity_calibration_leaves_images_unchanged():
    k = np.array([[100.0, 0, 40], [0, 100.0, 30], [0, 0, 1]])
    camera = CameraModel(80, 60, k, np.zeros(5), np.eye(3), np.hstack([k, np.zeros((3, 1))]))
    image = np.random.default_rng(0).integers(0, 255, (60, 80, 3), dtype=np.uint8)
    np.testing.assert_array_equal(RectifyMap.for_camera(camera).apply(image), image)


def test_images_of_another_size_are_refused(calibration):
    rectifier = StereoRectifier.from_calibration(calibration)
    with pytest.raises(ValueError, match='left image is 320x240, its calibration is for 640x480'):
        rectifier.rectify(np.zeros((240, 320), np.uint8), np.zeros((240, 320), np.uint8))
