"""Stereo calibration on OpenCV's real chessboard pairs and on a rendered ChArUco rig."""
from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from stereo_depth import calibration_cli
from stereo_depth.calibration import (calibrate_stereo, CameraModel, CharucoBoardSpec, Chessboard, load_calibration,
                                      save_calibration)

SQUARE_M = 0.025  # the sample board's real square size is not published; any value scales T alike
BOARD = Chessboard(9, 6, SQUARE_M)


def chessboard_pairs(folder: Path) -> list[tuple[str, np.ndarray, np.ndarray]]:
    lefts = sorted(folder.glob('left*.jpg'))
    return [(p.stem, cv2.imread(str(p), cv2.IMREAD_GRAYSCALE),
             cv2.imread(str(p.with_name(p.name.replace('left', 'right'))), cv2.IMREAD_GRAYSCALE)) for p in lefts]


@pytest.fixture(scope='module')
def pairs(shared_data):
    return chessboard_pairs(shared_data / 'stereo-calib-chessboard')


@pytest.fixture(scope='module')
def calibration(pairs):
    return calibrate_stereo(pairs, BOARD)


def opencv_reference(pairs):
    """Plain OpenCV, default flags: each camera alone, then cv2.stereoCalibrate (fixed intrinsics)."""
    grid = np.zeros((54, 3), np.float32)
    grid[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2) * SQUARE_M
    objects, lefts, rights = [], [], []
    for _, left, right in pairs:
        found_l, corners_l = cv2.findChessboardCorners(left, (9, 6))
        found_r, corners_r = cv2.findChessboardCorners(right, (9, 6))
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
        objects.append(grid)
        lefts.append(cv2.cornerSubPix(left, corners_l, (11, 11), (-1, -1), criteria))
        rights.append(cv2.cornerSubPix(right, corners_r, (11, 11), (-1, -1), criteria))
        assert found_l and found_r
    _, k1, d1, _, _ = cv2.calibrateCamera(objects, lefts, (640, 480), None, None)
    _, k2, d2, _, _ = cv2.calibrateCamera(objects, rights, (640, 480), None, None)
    rms, k1, _, k2, _, _, translation, _, _ = cv2.stereoCalibrate(objects, lefts, rights, k1, d1, k2, d2, (640, 480))
    return rms, k1, k2, translation


def test_real_chessboard_pairs_calibrate_like_plain_opencv(calibration, pairs):
    assert len(calibration.per_view_errors_px) == 13 and calibration.skipped == ()
    assert calibration.rms_px < 0.6  # measured 0.445 px (joint refinement); plain OpenCV gives 0.448 px
    rms, k1, k2, translation = opencv_reference(pairs)
    assert calibration.rms_px <= rms + 1e-6  # refining the intrinsics jointly can only lower the RMS
    # Tolerance 1 %: measured differences 0.06 % in fx and 0.2 % in baseline (83.45 vs 83.61 mm).
    assert calibration.left.k[0, 0] == pytest.approx(k1[0, 0], rel=0.01)
    assert calibration.right.k[0, 0] == pytest.approx(k2[0, 0], rel=0.01)
    assert calibration.stereo.baseline_m == pytest.approx(np.linalg.norm(translation), rel=0.01)
    assert calibration.stereo.baseline_m == pytest.approx(np.linalg.norm(calibration.translation), rel=1e-6)


def test_ros_layout_and_baseline_sign(calibration):
    left_p, right_p = calibration.left.p, calibration.right.p
    assert left_p[0, 3] == 0.0
    assert right_p[0, 3] < 0  # right P[3] = -fx * B with B > 0
    assert right_p[0, 3] == pytest.approx(-calibration.stereo.fx * calibration.stereo.baseline_m)
    assert calibration.stereo.baseline_m > 0 and calibration.translation[0] < 0  # X_r = R X_l + T: right is at +x
    assert left_p[1, 2] == right_p[1, 2]  # one rectified image row for both views


def test_yaml_files_are_camera_calibration_parsers_format_and_load_back(calibration, tmp_path):
    files = save_calibration(calibration, tmp_path)
    assert [f.name for f in files] == ['left.yaml', 'right.yaml', 'stereo.yaml']
    right = yaml.safe_load((tmp_path / 'right.yaml').read_text())
    assert set(right) == {'image_width', 'image_height', 'camera_name', 'camera_matrix', 'distortion_model',
                          'distortion_coefficients', 'rectification_matrix', 'projection_matrix'}
    assert (right['image_width'], right['image_height'], right['camera_name']) == (640, 480, 'right')
    assert right['projection_matrix']['rows'] == 3 and right['projection_matrix']['cols'] == 4
    assert right['distortion_model'] == 'plumb_bob' and len(right['distortion_coefficients']['data']) == 5
    summary = yaml.safe_load((tmp_path / 'stereo.yaml').read_text())
    assert summary['baseline_m'] == pytest.approx(calibration.stereo.baseline_m)
    assert set(summary['per_view_errors_px']) == set(calibration.per_view_errors_px)
    loaded = load_calibration(tmp_path)
    for original, back in ((calibration.left, loaded.left), (calibration.right, loaded.right)):
        for a, b in ((original.k, back.k), (original.d, back.d), (original.r, back.r), (original.p, back.p)):
            np.testing.assert_allclose(a, b, rtol=1e-12)
    assert loaded.rms_px == calibration.rms_px
    assert loaded.stereo.baseline_m == pytest.approx(calibration.stereo.baseline_m)


def test_camera_info_fields_round_trip(calibration):
    fields = calibration.right.camera_info_fields()
    assert len(fields['k']) == 9 and len(fields['r']) == 9 and len(fields['p']) == 12
    back = CameraModel.from_camera_info_fields(**fields, name='right')
    np.testing.assert_array_equal(back.p, calibration.right.p)
    with pytest.raises(ValueError, match='P has 11 values'):
        CameraModel.from_camera_info_fields(**{**fields, 'p': fields['p'][:11]})
    with pytest.raises(ValueError, match='not calibrated'):
        CameraModel.from_camera_info_fields(**{**fields, 'k': [0.0] * 9})


def test_pairs_without_the_board_are_skipped_with_a_message(pairs, caplog):
    blank = np.full((480, 640), 128, np.uint8)
    with caplog.at_level(logging.WARNING):
        result = calibrate_stereo([*pairs[:6], ('blank', pairs[0][1], blank)], BOARD)
    assert result.skipped == ('blank',)
    assert 'blank: skipped, board not found in the right view' in caplog.text
    with pytest.raises(ValueError, match=r'only 2 pair\(s\) show the board.*at least 5 needed'):
        calibrate_stereo([*pairs[:2], ('blank', blank, blank)], BOARD)


def test_swapped_cameras_are_refused(pairs):
    swapped = [(name, right, left) for name, left, right in pairs[:6]]
    with pytest.raises(ValueError, match='swapped'):
        calibrate_stereo(swapped, BOARD)


def render_view(board_image: np.ndarray, pixels_per_metre: float, margin: int, k: np.ndarray,
                rotation: np.ndarray, translation: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The board image as a camera with intrinsics k sees it at pose (rotation, translation), no distortion."""
    # Board image pixel (u, v) -> board point ((u + 0.5 - margin) / ppm, (v + 0.5 - margin) / ppm, 0) in metres.
    to_metres = np.array([[1 / pixels_per_metre, 0, (0.5 - margin) / pixels_per_metre],
                          [0, 1 / pixels_per_metre, (0.5 - margin) / pixels_per_metre], [0, 0, 1]])
    homography = k @ np.column_stack([rotation[:, 0], rotation[:, 1], translation]) @ to_metres
    return cv2.warpPerspective(board_image, homography, size, flags=cv2.INTER_AREA, borderValue=90)


def test_charuco_board_on_a_rendered_rig_recovers_its_geometry():
    spec = CharucoBoardSpec(7, 5, 0.03, 0.022, 'DICT_4X4_50')
    pixels_per_square, margin = 60, 30
    board_image = spec.board.generateImage((7 * pixels_per_square + 2 * margin, 5 * pixels_per_square + 2 * margin),
                                           marginSize=margin)
    k = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    rig_rotation = cv2.Rodrigues(np.array([0.0, 0.02, 0.0]))[0]
    rig_translation = np.array([-0.06, 0.0, 0.0])  # right camera 60 mm to the right
    views = []
    for i, (rx, ry, rz) in enumerate([(0.0, 0.0, 0.0), (0.35, 0.0, 0.1), (-0.35, 0.1, 0.0), (0.0, 0.4, -0.1),
                                      (0.1, -0.4, 0.2), (0.3, 0.3, 0.0), (-0.25, -0.3, -0.2)]):
        rotation = cv2.Rodrigues(np.array([rx, ry, rz]))[0]
        # Put the board's centre at 0.45 m in front of the point between the two cameras.
        centre = np.array([0.105, 0.075, 0.0])
        translation = np.array([0.03, 0.0, 0.45]) - rotation @ centre
        left = render_view(board_image, pixels_per_square / 0.03, margin, k, rotation, translation, (640, 480))
        right = render_view(board_image, pixels_per_square / 0.03, margin, k, rig_rotation @ rotation,
                            rig_rotation @ translation + rig_translation, (640, 480))
        views.append((f'view{i}', left, right))
    result = calibrate_stereo(views, spec)
    assert result.skipped == ()
    # Measured: RMS 0.171 px, fx 601.3 / 603.6 px (true 600), baseline 59.82 mm (true 60); tolerance 1 %.
    assert result.rms_px < 0.3
    assert result.left.k[0, 0] == pytest.approx(600.0, rel=0.01)
    assert result.right.k[0, 0] == pytest.approx(600.0, rel=0.01)
    assert result.stereo.baseline_m == pytest.approx(0.06, rel=0.01)
    assert result.right.p[0, 3] < 0


def test_command_writes_the_three_files(shared_data, tmp_path, capsys):
    folder = shared_data / 'stereo-calib-chessboard'
    status = calibration_cli.main(['--left', str(folder / 'left0*.jpg'), '--right', str(folder / 'right0*.jpg'),
                                   '--inner-corners', '9x6', '--square-size', '0.025', '--output', str(tmp_path)])
    out = capsys.readouterr().out
    assert status == 0, out
    assert '9 pairs used, 0 skipped' in out and 'baseline' in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ['left.yaml', 'right.yaml', 'stereo.yaml']


def test_command_errors_are_one_clear_line(tmp_path, capsys):
    assert calibration_cli.main(['--left', str(tmp_path / 'none*.png'), '--right', str(tmp_path / 'r*.png'),
                                 '--inner-corners', '9x6', '--square-size', '0.025', '--output', str(tmp_path)]) == 2
    assert 'no images match' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        calibration_cli.main(['--help'])
    assert '--inner-corners' in capsys.readouterr().out
