"""Laser-camera calibration: the camera-to-laser transform from laser spots seen by the stereo camera.

Aim the unit at a grid of commanded angles; at each, find the spot in the rectified left and
right images (against a laser-off frame), triangulate it (the pair's disparity), and fit the
rigid transform laser_from_camera and the unit's tilt offset so that every spot lies on the
beam the unit's geometry predicts for its angles (nonlinear least squares on the spots'
distances from their beams, soft-L1 so a wrongly found spot does not drag the fit).

Why no pan offset: pan turns about the laser frame's y axis, so a pan offset and a rotation of
the whole unit about that axis move every beam identically; the fit cannot tell them apart and
the rotation absorbs it (the laser frame is defined at the commanded zero). A tilt offset is not
a rigid rotation (the tilt axis turns with the pan) and is fitted.

The spots should lie at more than one depth (a board at two heights, or relief): beams through
coplanar points constrain the unit's position along its axis only through the angles. How well the
spots pin the transform down is in the fit's result: the standard deviations of the laser's origin and
rotation that the spots' scatter about their beams implies (the Gauss-Newton covariance at the solution).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from laser_driver.geometry import PanTiltGeometry
from weed_common.stereo import RectifiedStereo

SPOT_MIN_CONTRAST = 20.0   # red-excess (8-bit levels) the spot must reach over the laser-off frame
SPOT_FLOOR = 0.1            # of the peak: the excess below it (noise, the spot's faint skirt) weighs nothing
SPOT_WINDOW_SPREADS = 2.5   # the window's half-width in radii of the spot's half-peak part (a Gaussian's 3 sigma)
MIN_SPOT_WINDOW_PX = 3
MAX_ROW_DIFFERENCE_PX = 2.0  # a rectified pair sees one spot on one row; further apart, they are not one spot


@dataclass(frozen=True)
class SpotObservation:
    pan: float                    # commanded, rad
    tilt: float
    point_camera: np.ndarray      # triangulated spot, left optical frame, m


@dataclass(frozen=True)
class LaserCalibration:
    matrix: np.ndarray            # (4, 4) laser_from_camera
    tilt_offset: float            # rad, for the driver's tilt_offset parameter
    rms_m: float                  # spots' rms distance from their beams after the fit
    spots: int
    residuals_m: np.ndarray       # each spot's distance from its beam after the fit
    origin_sigma_m: float         # standard deviation of the laser's origin (camera frame; all three axes)
    rotation_sigma_rad: float     # ... and of its rotation


def find_spot(laser_on: np.ndarray, laser_off: np.ndarray) -> tuple[float, float] | None:
    """Sub-pixel (u, v) of the laser spot in an RGB image, from its red excess over the laser-off image.

    The centroid, weighted by the excess over SPOT_FLOOR of the peak, of a square around the peak that
    holds the whole spot (SPOT_WINDOW_SPREADS times the radius of its part above half the peak). Not
    the centroid of the part above half the peak alone: on a spot a pixel or two across, that cut
    pulls the centre towards the pixel grid. None without a spot (peak under SPOT_MIN_CONTRAST).
    """
    difference = laser_on.astype(np.float32) - laser_off.astype(np.float32)
    red_excess = difference[..., 0] - 0.5 * (difference[..., 1] + difference[..., 2])
    peak = float(red_excess.max())
    if peak < SPOT_MIN_CONTRAST:
        return None
    row, col = np.unravel_index(int(np.argmax(red_excess)), red_excess.shape)
    half_peak_radius = np.sqrt(np.count_nonzero(red_excess >= 0.5 * peak) / np.pi)
    radius = max(MIN_SPOT_WINDOW_PX, int(np.ceil(SPOT_WINDOW_SPREADS * half_peak_radius)))
    rows = slice(max(row - radius, 0), row + radius + 1)
    cols = slice(max(col - radius, 0), col + radius + 1)
    weights = np.clip(red_excess[rows, cols] - SPOT_FLOOR * peak, 0.0, None)
    grid_rows, grid_cols = np.mgrid[rows, cols]
    return float(np.sum(grid_cols * weights) / weights.sum()), float(np.sum(grid_rows * weights) / weights.sum())


def triangulate(left_uv: tuple[float, float], right_uv: tuple[float, float],
                stereo: RectifiedStereo) -> np.ndarray | None:
    """The 3D point (left optical frame, m) of a spot found in both views; None unless on one row and in front."""
    if abs(left_uv[1] - right_uv[1]) > MAX_ROW_DIFFERENCE_PX:
        return None
    point = stereo.triangulate(left_uv, right_uv)
    return point if np.all(np.isfinite(point)) else None


def _beam_residuals(params: np.ndarray, observations: Sequence[SpotObservation]) -> np.ndarray:
    rotation = Rotation.from_rotvec(params[:3]).as_matrix()
    translation, tilt_offset = params[3:6], params[6]
    geometry = PanTiltGeometry(tilt_offset=float(tilt_offset))
    residuals = []
    for observation in observations:
        point = rotation @ observation.point_camera + translation
        origin, direction = geometry.ray(observation.pan, observation.tilt)
        offset = point - origin
        residuals.append(offset - (offset @ direction) * direction)
    return np.concatenate(residuals)


def fit(observations: Sequence[SpotObservation], initial: np.ndarray | None = None) -> LaserCalibration:
    """laser_from_camera and the tilt offset from at least 6 spots (7 unknowns, 2 equations each)."""
    if len(observations) < 6:
        raise ValueError(f'need at least 6 spots to calibrate, got {len(observations)}')
    start = np.zeros(7) if initial is None else np.asarray(initial, dtype=np.float64)
    result = least_squares(_beam_residuals, start, args=(observations,), loss='soft_l1', f_scale=0.002)
    matrix = _laser_from_camera(result.x)
    residuals = _beam_residuals(result.x, observations)
    distances = np.linalg.norm(residuals.reshape(-1, 3), axis=1)
    origin_sigma, rotation_sigma = _uncertainty(result.x, residuals, observations)
    return LaserCalibration(matrix, float(result.x[6]), float(np.sqrt(np.mean(distances ** 2))), len(observations),
                            distances, origin_sigma, rotation_sigma)


def _laser_from_camera(params: np.ndarray) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_rotvec(params[:3]).as_matrix()
    matrix[:3, 3] = params[3:6]
    return matrix


def _laser_origin(params: np.ndarray) -> np.ndarray:
    """The laser frame's origin in the camera frame."""
    return -Rotation.from_rotvec(params[:3]).as_matrix().T @ params[3:6]


def _uncertainty(params: np.ndarray, residuals: np.ndarray,
                 observations: Sequence[SpotObservation]) -> tuple[float, float]:
    """Standard deviations (m, rad; root of the covariance's trace) of the laser's origin and rotation.

    From the Gauss-Newton covariance of the parameters, with the residuals' own variance; the origin's
    through its derivatives by the parameters. Numeric derivatives: the residuals are cheap.
    """
    step = 1e-7
    jacobian = np.empty((residuals.size, params.size))
    origin_jacobian = np.empty((3, params.size))
    for k in range(params.size):
        moved = params.copy()
        moved[k] += step
        jacobian[:, k] = (_beam_residuals(moved, observations) - residuals) / step
        origin_jacobian[:, k] = (_laser_origin(moved) - _laser_origin(params)) / step
    # Each spot gives 3 residual components but constrains only the 2 across its beam.
    freedom = max(2 * len(observations) - params.size, 1)
    covariance = np.linalg.pinv(jacobian.T @ jacobian) * float(residuals @ residuals) / freedom
    origin = origin_jacobian @ covariance @ origin_jacobian.T
    return float(np.sqrt(np.trace(origin))), float(np.sqrt(np.trace(covariance[:3, :3])))


def angle_grid(pan_range: tuple[float, float], tilt_range: tuple[float, float],
               steps: int) -> list[tuple[float, float]]:
    """A grid of steps x steps commanded angles spanning the ranges, row by row."""
    return [(float(p), float(t)) for t in np.linspace(*tilt_range, steps) for p in np.linspace(*pan_range, steps)]
