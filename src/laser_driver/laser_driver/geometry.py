"""Pointing math: the axis angles that put the beam through a point in the laser frame, and back.

The laser frame (config/hand_eye.yaml of the localizer) follows the camera's optical
convention: z along the beam at zero angles (towards the ground), x right, y down, metres.
Both units use the same signs: positive pan turns the beam towards +x, positive tilt
towards -y.

Angles here are the device's angles, what AIM takes: `commanded = geometric + offset`, where
the offsets are the angles the device reports when the beam points along the frame's axes
(the mechanical zero), and the limits apply to commanded angles. Limits must lie within
[-pi/2, pi/2], the forward hemisphere, where the solution is unique.

- PanTiltGeometry: two servos. Pan turns about y first, tilt about the pan-turned x:
  d(pan, tilt) = R_y(pan) R_x(tilt) (0, 0, 1) = (sin p cos t, -sin t, cos p cos t). The
  frame's origin is on the pan axis; the tilt axis crosses the beam `tilt_axis_offset_m`
  further along it (the beam starts on the tilt axis).
- GalvoGeometry: two mirrors. The first deflects in x (optical angle pan), the second,
  `mirror_separation_m` further along the path, in y (optical angle tilt); the frame's
  origin is the second mirror's pivot. d = R_x(tilt) (sin p, 0, cos p) =
  (sin p, -sin t cos p, cos t cos p), leaving the second mirror at (e tan p, 0, 0), so a
  point's x deflection depends on its distance: x = (sqrt(y^2 + z^2) + e) tan p. Angles
  are optical (twice a mirror's mechanical turn); the firmware halves them.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
import math

import numpy as np

HALF_PI = math.pi / 2


class OutOfReach(ValueError):
    """A point the unit cannot aim at: behind it, or needing angles beyond its limits."""


@dataclass(frozen=True, kw_only=True)
class _Pointing(ABC):
    """Offsets and limits shared by both units; subclasses supply the unit's kinematics."""

    pan_offset: float = 0.0                                # rad
    tilt_offset: float = 0.0                               # rad
    pan_limits: tuple[float, float] = (-HALF_PI, HALF_PI)  # commanded rad, (min, max)
    tilt_limits: tuple[float, float] = (-HALF_PI, HALF_PI)

    def __post_init__(self) -> None:
        for name in ('pan_offset', 'tilt_offset'):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f'{name} must be a finite angle in radians, got {getattr(self, name)}')
        for name in ('pan_limits', 'tilt_limits'):
            low, high = (float(v) for v in getattr(self, name))
            if not -HALF_PI <= low < high <= HALF_PI:
                raise ValueError(f'{name} must be (min, max) with -pi/2 <= min < max <= pi/2 rad, '
                                 f'got {getattr(self, name)}')
            object.__setattr__(self, name, (low, high))

    def angles_for(self, point_laser) -> tuple[float, float]:
        """(pan, tilt) commanded angles (rad) whose beam passes through `point_laser` (3 coordinates, m)."""
        point = np.asarray(point_laser, dtype=np.float64)
        if point.shape != (3,):
            raise ValueError(f'point must have 3 coordinates, got shape {point.shape}')
        if not np.all(np.isfinite(point)):
            raise OutOfReach(f'point {point.tolist()} is not finite')
        pan, tilt = self._solve(point)
        pan, tilt = pan + self.pan_offset, tilt + self.tilt_offset
        for name, value, (low, high) in (('pan', pan, self.pan_limits), ('tilt', tilt, self.tilt_limits)):
            if not low <= value <= high:
                raise OutOfReach(f'{_mm(point)} needs {name} {value:.4f} rad, outside [{low:.4f}, {high:.4f}]')
        return float(pan), float(tilt)

    def ray(self, pan: float, tilt: float) -> tuple[np.ndarray, np.ndarray]:
        """The beam at commanded (pan, tilt): its start point (m) and unit direction, laser frame."""
        return self._ray(pan - self.pan_offset, tilt - self.tilt_offset)

    def direction(self, pan: float, tilt: float) -> np.ndarray:
        """Unit beam direction at commanded (pan, tilt), laser frame."""
        return self.ray(pan, tilt)[1]

    @abstractmethod
    def _solve(self, point: np.ndarray) -> tuple[float, float]:
        """Geometric (pan, tilt) for a finite point; OutOfReach if no forward beam reaches it."""

    @abstractmethod
    def _ray(self, pan: float, tilt: float) -> tuple[np.ndarray, np.ndarray]:
        """Start and unit direction of the beam at geometric angles."""


@dataclass(frozen=True, kw_only=True)
class PanTiltGeometry(_Pointing):
    """Pan/tilt servos; `tilt_axis_offset_m` >= 0 from the pan axis to the tilt axis along the beam."""

    tilt_axis_offset_m: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.tilt_axis_offset_m) and self.tilt_axis_offset_m >= 0):
            raise ValueError(f'tilt_axis_offset_m must be a distance >= 0 m, got {self.tilt_axis_offset_m}')

    def _solve(self, point: np.ndarray) -> tuple[float, float]:
        x, y, z = point
        # The beam stays in the plane the pan turns about y, so pan is that of the point itself;
        # within the plane the beam starts at the tilt axis, tilt_axis_offset_m out.
        along = math.hypot(x, z) - self.tilt_axis_offset_m
        if z <= 0 or along <= 0:
            raise OutOfReach(f'{_mm(point)} is behind the unit (or between its axes)')
        return math.atan2(x, z), math.atan2(-y, along)

    def _ray(self, pan: float, tilt: float) -> tuple[np.ndarray, np.ndarray]:
        sp, cp, st, ct = math.sin(pan), math.cos(pan), math.sin(tilt), math.cos(tilt)
        origin = self.tilt_axis_offset_m * np.array([sp, 0.0, cp])
        return origin, np.array([sp * ct, -st, cp * ct])


@dataclass(frozen=True)
class GalvoGeometry(_Pointing):
    """Two-mirror galvo scanner, `mirror_separation_m` >= 0 between the x and the y mirror."""

    mirror_separation_m: float

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.mirror_separation_m) and self.mirror_separation_m >= 0):
            raise ValueError(f'mirror_separation_m must be a distance >= 0 m, got {self.mirror_separation_m}')

    def _solve(self, point: np.ndarray) -> tuple[float, float]:
        x, y, z = point
        if z <= 0:
            raise OutOfReach(f'{_mm(point)} is behind the unit')
        return math.atan2(x, math.hypot(y, z) + self.mirror_separation_m), math.atan2(-y, z)

    def _ray(self, pan: float, tilt: float) -> tuple[np.ndarray, np.ndarray]:
        sp, cp, st, ct = math.sin(pan), math.cos(pan), math.sin(tilt), math.cos(tilt)
        origin = np.array([self.mirror_separation_m * math.tan(pan), 0.0, 0.0])
        return origin, np.array([sp, -st * cp, ct * cp])


def _mm(point: np.ndarray) -> str:
    return 'point (' + ', '.join(f'{1000 * v:.1f}' for v in point) + ') mm'
