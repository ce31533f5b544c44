"""OpenCV StereoSGBM as a disparity backend (the classical baseline).

Keeps the contract of `stereo_depth.estimator`: a rectified HxW grey or HxWx3 RGB uint8
pair in, HxW float32 positive left-view disparity in pixels out, NaN where invalid.
OpenCV's 1/16 px fixed-point output becomes float pixels; every pixel OpenCV marks as
unmatched, every column the search range cannot reach (x < min_disparity +
num_disparities), every speckle, every pixel failing the optional left-right check and
every non-positive disparity (no finite depth) is NaN.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import math

import cv2
import numpy as np

from stereo_depth.estimator import check_pair
from weed_common.stereo import RectifiedStereo

MODES = {'sgbm': cv2.STEREO_SGBM_MODE_SGBM, 'hh': cv2.STEREO_SGBM_MODE_HH,
         '3way': cv2.STEREO_SGBM_MODE_SGBM_3WAY, 'hh4': cv2.STEREO_SGBM_MODE_HH4}
_FIXED_POINT = 16.0  # OpenCV stores disparity in 1/16 px


# The OAK-D-SR's working range, close range for the laser: the disparity node's defaults, which set
# SGBM's search window (its time grows with the window's width).
NEAREST_DEPTH_M = 0.2
FARTHEST_DEPTH_M = 1.0


def check_depth_range(min_depth_m: float, max_depth_m: float) -> None:
    """Raise ValueError unless `max_depth_m` lies beyond `min_depth_m` (or is 0: no far limit)."""
    if max_depth_m and max_depth_m <= min_depth_m:
        raise ValueError(f'max_depth_m={max_depth_m} must be above min_depth_m={min_depth_m} (or 0: no far limit)')


def search_window(stereo: RectifiedStereo, min_depth_m: float = NEAREST_DEPTH_M,
                  max_depth_m: float = FARTHEST_DEPTH_M, min_disparity: int = 0) -> tuple[int, int]:
    """The SGBM window (min_disparity, num_disparities) for depths `min_depth_m`..`max_depth_m` in `stereo`'s images.

    In SgbmConfig's field order. The window starts 1 px below the farthest depth's disparity (a match on
    its first pixel is dropped as clipped: SgbmEstimator), or at `min_disparity` if that is larger, and
    reaches the nearest depth's in steps of 16 px; `max_depth_m` 0 puts no far limit on it.
    """
    check_depth_range(min_depth_m, max_depth_m)
    nearest_px = float(stereo.disparity_from_depth(min_depth_m))
    farthest_px = math.floor(float(stereo.disparity_from_depth(max_depth_m))) - 1 if max_depth_m else 0
    start = max(min_disparity, farthest_px, 0)
    return start, max(16, 16 * math.ceil((nearest_px - start) / 16))


@dataclass(frozen=True)
class SgbmConfig:
    """StereoSGBM parameters; disparities in pixels of the input images.

    min_disparity: smallest disparity searched (px, 0 for a parallel rectified rig).
    num_disparities: width of the search range (px, a positive multiple of 16); the
        largest disparity found is min_disparity + num_disparities - 1.
    block_size: matched block side (odd, 1..31 px); 3-7 suits SGBM's smoothness terms.
    p1, p2: penalties for a disparity change of 1 px and of more than 1 px between
        neighbours (p2 > p1); 0 derives them from block size and channels as OpenCV's
        sample does: 8 * c * block_size^2 and 32 * c * block_size^2.
    uniqueness_ratio: margin (%) by which the best cost must beat the second best.
    speckle_window_size: largest connected blob (px) treated as a speckle and removed;
        0 turns the filter off.
    speckle_range: largest disparity step (px) inside one connected component.
    pre_filter_cap: clip of the x-derivative prefilter (1..63).
    mode: 'sgbm' (5 directions, one pass), 'hh' (8 directions, full image memory),
        '3way' (faster, 3 directions), 'hh4' (4 directions, full memory).
    lr_check: match the right view too and drop pixels whose two disparities differ
        by more than lr_max_diff px (occlusions, mismatches); about doubles the time.
    lr_max_diff: tolerance of the left-right check (px).
    """

    min_disparity: int = 0
    num_disparities: int = 128
    block_size: int = 5
    p1: int = 0
    p2: int = 0
    uniqueness_ratio: int = 10
    speckle_window_size: int = 100
    speckle_range: int = 2
    pre_filter_cap: int = 63
    mode: str = '3way'
    lr_check: bool = True
    lr_max_diff: float = 1.0

    def __post_init__(self) -> None:
        if self.num_disparities <= 0 or self.num_disparities % 16:
            raise ValueError(f'num_disparities={self.num_disparities} must be a positive multiple of 16')
        if self.block_size < 1 or self.block_size > 31 or self.block_size % 2 == 0:
            raise ValueError(f'block_size={self.block_size} must be odd, 1..31')
        if self.mode not in MODES:
            raise ValueError(f"mode='{self.mode}' is not one of {list(MODES)}")
        if self.p1 < 0 or self.p2 < 0 or (self.p2 and self.p2 <= self.p1):
            raise ValueError(f'p1={self.p1}, p2={self.p2}: need 0 (derived) or 0 <= p1 < p2')
        if not 0 <= self.uniqueness_ratio <= 100:
            raise ValueError(f'uniqueness_ratio={self.uniqueness_ratio} must be a percentage, 0..100')
        if self.speckle_window_size < 0 or self.speckle_range < 0:
            raise ValueError('speckle_window_size and speckle_range must not be negative')
        if not 1 <= self.pre_filter_cap <= 63:
            raise ValueError(f'pre_filter_cap={self.pre_filter_cap} must be 1..63')
        if self.lr_max_diff < 0:
            raise ValueError(f'lr_max_diff={self.lr_max_diff} must not be negative')

    def penalties(self, channels: int) -> tuple[int, int]:
        area = channels * self.block_size ** 2
        return (self.p1 or 8 * area, self.p2 or 32 * area)


class SgbmEstimator:
    """A `DisparityEstimator` on OpenCV's semi-global block matching."""

    def __init__(self, config: SgbmConfig | None = None, **overrides) -> None:
        self.config = replace(config or SgbmConfig(), **overrides)
        self.name = 'sgbm'

    def _matcher(self, channels: int) -> cv2.StereoSGBM:
        c = self.config
        p1, p2 = c.penalties(channels)
        return cv2.StereoSGBM.create(
            minDisparity=c.min_disparity, numDisparities=c.num_disparities, blockSize=c.block_size, P1=p1, P2=p2,
            disp12MaxDiff=-1, preFilterCap=c.pre_filter_cap, uniquenessRatio=c.uniqueness_ratio,
            speckleWindowSize=c.speckle_window_size, speckleRange=c.speckle_range, mode=MODES[c.mode])

    def _to_pixels(self, raw: np.ndarray) -> np.ndarray:
        disparity = raw.astype(np.float32) / _FIXED_POINT
        # OpenCV writes (min_disparity - 1) * 16 for unmatched pixels and speckles; with a far limit on the
        # window, a match on its first pixel is more likely a farther surface clipped than one at that depth.
        floor = self.config.min_disparity + (1 if self.config.min_disparity > 0 else 0)
        disparity[raw < floor * _FIXED_POINT] = np.nan
        return disparity

    def __call__(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """Disparity of the left view (HxW float32 px, positive, NaN = invalid)."""
        check_pair(left, right)
        channels = 1 if left.ndim == 2 else left.shape[2]
        matcher = self._matcher(channels)
        disparity = self._to_pixels(matcher.compute(left, right))
        disparity[:, :self.config.min_disparity + self.config.num_disparities] = np.nan
        if self.config.lr_check:
            disparity[~self._left_right_consistent(matcher, left, right, disparity)] = np.nan
        disparity[~(disparity > 0)] = np.nan
        return disparity

    def _left_right_consistent(self, matcher: cv2.StereoSGBM, left: np.ndarray, right: np.ndarray,
                               disparity: np.ndarray) -> np.ndarray:
        """True where the right view's disparity at x - d agrees with d within lr_max_diff.

        The right view is matched as a left view of the mirrored pair, so one matcher and
        one set of parameters serve both directions. The mirrored pair is padded by the
        search range first: SGBM leaves its first columns unmatched, which would be the
        right view's last columns, where left pixels still find their partners.
        """
        pad = self.config.min_disparity + self.config.num_disparities
        mirrored = [cv2.copyMakeBorder(np.ascontiguousarray(image[:, ::-1]), 0, 0, pad, 0, cv2.BORDER_CONSTANT)
                    for image in (right, left)]
        right_disparity = self._to_pixels(matcher.compute(*mirrored))[:, pad:][:, ::-1]
        height, width = disparity.shape
        columns = np.arange(width, dtype=np.float32)[None, :]
        x_right = np.rint(columns - np.nan_to_num(disparity, nan=-1.0)).astype(np.int64)
        inside = np.isfinite(disparity) & (x_right >= 0) & (x_right < width)
        rows = np.broadcast_to(np.arange(height)[:, None], disparity.shape)
        seen = np.full(disparity.shape, np.nan, np.float32)
        seen[inside] = right_disparity[rows[inside], x_right[inside]]
        with np.errstate(invalid='ignore'):
            return np.abs(seen - disparity) <= self.config.lr_max_diff
