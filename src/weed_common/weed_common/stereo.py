"""The one rectified-stereo geometry every stage uses (ROS-free: numpy only).

A rectified pair is one pinhole camera seen from two places: both rectified images have the
same size and intrinsics fx, fy, cx, cy (px), and the right camera's centre lies `baseline_m`
metres along the left camera's +x axis. `RectifiedStereo` holds that and everything that
follows from it:

- CameraInfo in the standard ROS layout (image_pipeline, image_geometry): K = P[:, :3], D = 0,
  R = I, left P[3] = 0, right P[3] = -fx * B with B > 0 in metres. depthai-ros puts Tx on the
  first socket with a flipped sign; a right P[3] >= 0 is refused rather than read as a negative
  baseline. Messages are read by their fields (`width`, `height`, `p`), so no ROS is needed here.
- Disparity d = u_left - u_right > 0 (px) of the left view and depth Z = fx * B / d (m) along the
  left optical axis, as stereo_msgs/DisparityImage has them (f, T).
- Pixel coordinates (u, v) as OpenCV and P have them: pixel column c has its centre at u = c.
  Points are in the left camera's optical frame (REP-103: x right, y down, z forward), metres.
- Detection boxes are in edge coordinates (column c spans [c, c + 1), weed_msgs/WeedDetection),
  so a box coordinate x is u = x - 0.5; a pixel belongs to a box when its centre lies inside the
  closed box (`box_pixel_slices`).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import math

import numpy as np

SIDES = ('left', 'right')
# Layout tolerance: P entries that the rectified layout fixes at 0 or 1, and the two views' intrinsics.
_LAYOUT_TOLERANCE = 1e-9
_INTRINSICS_RTOL = 1e-6


@dataclass(frozen=True)
class RectifiedStereo:
    """A rectified stereo pair: image size (px), the intrinsics both images share (px), the baseline (m)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    baseline_m: float

    def __post_init__(self) -> None:
        for name in ('width', 'height'):
            object.__setattr__(self, name, int(getattr(self, name)))
        for name in ('fx', 'fy', 'cx', 'cy', 'baseline_m'):
            object.__setattr__(self, name, float(getattr(self, name)))
        if not (self.width > 0 and self.height > 0):
            raise ValueError(f'image size must be positive, got {self.width}x{self.height}')
        if not (0 < self.fx < math.inf and 0 < self.fy < math.inf):
            raise ValueError(f'focal lengths must be positive, got fx={self.fx}, fy={self.fy}')
        if not (math.isfinite(self.cx) and math.isfinite(self.cy)):
            raise ValueError(f'principal point must be finite, got cx={self.cx}, cy={self.cy}')
        if not 0 < self.baseline_m < math.inf:
            raise ValueError(f'baseline must be positive, got {self.baseline_m} m')

    # --- CameraInfo ---------------------------------------------------------------------

    @classmethod
    def from_projections(cls, width: int, height: int, left_p, right_p) -> RectifiedStereo:
        """From the rectified 3x4 P of both views (row-major, 12 values each); ValueError naming what is wrong."""
        left, right = _rectified_projection(left_p, 'left'), _rectified_projection(right_p, 'right')
        if not right[0, 3] < 0:
            raise ValueError(f'right camera_info P[3] = {right[0, 3]} must be -fx*B < 0 (the ROS layout); '
                             'a positive value usually means the left and right infos are swapped')
        if abs(left[0, 3]) > _LAYOUT_TOLERANCE * left[0, 0]:
            raise ValueError(f'left camera_info P[3] = {left[0, 3]} must be 0 (the ROS layout: the left camera '
                             'is the origin)')
        if not np.allclose(left[:, :3], right[:, :3], rtol=_INTRINSICS_RTOL, atol=_LAYOUT_TOLERANCE):
            raise ValueError(f'left and right camera_info P have different intrinsics '
                             f'({left[:2, :3].ravel().tolist()} and {right[:2, :3].ravel().tolist()}): '
                             'not one rectified pair')
        return cls(width, height, left[0, 0], left[1, 1], left[0, 2], left[1, 2], -right[0, 3] / right[0, 0])

    @classmethod
    def from_camera_info(cls, left, right) -> RectifiedStereo:
        """From a rectified pair's two CameraInfo messages (or anything with `width`, `height` and `p`)."""
        if (left.width, left.height) != (right.width, right.height):
            raise ValueError(f'left camera_info is {left.width}x{left.height}, right {right.width}x{right.height}')
        return cls.from_projections(left.width, left.height, left.p, right.p)

    @classmethod
    def from_left_camera_info(cls, left, baseline_m: float) -> RectifiedStereo:
        """From the left view's CameraInfo and the pair's baseline (a DisparityImage's T), without the right's."""
        p = _rectified_projection(left.p, 'left')
        if abs(p[0, 3]) > _LAYOUT_TOLERANCE * p[0, 0]:
            raise ValueError(f'left camera_info P[3] = {p[0, 3]} must be 0 (the ROS layout)')
        return cls(left.width, left.height, p[0, 0], p[1, 1], p[0, 2], p[1, 2], baseline_m)

    @property
    def camera_matrix(self) -> np.ndarray:
        """K (3x3, px), the same for both rectified images."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def projection(self, side: str) -> np.ndarray:
        """P (3x4) of `side` ('left' or 'right'): [K | t] with t = (-fx * B, 0, 0) on the right."""
        if side not in SIDES:
            raise ValueError(f"side must be 'left' or 'right', got {side!r}")
        projection = np.zeros((3, 4))
        projection[:, :3] = self.camera_matrix
        if side == 'right':
            projection[0, 3] = -self.fx * self.baseline_m
        return projection

    def camera_info_fields(self, side: str) -> dict:
        """sensor_msgs/CameraInfo field values of `side`'s rectified image (K = P[:, :3], D = 0, R = I)."""
        projection = self.projection(side)
        return {'width': self.width, 'height': self.height, 'distortion_model': 'plumb_bob', 'd': [0.0] * 5,
                'k': projection[:, :3].ravel().tolist(), 'r': np.eye(3).ravel().tolist(),
                'p': projection.ravel().tolist()}

    # --- disparity and depth ------------------------------------------------------------

    def depth_from_disparity(self, disparity) -> np.ndarray:
        """The depth Z = fx * B / d (m, float64); NaN where d is not a positive finite number."""
        return _reciprocal(self.fx * self.baseline_m, disparity)

    def disparity_from_depth(self, depth) -> np.ndarray:
        """The disparity d = fx * B / Z (px, float64); NaN where Z is not a positive finite number."""
        return _reciprocal(self.fx * self.baseline_m, depth)

    # --- pixels and points --------------------------------------------------------------

    def ray(self, u, v) -> np.ndarray:
        """(..., 3) directions (unit z component) of the viewing rays through pixels (u, v)."""
        u, v = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float))
        return np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones(u.shape)], axis=-1)

    def back_project(self, u, v, depth) -> np.ndarray:
        """(..., 3) optical-frame points of pixels (u, v) at depth Z (m)."""
        u, v, depth = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float), np.asarray(depth, float))
        return self.ray(u, v) * depth[..., None]

    def project(self, points) -> np.ndarray:
        """(..., 2) pixel coordinates (u, v) of (..., 3) optical-frame points."""
        points = np.asarray(points, dtype=np.float64)
        return np.stack([self.fx * points[..., 0] / points[..., 2] + self.cx,
                         self.fy * points[..., 1] / points[..., 2] + self.cy], axis=-1)

    def triangulate(self, left_uv, right_uv) -> np.ndarray:
        """(..., 3) optical-frame points of left/right pixel correspondences ((..., 2) each).

        The disparity is u_left - u_right and the row the left one's (the point is in the left
        camera's frame); NaN where the disparity is not positive (behind the cameras or no match).
        """
        left_uv, right_uv = np.asarray(left_uv, dtype=np.float64), np.asarray(right_uv, dtype=np.float64)
        depth = self.depth_from_disparity(left_uv[..., 0] - right_uv[..., 0])
        return self.back_project(left_uv[..., 0], left_uv[..., 1], depth)

    # --- other resolutions --------------------------------------------------------------

    def resized(self, width: int, height: int) -> RectifiedStereo:
        """The geometry of both images resized to width x height (pixel centres map as cv2.resize maps them)."""
        sx, sy = width / self.width, height / self.height
        return replace(self, width=width, height=height, fx=self.fx * sx, fy=self.fy * sy,
                       cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5)

    def scaled(self, factor: float) -> RectifiedStereo:
        """The geometry at `factor` of the resolution (a processing scale), sizes rounded to whole pixels."""
        if not 0 < factor < math.inf:
            raise ValueError(f'scale factor must be positive, got {factor}')
        return self.resized(max(1, round(self.width * factor)), max(1, round(self.height * factor)))


# The OAK-D-SR's nominal geometry at 1280x800: fx from its HFOV of about 80 degrees, its 20 mm
# baseline. A device's stored calibration (stereo_depth.oakd) replaces it on the robot.
OAK_D_SR = RectifiedStereo(width=1280, height=800, fx=760.0, fy=760.0, cx=639.5, cy=399.5, baseline_m=0.020)


def box_pixel_slices(box, width: int, height: int) -> tuple[slice, slice]:
    """Rows and columns of the pixels an edge-coordinate box covers, clipped to a width x height image.

    Pixel (r, c) is covered when its centre (c + 0.5, r + 0.5) lies inside the closed box
    (x_min, y_min, x_max, y_max); a box off the image or without area covers nothing (empty slices).
    """
    x_min, y_min, x_max, y_max = (float(value) for value in box)
    c0, c1 = max(math.ceil(x_min - 0.5), 0), min(math.floor(x_max - 0.5) + 1, width)
    r0, r1 = max(math.ceil(y_min - 0.5), 0), min(math.floor(y_max - 0.5) + 1, height)
    return slice(r0, max(r0, r1)), slice(c0, max(c0, c1))


def box_iou(a, b) -> float:
    """Intersection over union of two (x_min, y_min, x_max, y_max) boxes; 0 when neither has area."""
    width = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    height = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = width * height
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def _rectified_projection(values, side: str) -> np.ndarray:
    """A CameraInfo P as 3x4, checked to be a rectified one: [[fx, 0, cx, Tx], [0, fy, cy, 0], [0, 0, 1, 0]]."""
    p = np.asarray(values, dtype=np.float64)
    if p.size != 12:
        raise ValueError(f'{side} camera_info P has {p.size} values, expected 12')
    p = p.reshape(3, 4)
    if not p[0, 0] > 0:
        raise ValueError(f'{side} camera_info P[0] (fx) is {p[0, 0]} (not calibrated?)')
    layout = np.array([[np.nan, 0, np.nan, np.nan], [0, np.nan, np.nan, 0], [0, 0, 1, 0]])
    fixed = ~np.isnan(layout)
    if not np.all(np.isfinite(p)) or np.any(np.abs(p[fixed] - layout[fixed]) > _LAYOUT_TOLERANCE * p[0, 0]):
        raise ValueError(f'{side} camera_info P {p.ravel().tolist()} is not a rectified projection '
                         '[fx 0 cx Tx, 0 fy cy 0, 0 0 1 0]')
    return p


def _reciprocal(numerator: float, values) -> np.ndarray:
    """The quotient numerator / values as float64, NaN where a value is not a positive finite number."""
    values = np.asarray(values, dtype=np.float64)
    valid = np.isfinite(values) & (values > 0)
    return np.divide(numerator, values, out=np.full(values.shape, np.nan), where=valid)
