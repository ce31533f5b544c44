"""Rectified pinhole geometry of the left camera: disparity to depth, pixels to 3D points.

Pixel coordinates follow OpenCV (pixel column c has its centre at u = c), the convention of
the rectified CameraInfo's P. Detection boxes use edge coordinates instead (column c spans
[c, c + 1), weed_msgs/WeedDetection), so a box coordinate x is u = x - 0.5.
Points are in the left camera's optical frame (REP-103: x right, y down, z forward), metres.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RectifiedCamera:
    """The left view of a rectified pair: intrinsics (px) from P and the baseline (m)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    baseline_m: float

    def __post_init__(self) -> None:
        if not (self.width > 0 and self.height > 0):
            raise ValueError(f'image size must be positive, got {self.width}x{self.height}')
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f'focal lengths must be positive, got fx={self.fx}, fy={self.fy}')
        if not self.baseline_m > 0:
            raise ValueError(f'baseline must be positive, got {self.baseline_m} m')

    @classmethod
    def from_projection(cls, width: int, height: int, left_p, baseline_m: float) -> RectifiedCamera:
        """From the left CameraInfo's 3x4 P (row-major, 12 values) and the pair's baseline."""
        p = np.asarray(left_p, dtype=np.float64).reshape(3, 4)
        return cls(int(width), int(height), float(p[0, 0]), float(p[1, 1]), float(p[0, 2]), float(p[1, 2]),
                   float(baseline_m))

    def depth_from_disparity(self, disparity: np.ndarray) -> np.ndarray:
        """Z = fx * B / d in metres; NaN where d is not a positive finite number."""
        disparity = np.asarray(disparity, dtype=np.float64)
        with np.errstate(divide='ignore', invalid='ignore'):
            depth = self.fx * self.baseline_m / disparity
        depth[~(np.isfinite(disparity) & (disparity > 0))] = np.nan
        return depth

    def back_project(self, u: np.ndarray, v: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """(..., 3) optical-frame points of pixels (u, v) at depth Z (m)."""
        u, v, depth = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float), np.asarray(depth, float))
        return np.stack([(u - self.cx) / self.fx * depth, (v - self.cy) / self.fy * depth, depth], axis=-1)

    def ray(self, u: float, v: float) -> np.ndarray:
        """Direction (unit z component) of the viewing ray through pixel (u, v)."""
        return np.array([(u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0])

    def project(self, points: np.ndarray) -> np.ndarray:
        """(..., 2) pixel coordinates (u, v) of optical-frame points."""
        points = np.asarray(points, dtype=np.float64)
        return np.stack([self.fx * points[..., 0] / points[..., 2] + self.cx,
                         self.fy * points[..., 1] / points[..., 2] + self.cy], axis=-1)


def box_pixel_slices(box, width: int, height: int) -> tuple[slice, slice]:
    """Rows and columns of the pixels whose centres lie inside an edge-coordinate box, clipped.

    The same membership rule as wls_refiner.weights (centre (c + 0.5, r + 0.5) inside the closed box).
    """
    x_min, y_min, x_max, y_max = (float(value) for value in box)
    c0, c1 = max(int(np.ceil(x_min - 0.5)), 0), min(int(np.floor(x_max - 0.5)) + 1, width)
    r0, r1 = max(int(np.ceil(y_min - 0.5)), 0), min(int(np.floor(y_max - 0.5)) + 1, height)
    return slice(r0, max(r0, r1)), slice(c0, max(c0, c1))
