"""The simulated stereo camera: the rectified pair's geometry, its pose above the ground, the render's clip planes.

Frames. World: z up, the ground near z = 0, x to the camera's right, y towards the
top of the image. Camera: the left camera's optical frame (REP-103: z forward, x
right, y down), looking down from `height_m` metres, pitched forward by `tilt` radians
about its x axis. The right camera sits `stereo.baseline_m` metres along the left camera's
+x with the same orientation: the pair is rectified by construction, so its images follow
weed_common.stereo (a point at depth Z has disparity d = fx * B / Z, x_right = x_left - d).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import math

import numpy as np

from weed_common.stereo import OAK_D_SR, RectifiedStereo


@dataclass(frozen=True)
class StereoCamera:
    """A rectified stereo pair (the OAK-D-SR's nominal geometry by default) mounted `height_m` above the ground."""

    stereo: RectifiedStereo = OAK_D_SR
    height_m: float = 0.30
    tilt: float = 0.0
    near: float = 0.05
    far: float = 5.0

    def scaled(self, factor: float) -> StereoCamera:
        """The same camera at another resolution (intrinsics scaled, pixel centres kept)."""
        return replace(self, stereo=self.stereo.scaled(factor))

    def at(self, height_m: float, tilt: float | None = None) -> StereoCamera:
        return replace(self, height_m=height_m, tilt=self.tilt if tilt is None else tilt)

    def rotation_world_from_camera(self) -> np.ndarray:
        """Columns: the optical frame's x, y, z axes in world coordinates."""
        looking_down = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
        c, s = math.cos(self.tilt), math.sin(self.tilt)
        pitch = np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
        return looking_down @ pitch

    def position(self, right: bool = False) -> np.ndarray:
        origin = np.array([0.0, 0.0, self.height_m])
        if right:
            origin = origin + self.rotation_world_from_camera()[:, 0] * self.stereo.baseline_m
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

    def gl_projection(self) -> np.ndarray:
        """The OpenGL projection of the intrinsics, for rows read back top-first."""
        c = self.stereo
        w, h, n, f = c.width, c.height, self.near, self.far
        return np.array([
            [2 * c.fx / w, 0, 1 - 2 * (c.cx + 0.5) / w, 0],
            [0, 2 * c.fy / h, 2 * (c.cy + 0.5) / h - 1, 0],
            [0, 0, -(f + n) / (f - n), -2 * f * n / (f - n)],
            [0, 0, -1, 0],
        ])

    def gl_view(self, right: bool = False) -> np.ndarray:
        """World to OpenGL eye coordinates (x right, y up, looking down -z)."""
        return np.diag([1.0, -1.0, -1.0, 1.0]) @ self.camera_from_world(right)

    def ground_footprint(self, margin: float = 0.15) -> tuple[float, float, float, float]:
        """World x/y bounds of the ground the left and right views see, with a margin."""
        width, height = self.stereo.width, self.stereo.height
        corners = np.array([[0, 0], [width, 0], [0, height], [width, height]], float)
        rays = self.stereo.ray(corners[:, 0], corners[:, 1]) @ self.rotation_world_from_camera().T
        points = []
        for right in (False, True):
            origin = self.position(right)
            scale = -origin[2] / np.minimum(rays[:, 2], -1e-3)
            points.append(origin[:2] + rays[:, :2] * np.minimum(scale, 3.0)[:, None])
        points = np.concatenate(points)
        span = points.max(0) - points.min(0)
        low, high = points.min(0) - margin * span, points.max(0) + margin * span
        return float(low[0]), float(high[0]), float(low[1]), float(high[1])
