"""Rectification of a calibrated stereo pair (cv2.initUndistortRectifyMap + cv2.remap).

The maps come from each camera's K, D, R, P: from a `StereoCalibration` or straight
from raw CameraInfo fields, so the same code serves the calibration command's output
and a camera that publishes its own calibration. The rectified images are the pair
`StereoRectifier.stereo` (weed_common.stereo) describes: D zero, R identity, K = P[:, :3].
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from stereo_depth.calibration import CameraModel, StereoCalibration
from weed_common.stereo import RectifiedStereo


@dataclass(frozen=True)
class RectifyMap:
    """One camera's remap tables into its rectified image (fixed-point, as cv2.remap likes best)."""

    camera: CameraModel
    map1: np.ndarray
    map2: np.ndarray

    @classmethod
    def for_camera(cls, camera: CameraModel) -> RectifyMap:
        size = (camera.width, camera.height)
        map1, map2 = cv2.initUndistortRectifyMap(camera.k, camera.d, camera.r, camera.p[:, :3], size, cv2.CV_16SC2)
        return cls(camera, map1, map2)

    def apply(self, image: np.ndarray, interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
        """The rectified image (same size, dtype and channels); ValueError when the size does not match."""
        height, width = image.shape[:2]
        if (width, height) != (self.camera.width, self.camera.height):
            raise ValueError(f'{self.camera.name} image is {width}x{height}, its calibration is for '
                             f'{self.camera.width}x{self.camera.height}')
        return cv2.remap(image, self.map1, self.map2, interpolation, borderMode=cv2.BORDER_CONSTANT)


class StereoRectifier:
    """Rectifies left/right pairs of a calibrated rig into the rectified pair `stereo`.

    ValueError when the two calibrations are of different sizes, or their projections are not
    one rectified pair in the ROS layout (weed_common.stereo).
    """

    def __init__(self, left: CameraModel, right: CameraModel) -> None:
        if (left.width, left.height) != (right.width, right.height):
            raise ValueError(f'left calibration is for {left.width}x{left.height}, '
                             f'right for {right.width}x{right.height}')
        self.stereo = RectifiedStereo.from_projections(left.width, left.height, left.p, right.p)
        self.left, self.right = RectifyMap.for_camera(left), RectifyMap.for_camera(right)

    @classmethod
    def from_calibration(cls, calibration: StereoCalibration) -> StereoRectifier:
        return cls(calibration.left, calibration.right)

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.left.apply(left), self.right.apply(right)
