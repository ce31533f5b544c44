"""The disparity stage without ROS: a backend on a rectified pair described by its CameraInfo, at a processing scale.

What the disparity node does between its topics. The pair's geometry comes from its two
CameraInfo messages (weed_common.stereo, parsed once per calibration); each pair is matched at
`scale` of the input resolution and its disparity returned in input pixels; and the stage says
what range and step its output has (DisparityImage's min_disparity, max_disparity, delta_d).
A backend is made for the geometry it matches at (SGBM's search range follows from fx, the
baseline and the size), again whenever the calibration changes.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from stereo_depth.estimator import DisparityEstimator
from stereo_depth.sgbm import SgbmEstimator
from weed_common.stereo import RectifiedStereo

SGBM_QUANTUM_PX = 1 / 16  # OpenCV's fixed-point step; RAFT-Stereo's float output is reported with the same
MIN_MATCHING_SIDE_PX = 16  # the smallest image side a backend matches (estimator.check_pair)

# A backend for the geometry of the images it is given (the matching size).
BackendFactory = Callable[[RectifiedStereo], DisparityEstimator]


@dataclass(frozen=True)
class DisparityRange:
    """The smallest and largest disparity a backend can report, and its step, in input pixels."""

    min_px: float
    max_px: float
    delta_px: float


class DisparityStage:
    """Disparity of rectified pairs at `scale` of their resolution, in input pixels, for the pair's CameraInfo."""

    def __init__(self, backend: BackendFactory, scale: float = 1.0) -> None:
        if not 0 < scale <= 1:
            raise ValueError(f'processing scale must lie in (0, 1], got {scale}')
        self.scale = scale
        self._backend = backend
        self.stereo: RectifiedStereo | None = None   # the input images' geometry
        self.estimator: DisparityEstimator | None = None
        self._source: tuple | None = None

    def set_camera(self, left_info, right_info) -> None:
        """Adopt the pair's CameraInfo (anything with width, height, p); a new calibration makes a new backend.

        ValueError naming the problem when the infos are not one rectified pair in the ROS layout;
        the stage then has no geometry until a usable pair comes.
        """
        source = (left_info.width, left_info.height, tuple(left_info.p),
                  right_info.width, right_info.height, tuple(right_info.p))
        if source == self._source:
            return
        try:
            stereo = RectifiedStereo.from_camera_info(left_info, right_info)
        except ValueError:
            self.stereo = self.estimator = self._source = None
            raise
        self.set_stereo(stereo)
        self._source = source

    def set_stereo(self, stereo: RectifiedStereo) -> None:
        """Adopt the input images' geometry directly (tools that read it from a bag or a file) and make its backend."""
        self.stereo, self._source = stereo, None
        self.estimator = self._backend(self.matching_geometry())

    def matching_size(self, width: int, height: int) -> tuple[int, int]:
        """(width, height) a pair of this size is matched at."""
        if self.scale == 1.0:
            return width, height
        return (max(MIN_MATCHING_SIDE_PX, round(width * self.scale)),
                max(MIN_MATCHING_SIDE_PX, round(height * self.scale)))

    def matching_geometry(self) -> RectifiedStereo:
        """The geometry of the images the backend sees."""
        return self.stereo.resized(*self.matching_size(self.stereo.width, self.stereo.height))

    def size_problem(self, left: np.ndarray, right: np.ndarray) -> str | None:
        """What is wrong with a pair's sizes against each other and the CameraInfo; None when nothing is."""
        if left.shape != right.shape or left.shape[:2] != (self.stereo.height, self.stereo.width):
            return (f'left {left.shape[1]}x{left.shape[0]}, right {right.shape[1]}x{right.shape[0]}, '
                    f'camera_info {self.stereo.width}x{self.stereo.height}')
        return None

    def __call__(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """The left view's HxW float32 disparity in input pixels (NaN = invalid); ValueError from the backend."""
        height, width = left.shape[:2]
        size = self.matching_size(width, height)
        if size == (width, height):
            return self.estimator(left, right)
        small = self.estimator(*(cv2.resize(image, size, interpolation=cv2.INTER_AREA) for image in (left, right)))
        # Nearest-neighbour: interpolating would smear NaN holes and blend across depth edges.
        return cv2.resize(small, (width, height), interpolation=cv2.INTER_NEAREST) * np.float32(width / size[0])

    def output_range(self) -> DisparityRange:
        """The SGBM search range, or [0, width] for a backend that can give any disparity, in input pixels."""
        delta = SGBM_QUANTUM_PX / self.scale
        if isinstance(self.estimator, SgbmEstimator):
            config = self.estimator.config
            return DisparityRange(float(config.min_disparity) / self.scale,
                                  float(config.min_disparity + config.num_disparities - 1) / self.scale, delta)
        return DisparityRange(0.0, float(self.stereo.width), delta)
