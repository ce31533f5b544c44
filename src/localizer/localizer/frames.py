"""The robot's static frame tree, as tf2 wants it: rigid transforms as translation + unit quaternion.

    base_link ──(camera mount: parameters)──> <camera optical frame> ──(hand-eye YAML)──> <laser frame>

tf2's convention: a transform with `header.frame_id` P and `child_frame_id` C holds the pose of C in P,
i.e. the matrix `P_from_C` that maps a point given in C into P (`p_P = P_from_C @ [p_C; 1]`). The
hand-eye YAML holds `laser_from_camera` (see `hand_eye`), which tf2 would read as the camera's pose in
the laser frame; the tree hangs the laser under the camera, so its transform is the inverse,
`camera_from_laser`. A tree needs one parent per frame: the camera is the laser unit's parent because
the calibration measures the one against the other, and `base_link` the camera's because the mount is
what a user measures on the robot.

Rotations from roll, pitch, yaw follow REP-103 and tf2's static_transform_publisher: about the fixed
x, y and z axes in that order, R = Rz(yaw) @ Ry(pitch) @ Rx(roll).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from localizer.hand_eye import HandEye


@dataclass(frozen=True)
class StaticTransform:
    parent_frame: str
    child_frame: str
    matrix: np.ndarray          # (4, 4) parent_from_child

    @property
    def translation(self) -> np.ndarray:
        return self.matrix[:3, 3].copy()

    @property
    def quaternion(self) -> np.ndarray:
        """(x, y, z, w), w >= 0 (tf2's order)."""
        return quaternion_from_rotation(self.matrix[:3, :3])


def rotation_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def matrix_from_xyz_rpy(xyz, rpy) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = rotation_from_rpy(*(float(v) for v in rpy))
    matrix[:3, 3] = np.asarray(xyz, dtype=np.float64)
    return matrix


def quaternion_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a proper rotation matrix, with w >= 0.

    From the largest of the four diagonal combinations (Shepperd), so no division by a small number
    near 180 degrees, where the trace alone loses the axis.
    """
    r = np.asarray(rotation, dtype=np.float64)
    trace = np.trace(r)
    candidates = [trace, r[0, 0], r[1, 1], r[2, 2]]
    largest = int(np.argmax(candidates))
    if largest == 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, s / 4]
    elif largest == 1:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [s / 4, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
    elif largest == 2:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 1] + r[1, 0]) / s, s / 4, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, s / 4, (r[1, 0] - r[0, 1]) / s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def matrix_from_translation_quaternion(translation, quaternion) -> np.ndarray:
    """The 4x4 of a translation and an (x, y, z, w) quaternion (normalised first)."""
    x, y, z, w = np.asarray(quaternion, dtype=np.float64) / np.linalg.norm(quaternion)
    matrix = np.eye(4)
    matrix[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    matrix[:3, 3] = np.asarray(translation, dtype=np.float64)
    return matrix


def invert_rigid(matrix: np.ndarray) -> np.ndarray:
    inverse = np.eye(4)
    inverse[:3, :3] = matrix[:3, :3].T
    inverse[:3, 3] = -matrix[:3, :3].T @ matrix[:3, 3]
    return inverse


def camera_tree(base_frame: str, camera_mount: np.ndarray, hand_eye: HandEye) -> list[StaticTransform]:
    """The two static transforms of the tree, parent to child.

    base -> camera optical frame is `camera_mount` (base_from_camera); camera optical frame -> laser frame
    is the inverse of the hand-eye's laser_from_camera.
    """
    camera, laser = hand_eye.child_frame, hand_eye.parent_frame
    return [StaticTransform(base_frame, camera, np.asarray(camera_mount, dtype=np.float64)),
            StaticTransform(camera, laser, invert_rigid(hand_eye.matrix))]
