"""The laser spot: where a commanded beam meets the scene, drawn into the views.

The laser frame follows the camera's optical convention: the beam leaves along +z at
pan = tilt = 0; pan turns it about the laser's y axis (towards +x), tilt about its x
axis (towards -y). The beam is marched against the left view's exact depth map, so
the spot lands on leaves or soil with the occlusions the camera sees.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from weed_sim.camera import StereoCamera
from weed_sim.render import StereoRender, View


def _rotation_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rotation_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


@dataclass(frozen=True)
class LaserUnit:
    """Pose of the laser frame in the left camera's optical frame."""

    position_camera: np.ndarray = field(default_factory=lambda: np.array([0.06, 0.0, 0.0]))
    rotation_camera: np.ndarray = field(default_factory=lambda: np.eye(3))

    def beam_direction_camera(self, pan: float, tilt: float) -> np.ndarray:
        return self.rotation_camera @ _rotation_y(pan) @ _rotation_x(tilt) @ np.array([0.0, 0.0, 1.0])

    def angles_towards(self, point_camera: np.ndarray) -> tuple[float, float]:
        """The pan and tilt that aim the beam at a point of the camera frame."""
        d = self.rotation_camera.T @ (np.asarray(point_camera) - self.position_camera)
        pan = np.arctan2(d[0], d[2])
        tilt = np.arctan2(-d[1], np.hypot(d[0], d[2]))
        return float(pan), float(tilt)


def beam_hit(laser: LaserUnit, pan: float, tilt: float, camera: StereoCamera, left: View,
             max_range: float = 2.0, step: float = 0.0005) -> np.ndarray | None:
    """First point (left optical frame) where the beam passes behind the visible surface."""
    direction = laser.beam_direction_camera(pan, tilt)
    distances = np.arange(step, max_range, step)
    points = laser.position_camera + distances[:, None] * direction
    ahead = points[:, 2] > camera.near
    pixels = camera.stereo.project(np.where(ahead[:, None], points, [0.0, 0.0, 1.0]))
    cols, rows = np.round(pixels[:, 0]).astype(int), np.round(pixels[:, 1]).astype(int)
    inside = ahead & (cols >= 0) & (cols < camera.stereo.width) & (rows >= 0) & (rows < camera.stereo.height)
    surface = np.full(len(points), np.inf)
    surface[inside] = left.depth[rows[inside], cols[inside]]
    behind = inside & (surface > 0) & (points[:, 2] >= surface)
    if not behind.any():
        return None
    k = int(np.argmax(behind))
    low, high = distances[max(k - 1, 0)], distances[k]
    for _ in range(20):  # bisect between the last point in front and the first behind
        middle = (low + high) / 2
        point = laser.position_camera + middle * direction
        u, v = camera.stereo.project(point)
        # A point between the last in front and the first behind may project just past the image's edge.
        depth = left.depth[min(max(int(round(v)), 0), camera.stereo.height - 1),
                           min(max(int(round(u)), 0), camera.stereo.width - 1)]
        low, high = (low, middle) if point[2] >= depth > 0 else (middle, high)
    return laser.position_camera + high * direction


def draw_spot(radiance: np.ndarray, depth: np.ndarray, camera: StereoCamera, point_view: np.ndarray,
              *, radius: float = 0.0015, power: float = 4.0, colour=(1.0, 0.05, 0.02)) -> None:
    """Add a laser spot of `radius` metres at a point of this view's optical frame, where visible."""
    if point_view[2] <= camera.near:
        return
    stereo = camera.stereo
    u, v = stereo.project(point_view)
    sigma = max(radius * stereo.fx / point_view[2], 0.8)
    half = int(np.ceil(3 * sigma))
    c0, c1 = max(int(u) - half, 0), min(int(u) + half + 2, stereo.width)
    r0, r1 = max(int(v) - half, 0), min(int(v) + half + 2, stereo.height)
    if c0 >= c1 or r0 >= r1:
        return
    rows, cols = np.mgrid[r0:r1, c0:c1]
    weight = np.exp(-((cols - u) ** 2 + (rows - v) ** 2) / (2 * sigma ** 2))
    visible = np.abs(depth[r0:r1, c0:c1] - point_view[2]) < 0.004
    radiance[r0:r1, c0:c1] += (power * weight * visible)[..., None] * np.asarray(colour, np.float32)


def draw_beam(laser: LaserUnit, pan: float, tilt: float, camera: StereoCamera,
              render: StereoRender) -> np.ndarray | None:
    """Draw the spot of a beam at (pan, tilt) into both views of `render`; returns where it met the scene.

    The spot's point in the right view's optical frame is the left one's moved by the baseline.
    """
    spot = beam_hit(laser, pan, tilt, camera, render.left)
    if spot is not None:
        draw_spot(render.left.radiance, render.left.depth, camera, spot)
        draw_spot(render.right.radiance, render.right.depth, camera,
                  spot - np.array([camera.stereo.baseline_m, 0.0, 0.0]))
    return spot
