"""The disparity stage without ROS: CameraInfo to geometry, matching at a processing scale, the output's range."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from stereo_depth.sgbm import search_window, SgbmConfig, SgbmEstimator
from stereo_depth.stage import DisparityStage
from weed_common.stereo import OAK_D_SR, RectifiedStereo

STEREO = OAK_D_SR.scaled(0.25)   # 320x200, fx 190 px, 20 mm


def infos(stereo: RectifiedStereo) -> tuple[SimpleNamespace, SimpleNamespace]:
    """A pair's CameraInfo as the stage reads it (width, height, P)."""
    return tuple(SimpleNamespace(width=stereo.width, height=stereo.height, p=stereo.camera_info_fields(side)['p'])
                 for side in ('left', 'right'))


class ConstantDisparity:
    """A backend that reports the same disparity everywhere, and the size it was given."""

    name = 'constant'

    def __init__(self, disparity_px: float) -> None:
        self.disparity_px = disparity_px
        self.sizes: list[tuple[int, int]] = []

    def __call__(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        self.sizes.append((left.shape[1], left.shape[0]))
        return np.full(left.shape[:2], self.disparity_px, np.float32)


def test_a_half_scale_stage_matches_a_quarter_of_the_pixels_and_answers_in_input_pixels():
    backend = ConstantDisparity(6.0)
    made_for = []

    def backend_for(stereo: RectifiedStereo) -> ConstantDisparity:
        made_for.append(stereo)
        return backend

    stage = DisparityStage(backend_for, scale=0.5)
    stage.set_camera(*infos(STEREO))
    assert stage.stereo == STEREO and made_for == [STEREO.scaled(0.5)]
    pair = np.zeros((200, 320, 3), np.uint8)
    disparity = stage(pair, pair)
    assert backend.sizes == [(160, 100)] and disparity.shape == (200, 320)
    np.testing.assert_allclose(disparity, 12.0)   # 6 px at half the width is 12 input pixels
    # The same depth either way: Z = f T / d with the matching geometry's f or the input's.
    assert made_for[0].depth_from_disparity(6.0) == pytest.approx(STEREO.depth_from_disparity(12.0))
    stage.set_camera(*infos(STEREO))   # the same calibration again: the backend is kept
    assert len(made_for) == 1


def test_sgbm_search_range_and_output_range_follow_the_processing_scale():
    stage = DisparityStage(lambda stereo: SgbmEstimator(SgbmConfig(*search_window(stereo, 0.2, 0.0))), scale=0.5)
    stage.set_camera(*infos(STEREO))
    # At 160x100, fx 95 px: 0.2 m is 9.5 px of disparity, one step of 16; in input pixels twice that.
    assert stage.estimator.config.num_disparities == 16
    values = stage.output_range()
    assert (values.min_px, values.max_px, values.delta_px) == (0.0, 30.0, 1 / 8)
    assert search_window(OAK_D_SR, 0.2, 0.0) == (0, 80)   # 760 px * 0.02 m / 0.2 m = 76 px, rounded up to 16s
    # The working range 0.2-1 m: from 1 px below 1 m's 15.2 px, in 16s up to 0.2 m's 76 px.
    assert search_window(OAK_D_SR) == (14, 64)
    with pytest.raises(ValueError, match='max_depth_m=0.2 must be above min_depth_m=0.3'):
        search_window(OAK_D_SR, 0.3, 0.2)
    far_limited = DisparityStage(lambda stereo: SgbmEstimator(SgbmConfig(*search_window(stereo))), scale=0.5)
    far_limited.set_camera(*infos(OAK_D_SR))
    values = far_limited.output_range()
    assert (values.min_px, values.max_px) == (12.0, 74.0)   # 380 px: 7.6 px at 1 m, 38 at 0.2 m; window 6..37
    full = DisparityStage(lambda stereo: ConstantDisparity(1.0))
    full.set_camera(*infos(STEREO))
    assert full.output_range() == type(values)(0.0, 320.0, 1 / 16)


def test_an_unusable_camera_info_leaves_no_geometry_and_sizes_are_checked():
    stage = DisparityStage(lambda stereo: ConstantDisparity(1.0))
    left, right = infos(STEREO)
    with pytest.raises(ValueError, match=r'must be -fx\*B < 0 \(the ROS layout\)'):
        stage.set_camera(right, left)   # swapped
    assert stage.stereo is None and stage.estimator is None
    stage.set_camera(left, right)
    pair = np.zeros((200, 320, 3), np.uint8)
    assert stage.size_problem(pair, pair) is None
    assert stage.size_problem(pair, pair[:100]) == 'left 320x200, right 320x100, camera_info 320x200'
    with pytest.raises(ValueError, match='processing scale'):
        DisparityStage(lambda stereo: ConstantDisparity(1.0), scale=1.5)
