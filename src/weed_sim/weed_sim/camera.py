"""The simulated stereo camera: intrinsics, pose above the ground, and projections.

Frames. World: z up, the ground near z = 0, x to the camera's right, y towards the
top of the image. Camera: the left camera's optical frame (REP-103: z forward, x
right, y down), looking down from `height` metres, pitched forward by `tilt` radians
about its x axis. The right camera sits `baseline` metres along the left camera's
+x with the same orientation: the pair is rectified by construction, so a point at
depth Z has disparity d = fx * B / Z with x_right = x_left - d.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class StereoCamera:
    """A rectified stereo pair; the defaults are the OAK-D-SR (1280x800, 20 mm baseline)."""

    width: int = 1280
    height_px: int = 800
    fx: float = 760.0
    fy: float = 760.0
    cx: float = 639.5
    cy: float = 399.5
    baseline: float = 0.020
    height: float = 0.30
    tilt: float = 0.0
    near: float = 0.05
    far: float = 5.0

    def scaled(self, factor: float) -> StereoCamera:
        """The same camera at another resolution (intrinsics scaled, pixel centres kept)."""
        width = int(round(self.width * factor))
        height_px = int(round(self.height_px * factor))
        return replace(self, width=width, height_px=height_px, fx=self.fx * factor, fy=self.fy * factor,
                       cx=(self.cx + 0.5) * factor - 0.5, cy=(self.cy + 0.5) * factor - 0.5)

    def at(self, height: float, tilt: float | None = None) -> StereoCamera:
        return replace(self, height=height, tilt=self.tilt if tilt is None else tilt)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], dtype=np.float64)

    def rotation_world_from_camera(self) -> np.ndarray:
        """Columns: the optical frame's x, y, z axes in world coordinates."""
        looking_down = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
        c, s = math.cos(self.tilt), math.sin(self.tilt)
        pitch = np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
        return looking_down @ pitch

    def position(self, right: bool = False) -> np.ndarray:
        origin = np.array([0.0, 0.0, self.height])
        if right:
            origin = origin + self.rotation_world_from_camera()[:, 0] * self.baseline
        return origin

    def camera_from_world(self, right: bool = False) -> np.ndarray:
        """4x4 transform taking world points into that camera's optical frame."""
        rotation = self.rotation_world_from_camera().T
        transform = np.eye(4)
        transform[:3, :3] = rotation
        transform[:3, 3] = -rotation @ self.position(right)
        return transform

    def to_left_optical(self, points_world: np.ndarray) -> np.ndarray:
        transform = self.camera_from_world()
        return points_world @ transform[:3, :3].T + transform[:3, 3]

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """Pixel coordinates (OpenCV convention: pixel i's centre at i) of optical-frame points."""
        z = points_camera[..., 2]
        return np.stack([self.fx * points_camera[..., 0] / z + self.cx,
                         self.fy * points_camera[..., 1] / z + self.cy], axis=-1)

    def gl_projection(self) -> np.ndarray:
        """OpenGL projection of the intrinsics, for rows read back top-first."""
        w, h, n, f = self.width, self.height_px, self.near, self.far
        return np.array([
            [2 * self.fx / w, 0, 1 - 2 * (self.cx + 0.5) / w, 0],
            [0, 2 * self.fy / h, 2 * (self.cy + 0.5) / h - 1, 0],
            [0, 0, -(f + n) / (f - n), -2 * f * n / (f - n)],
            [0, 0, -1, 0],
        ])

    def gl_view(self, right: bool = False) -> np.ndarray:
        """World to OpenGL eye coordinates (x right, y up, looking down -z)."""
        return np.diag([1.0, -1.0, -1.0, 1.0]) @ self.camera_from_world(right)

    def ground_footprint(self, margin: float = 0.15) -> tuple[float, float, float, float]:
        """World x/y bounds of the ground the left and right views see, with a margin."""
        corners = np.array([[0, 0], [self.width, 0], [0, self.height_px], [self.width, self.height_px]], float)
        rays = np.stack([(corners[:, 0] - self.cx) / self.fx, (corners[:, 1] - self.cy) / self.fy,
                         np.ones(4)], axis=1) @ self.rotation_world_from_camera().T
        points = []
        for right in (False, True):
            origin = self.position(right)
            scale = -origin[2] / np.minimum(rays[:, 2], -1e-3)
            points.append(origin[:2] + rays[:, :2] * np.minimum(scale, 3.0)[:, None])
        points = np.concatenate(points)
        span = points.max(0) - points.min(0)
        low, high = points.min(0) - margin * span, points.max(0) + margin * span
        return float(low[0]), float(high[0]), float(low[1]), float(high[1])
