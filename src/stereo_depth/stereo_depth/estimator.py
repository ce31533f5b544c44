"""The contract every disparity backend keeps, so nodes, evaluation and the WLS refiner can take any of them.

Input: a rectified pair as two HxWx3 uint8 RGB images (or HxW uint8 grey) of equal
size. Output: HxW float32 left-view disparity in pixels of the input images, positive,
`x_right = x_left - d` (so depth `Z = f * B / d`), NaN where the backend has no valid
estimate (occlusions, texture-less areas for SGBM). RAFT-Stereo's official forward returns
the negative x-flow; our backends return positive disparity.
"""
from __future__ import annotations

import statistics
import time
from typing import Protocol

import numpy as np


class DisparityEstimator(Protocol):
    name: str  # short backend name for logs and reports, e.g. 'sgbm', 'raft-realtime'

    def __call__(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """Disparity of the left view (HxW float32 px, positive, NaN = invalid)."""
        ...


def check_pair(left: np.ndarray, right: np.ndarray) -> None:
    """Raise ValueError naming the problem when a pair cannot be matched."""
    if left.shape != right.shape:
        raise ValueError(f'left {left.shape} and right {right.shape} images differ in size')
    if left.ndim not in (2, 3) or (left.ndim == 3 and left.shape[2] not in (1, 3)):
        raise ValueError(f'images must be HxW or HxWx3, got {left.shape}')
    if left.dtype != np.uint8 or right.dtype != np.uint8:
        raise ValueError(f'images must be uint8, got {left.dtype} and {right.dtype}')
    if min(left.shape[:2]) < 16:
        raise ValueError(f'images of {left.shape[1]}x{left.shape[0]} are too small to match')


def median_seconds(estimator: DisparityEstimator, left: np.ndarray, right: np.ndarray, repeats: int = 3) -> float:
    """Median wall-clock seconds of one call on the pair, after one untimed warm-up call."""
    estimator(left, right)
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        estimator(left, right)
        times.append(time.perf_counter() - started)
    return statistics.median(times)
