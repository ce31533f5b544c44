"""The hand-eye calibration: a rigid 4x4 transform from the camera's optical frame to the laser frame.

YAML layout (config/hand_eye.yaml):

    parent_frame: laser_link                          # frame the transform maps into
    child_frame: oak_left_camera_optical_frame       # frame of the camera points
    matrix:                                           # p_laser = matrix @ [p_camera; 1]
      - [1.0, 0.0, 0.0, 0.0]
      ...

Validated on load: finite values, last row 0 0 0 1, a proper rotation (R^T R = I and det R = +1
within ROTATION_TOLERANCE). A calibration tool's slightly non-orthonormal result is refused,
not silently re-orthonormalised: the user should know their calibration is off.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

ROTATION_TOLERANCE = 1e-6


class HandEyeError(ValueError):
    """A hand-eye calibration that cannot be used; the message says what is wrong."""


@dataclass(frozen=True)
class HandEye:
    matrix: np.ndarray        # (4, 4) laser_from_camera
    parent_frame: str = 'laser_link'
    child_frame: str = 'camera_optical_frame'

    def __post_init__(self) -> None:
        matrix = np.asarray(self.matrix, dtype=np.float64)
        if matrix.shape != (4, 4):
            raise HandEyeError(f'hand-eye matrix must be 4x4, got shape {matrix.shape}')
        if not np.all(np.isfinite(matrix)):
            raise HandEyeError('hand-eye matrix contains NaN or inf')
        if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0], atol=ROTATION_TOLERANCE):
            raise HandEyeError(f'hand-eye matrix last row must be 0 0 0 1, got {matrix[3].tolist()}')
        rotation = matrix[:3, :3]
        orthonormality = np.abs(rotation.T @ rotation - np.eye(3)).max()
        if orthonormality > ROTATION_TOLERANCE:
            raise HandEyeError(f'hand-eye rotation is not orthonormal (max |R^T R - I| = {orthonormality:.2e})')
        if np.linalg.det(rotation) < 0:
            raise HandEyeError('hand-eye rotation has determinant -1 (a reflection: a left-handed frame?)')
        object.__setattr__(self, 'matrix', matrix)

    @classmethod
    def identity(cls, parent_frame: str = 'laser_link', child_frame: str = 'camera_optical_frame') -> HandEye:
        return cls(np.eye(4), parent_frame, child_frame)

    @classmethod
    def load(cls, path: str | Path) -> HandEye:
        try:
            data = yaml.safe_load(Path(path).read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise HandEyeError(f'cannot read hand-eye file {path}: {exc}') from None
        if not isinstance(data, dict) or 'matrix' not in data:
            raise HandEyeError(f'{path}: expected a mapping with a 4x4 "matrix"')
        try:
            matrix = np.array(data['matrix'], dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise HandEyeError(f'{path}: matrix is not numeric: {exc}') from None
        try:
            return cls(matrix, str(data.get('parent_frame', 'laser_link')),
                       str(data.get('child_frame', 'camera_optical_frame')))
        except HandEyeError as exc:
            raise HandEyeError(f'{path}: {exc}') from None

    def save(self, path: str | Path) -> None:
        Path(path).write_text(yaml.safe_dump({'parent_frame': self.parent_frame, 'child_frame': self.child_frame,
                                              'matrix': self.matrix.tolist()}, sort_keys=False))

    def to_laser(self, points_camera: np.ndarray) -> np.ndarray:
        """(..., 3) camera-frame points to the laser frame."""
        points = np.asarray(points_camera, dtype=np.float64)
        return points @ self.matrix[:3, :3].T + self.matrix[:3, 3]

    def to_camera(self, points_laser: np.ndarray) -> np.ndarray:
        """(..., 3) laser-frame points back to the camera frame (the inverse transform)."""
        points = np.asarray(points_laser, dtype=np.float64)
        return (points - self.matrix[:3, 3]) @ self.matrix[:3, :3]

    def rotate_to_laser(self, vectors_camera: np.ndarray) -> np.ndarray:
        """Free vectors (velocities) from the camera frame to the laser frame."""
        return np.asarray(vectors_camera, dtype=np.float64) @ self.matrix[:3, :3].T
