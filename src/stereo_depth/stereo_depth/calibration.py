"""Stereo calibration from chessboard or ChArUco image pairs, and its YAML files.

Conventions (OpenCV and ROS):
- intrinsics K (3x3, px), distortion D (plumb_bob k1 k2 p1 p2 k3);
- extrinsics R, T map left-camera coordinates to right-camera ones: X_r = R X_l + T
  (metres), so a right camera beside the left one has T[0] < 0;
- rectification R1/R2 (rotations into the common rectified frame) and projections
  P1/P2 from cv2.stereoRectify, in the standard ROS layout: left P[3] = 0, right
  P[3] = -fx * B with the baseline B > 0 in metres; the rectified pair they describe is
  weed_common.stereo's `RectifiedStereo` (`StereoCalibration.stereo`).

Output files are ROS camera_calibration_parsers YAML (left.yaml, right.yaml: what a
camera_info_manager or CameraInfo publisher reads) plus stereo.yaml (RMS, per-view
errors, baseline, fx, R, T, Q). Nothing here needs ROS: CameraInfo fields are plain
dicts, converted to messages in the nodes.
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
import logging
from pathlib import Path

import cv2
import numpy as np
import yaml

from weed_common.stereo import RectifiedStereo

log = logging.getLogger(__name__)

SUBPIXEL_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
MIN_CORNERS_PER_VIEW = 8  # fewer common corners make a view's pose ill-determined
DISTORTION_MODELS = {5: 'plumb_bob', 8: 'rational_polynomial'}


@dataclass(frozen=True)
class Detection:
    """Board corners found in one image: ids (N,), image points (N, 2) px, object points (N, 3) m."""

    ids: np.ndarray
    image_points: np.ndarray
    object_points: np.ndarray

    def common(self, other: Detection) -> tuple[Detection, Detection]:
        """Both detections reduced to the corners they share, in the same order."""
        shared, mine, theirs = np.intersect1d(self.ids, other.ids, return_indices=True)
        return (Detection(shared, self.image_points[mine], self.object_points[mine]),
                Detection(shared, other.image_points[theirs], other.object_points[theirs]))


@dataclass(frozen=True)
class Chessboard:
    """A chessboard by its inner corners (columns x rows) and square side in metres."""

    columns: int
    rows: int
    square_m: float

    def __post_init__(self) -> None:
        if self.columns < 3 or self.rows < 3 or self.columns == self.rows:
            # A square board's corner order is ambiguous under rotation, so views could disagree.
            raise ValueError(f'inner corners {self.columns}x{self.rows}: need at least 3x3 and columns != rows')
        if self.square_m <= 0:
            raise ValueError(f'square size {self.square_m} m must be positive')

    def describe(self) -> str:
        return f'chessboard {self.columns}x{self.rows} inner corners, {self.square_m * 1000:.1f} mm squares'

    def detect(self, grey: np.ndarray) -> Detection | None:
        found, corners = cv2.findChessboardCorners(
            grey, (self.columns, self.rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not found:
            return None
        corners = cv2.cornerSubPix(grey, corners, (11, 11), (-1, -1), SUBPIXEL_CRITERIA)
        grid = np.mgrid[0:self.columns, 0:self.rows].T.reshape(-1, 2) * self.square_m
        objects = np.hstack([grid, np.zeros((len(grid), 1))]).astype(np.float32)
        return Detection(np.arange(len(grid)), corners.reshape(-1, 2), objects)


@dataclass(frozen=True)
class CharucoBoardSpec:
    """A ChArUco board: squares (columns x rows), square and marker sides in metres, ArUco dictionary."""

    columns: int
    rows: int
    square_m: float
    marker_m: float
    dictionary: str = 'DICT_4X4_50'
    board: cv2.aruco.CharucoBoard = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.columns < 3 or self.rows < 3:
            raise ValueError(f'ChArUco board of {self.columns}x{self.rows} squares: need at least 3x3')
        if not 0 < self.marker_m < self.square_m:
            raise ValueError(f'marker size {self.marker_m} m must be positive and below the square size '
                             f'{self.square_m} m')
        if not hasattr(cv2.aruco, self.dictionary):
            raise ValueError(f"unknown ArUco dictionary '{self.dictionary}' (e.g. DICT_4X4_50, DICT_5X5_100)")
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        board = cv2.aruco.CharucoBoard((self.columns, self.rows), self.square_m, self.marker_m, dictionary)
        object.__setattr__(self, 'board', board)

    def describe(self) -> str:
        return (f'ChArUco {self.columns}x{self.rows} squares, {self.square_m * 1000:.1f} mm squares, '
                f'{self.marker_m * 1000:.1f} mm markers, {self.dictionary}')

    def detect(self, grey: np.ndarray) -> Detection | None:
        corners, ids, _, _ = cv2.aruco.CharucoDetector(self.board).detectBoard(grey)
        if ids is None or len(ids) < MIN_CORNERS_PER_VIEW:
            return None
        ids = ids.reshape(-1)
        objects = np.asarray(self.board.getChessboardCorners(), np.float32)[ids]
        return Detection(ids, corners.reshape(-1, 2).astype(np.float32), objects)


Board = Chessboard | CharucoBoardSpec


@dataclass(frozen=True)
class CameraModel:
    """One raw camera's calibration as ROS CameraInfo holds it (row-major K, D, R, P)."""

    width: int
    height: int
    k: np.ndarray  # 3x3 intrinsics (px)
    d: np.ndarray  # distortion coefficients
    r: np.ndarray  # 3x3 rectification rotation
    p: np.ndarray  # 3x4 projection in the rectified frame
    name: str = 'camera'
    distortion_model: str = 'plumb_bob'

    def camera_info_fields(self) -> dict:
        """sensor_msgs/CameraInfo field values (lists of floats), for a node to build the message."""
        return {'width': self.width, 'height': self.height, 'distortion_model': self.distortion_model,
                'd': [float(v) for v in self.d], 'k': [float(v) for v in self.k.ravel()],
                'r': [float(v) for v in self.r.ravel()], 'p': [float(v) for v in self.p.ravel()]}

    @classmethod
    def from_camera_info_fields(cls, width: int, height: int, k, d, r, p, distortion_model: str = 'plumb_bob',
                                name: str = 'camera') -> CameraModel:
        """From CameraInfo's K (9), D, R (9), P (12); ValueError naming a malformed field."""
        arrays = {}
        for label, values, count in (('K', k, 9), ('R', r, 9), ('P', p, 12)):
            array = np.asarray(values, np.float64)
            if array.size != count:
                raise ValueError(f'camera_info {label} has {array.size} values, expected {count}')
            arrays[label] = array
        if width <= 0 or height <= 0:
            raise ValueError(f'camera_info size {width}x{height} is empty (not calibrated?)')
        if arrays['K'][0] <= 0 or arrays['P'][0] <= 0:
            raise ValueError('camera_info K or P has no focal length (not calibrated?)')
        return cls(int(width), int(height), arrays['K'].reshape(3, 3), np.asarray(d, np.float64),
                   arrays['R'].reshape(3, 3), arrays['P'].reshape(3, 4), name, distortion_model or 'plumb_bob')

    def to_yaml(self) -> dict:
        """camera_calibration_parsers' YAML layout."""
        def matrix(array: np.ndarray) -> dict:
            array = np.atleast_2d(array)
            return {'rows': array.shape[0], 'cols': array.shape[1], 'data': [float(v) for v in array.ravel()]}

        return {'image_width': self.width, 'image_height': self.height, 'camera_name': self.name,
                'camera_matrix': matrix(self.k), 'distortion_model': self.distortion_model,
                'distortion_coefficients': matrix(self.d.reshape(1, -1)), 'rectification_matrix': matrix(self.r),
                'projection_matrix': matrix(self.p)}

    @classmethod
    def from_yaml(cls, data: dict) -> CameraModel:
        try:
            fields = {key: data[key]['data'] for key in ('camera_matrix', 'distortion_coefficients',
                                                         'rectification_matrix', 'projection_matrix')}
            return cls.from_camera_info_fields(
                data['image_width'], data['image_height'], fields['camera_matrix'],
                fields['distortion_coefficients'], fields['rectification_matrix'], fields['projection_matrix'],
                data.get('distortion_model', 'plumb_bob'), data.get('camera_name', 'camera'))
        except (KeyError, TypeError) as exc:
            raise ValueError(f'not a camera calibration YAML: missing {exc}') from None


@dataclass(frozen=True)
class StereoCalibration:
    left: CameraModel
    right: CameraModel
    rotation: np.ndarray  # 3x3, left camera -> right camera
    translation: np.ndarray  # (3,) metres, left camera -> right camera
    q: np.ndarray  # 4x4 disparity-to-depth matrix of the rectified pair
    rms_px: float
    per_view_errors_px: dict[str, tuple[float, float]]
    skipped: tuple[str, ...] = ()
    board: str = ''

    @property
    def stereo(self) -> RectifiedStereo:
        """The rectified pair the projections P1, P2 describe (intrinsics, baseline along its x axis)."""
        return RectifiedStereo.from_projections(self.left.width, self.left.height, self.left.p, self.right.p)

    def summary(self) -> dict:
        return {'rms_px': self.rms_px, 'baseline_m': self.stereo.baseline_m, 'fx_px': self.stereo.fx,
                'image_width': self.left.width, 'image_height': self.left.height, 'board': self.board,
                'views_used': len(self.per_view_errors_px), 'views_skipped': list(self.skipped),
                'per_view_errors_px': {name: [float(e) for e in errors]
                                       for name, errors in self.per_view_errors_px.items()},
                'rotation': self.rotation.tolist(), 'translation_m': self.translation.tolist(),
                'q': self.q.tolist()}


def _grey(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    return image


def detect_pairs(views: Iterable[tuple[str, np.ndarray, np.ndarray]], board: Board
                 ) -> tuple[list[tuple[str, Detection, Detection]], list[str], tuple[int, int]]:
    """Corners shared by both views of each pair; pairs where the board is missing are skipped, logged."""
    found, skipped, size = [], [], None
    for name, left, right in views:
        if left.shape[:2] != right.shape[:2]:
            raise ValueError(f'{name}: left {left.shape[1]}x{left.shape[0]} and right '
                             f'{right.shape[1]}x{right.shape[0]} images differ in size')
        this_size = (left.shape[1], left.shape[0])
        if size is not None and this_size != size:
            raise ValueError(f"{name}: {this_size[0]}x{this_size[1]} differs from the first pair's "
                             f'{size[0]}x{size[1]}')
        size = this_size
        left_hit, right_hit = board.detect(_grey(left)), board.detect(_grey(right))
        if left_hit is None or right_hit is None:
            missing = ' and '.join(side for side, hit in (('left', left_hit), ('right', right_hit)) if hit is None)
            log.warning('%s: skipped, board not found in the %s view', name, missing)
            skipped.append(name)
            continue
        left_hit, right_hit = left_hit.common(right_hit)
        if len(left_hit.ids) < MIN_CORNERS_PER_VIEW:
            log.warning('%s: skipped, only %d corners seen in both views', name, len(left_hit.ids))
            skipped.append(name)
            continue
        found.append((name, left_hit, right_hit))
    if size is None:
        raise ValueError('no image pairs given')
    return found, skipped, size


def calibrate_stereo(views: Iterable[tuple[str, np.ndarray, np.ndarray]], board: Board, *, min_views: int = 5,
                     alpha: float = 0.0, refine_intrinsics: bool = True,
                     camera_names: tuple[str, str] = ('left', 'right')) -> StereoCalibration:
    """Calibrate a horizontal stereo pair from (name, left, right) images (grey or RGB uint8).

    Each camera is calibrated alone first (cv2.calibrateCamera), then the pair
    (cv2.stereoCalibrate), refining the intrinsics jointly unless `refine_intrinsics`
    is False. `alpha` is stereoRectify's free scaling: 0 keeps only valid pixels in
    the rectified images, 1 keeps every source pixel. Raises ValueError with fewer
    than `min_views` usable pairs, or when the right camera is not to the right.
    """
    found, skipped, size = detect_pairs(views, board)
    if len(found) < min_views:
        raise ValueError(f'only {len(found)} pair(s) show the board in both views '
                         f'({len(skipped)} skipped: {", ".join(skipped) or "none"}); at least {min_views} needed')
    objects = [left.object_points for _, left, _ in found]
    left_points = [left.image_points for _, left, _ in found]
    right_points = [right.image_points for _, _, right in found]
    _, k1, d1, _, _ = cv2.calibrateCamera(objects, left_points, size, None, None)
    _, k2, d2, _, _ = cv2.calibrateCamera(objects, right_points, size, None, None)
    flags = cv2.CALIB_USE_INTRINSIC_GUESS if refine_intrinsics else cv2.CALIB_FIX_INTRINSIC
    rms, k1, d1, k2, d2, rotation, translation, _, _, _, _, per_view = cv2.stereoCalibrateExtended(
        objects, left_points, right_points, k1, d1, k2, d2, size, None, None, flags=flags,
        criteria=(cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-6))
    r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(k1, d1, k2, d2, size, rotation, translation,
                                                flags=cv2.CALIB_ZERO_DISPARITY, alpha=alpha)
    if abs(p2[1, 3]) > abs(p2[0, 3]):
        raise ValueError('the cameras are stacked vertically; only horizontal stereo is supported')
    if p2[0, 3] >= 0:
        raise ValueError('the right camera is not to the right of the left one (left and right images swapped?)')
    d1, d2 = d1.reshape(-1), d2.reshape(-1)
    model = DISTORTION_MODELS.get(len(d1), 'plumb_bob')
    left = CameraModel(size[0], size[1], k1, d1, r1, p1, camera_names[0], model)
    right = CameraModel(size[0], size[1], k2, d2, r2, p2, camera_names[1], model)
    errors = {name: (float(e[0]), float(e[1])) for (name, _, _), e in zip(found, per_view)}
    return StereoCalibration(left, right, rotation, translation.reshape(3), q, float(rms), errors,
                             tuple(skipped), board.describe())


def save_calibration(calibration: StereoCalibration, folder: Path) -> list[Path]:
    """Write left.yaml, right.yaml (camera_calibration_parsers format) and stereo.yaml."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    files = {'left.yaml': calibration.left.to_yaml(), 'right.yaml': calibration.right.to_yaml(),
             'stereo.yaml': calibration.summary()}
    for name, data in files.items():
        (folder / name).write_text(yaml.safe_dump(data, sort_keys=False, default_flow_style=None))
    return [folder / name for name in files]


def load_camera(path: Path) -> CameraModel:
    """One camera_calibration_parsers YAML file; ValueError when it is not one."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f'cannot read calibration {path}: {exc}') from None
    if not isinstance(data, dict):
        raise ValueError(f'{path} is not a camera calibration YAML')
    return CameraModel.from_yaml(data)


def load_calibration(folder: Path) -> StereoCalibration:
    """The three files `save_calibration` writes, back as a StereoCalibration."""
    folder = Path(folder)
    left, right = load_camera(folder / 'left.yaml'), load_camera(folder / 'right.yaml')
    try:
        summary = yaml.safe_load((folder / 'stereo.yaml').read_text())
        return StereoCalibration(
            left, right, np.asarray(summary['rotation'], np.float64),
            np.asarray(summary['translation_m'], np.float64), np.asarray(summary['q'], np.float64),
            float(summary['rms_px']), {k: tuple(v) for k, v in summary['per_view_errors_px'].items()},
            tuple(summary.get('views_skipped', ())), summary.get('board', ''))
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise ValueError(f'cannot read {folder / "stereo.yaml"}: {exc}') from None
