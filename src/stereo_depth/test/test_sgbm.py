"""SGBM on synthetic shifts with a known answer and on real Middlebury scenes."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from stereo_depth.metrics import disparity_metrics
from stereo_depth.sgbm import SgbmConfig, SgbmEstimator
from stereo_depth.stereo_data import aloe, cones, motorcycle

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'sgbm.yaml'


def shifted_pair(disparity: float, height: int = 96, width: int = 160, seed: int = 0):
    """A textured pair with one constant disparity: right(x - d) = left(x), sampled bilinearly."""
    rng = np.random.default_rng(seed)
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (height, width + 64)).astype(np.float32), (0, 0), 1.2)
    texture = cv2.normalize(texture, None, 0, 255, cv2.NORM_MINMAX)
    rows, columns = np.mgrid[0:height, 0:width].astype(np.float32)
    left = cv2.remap(texture, columns + 8, rows, cv2.INTER_LINEAR)
    right = cv2.remap(texture, columns + 8 + disparity, rows, cv2.INTER_LINEAR)
    return np.rint(left).astype(np.uint8), np.rint(right).astype(np.uint8)


def test_yaml_defaults_match_the_code():
    values = yaml.safe_load(CONFIG.read_text())['/**']['ros__parameters']['sgbm']
    assert values == {name: getattr(SgbmConfig(), name) for name in SgbmConfig.__dataclass_fields__}


@pytest.mark.parametrize('true_disparity', [6.0, 11.25, 17.5])
def test_constant_shift_is_found_to_a_fraction_of_a_pixel(true_disparity):
    left, right = shifted_pair(true_disparity)
    estimator = SgbmEstimator(num_disparities=32)
    disparity = estimator(left, right)
    assert disparity.dtype == np.float32 and disparity.shape == left.shape
    assert np.isnan(disparity[:, :32]).all()  # x < min_disparity + num_disparities cannot be searched fully
    valid = disparity[:, 32:]
    # Measured: density 98.9-99.0 %, median error 0-0.125 px, largest 0.56-0.94 px; bounds with margin.
    assert np.isfinite(valid).mean() > 0.95
    assert np.nanmedian(np.abs(valid - true_disparity)) < 0.2
    assert np.nanmax(np.abs(valid - true_disparity)) < 1.5


def test_rgb_and_grey_inputs_agree_and_min_disparity_shifts_the_range():
    left, right = shifted_pair(21.5)
    grey = SgbmEstimator(num_disparities=32)(left, right)
    rgb = SgbmEstimator(num_disparities=32)(np.dstack([left] * 3), np.dstack([right] * 3))
    assert np.nanmedian(np.abs(rgb - 21.5)) < 0.2 and np.nanmedian(np.abs(grey - 21.5)) < 0.2
    # Searching 16..47 px instead of 0..31 px: the same answer, one more invalid border band.
    offset = SgbmEstimator(min_disparity=16, num_disparities=32)(left, right)
    assert np.isnan(offset[:, :48]).all()
    assert np.nanmedian(np.abs(offset - 21.5)) < 0.2  # measured 0.125 px


def test_a_window_with_a_far_limit_drops_matches_on_its_first_pixel_and_most_of_a_farther_surface():
    estimator = SgbmEstimator(min_disparity=14, num_disparities=32)   # search_window's 1 px below 15 px
    near = estimator(*shifted_pair(16.0))[:, 46:]
    assert np.isfinite(near).mean() > 0.95 and np.nanmedian(np.abs(near - 16.0)) < 0.2
    edge = estimator(*shifted_pair(14.5))[:, 46:]   # inside the window, but on its first pixel: taken as clipped
    assert np.isnan(edge).all()
    farther = estimator(*shifted_pair(8.0))[:, 46:]   # beyond the far limit: no disparity, or a wrong one
    assert np.isfinite(farther).mean() < 0.5 and not (farther < 15.0).any()


def test_invalid_parameters_and_inputs_are_refused_by_name():
    with pytest.raises(ValueError, match='num_disparities=24 must be a positive multiple of 16'):
        SgbmConfig(num_disparities=24)
    with pytest.raises(ValueError, match='block_size=4'):
        SgbmConfig(block_size=4)
    with pytest.raises(ValueError, match="mode='fast'"):
        SgbmConfig(mode='fast')
    with pytest.raises(ValueError, match='p1=100, p2=50'):
        SgbmConfig(p1=100, p2=50)
    with pytest.raises(ValueError, match='differ in size'):
        SgbmEstimator()(np.zeros((64, 64), np.uint8), np.zeros((64, 65), np.uint8))
    with pytest.raises(ValueError, match='uint8'):
        SgbmEstimator()(np.zeros((64, 64), np.float32), np.zeros((64, 64), np.float32))


def test_cones_non_occluded(shared_data):
    sample = next(cones(shared_data))
    checked = disparity_metrics(SgbmEstimator(num_disparities=64)(sample.left, sample.right), sample.disparity,
                                sample.mask)
    unchecked = disparity_metrics(SgbmEstimator(num_disparities=64, lr_check=False)(sample.left, sample.right),
                                  sample.disparity, sample.mask)
    # Measured (defaults, 64 disparities): bad-2 2.13 %, density 87.8 %, EPE 0.335 px, bad-2 with missing 14.0 %.
    assert checked.bad2 < 0.03
    assert checked.density > 0.84
    assert checked.epe < 0.42
    # The left-right check trades density for accuracy: measured bad-2 2.69 % -> 2.13 %, density 89.6 % -> 87.8 %.
    assert checked.bad2 < unchecked.bad2 and checked.density < unchecked.density


def test_aloe_full_size(shared_data):
    sample = next(aloe(shared_data))
    assert sample.left.shape == (1110, 1282, 3) and sample.search_range() == 224
    metrics = disparity_metrics(SgbmEstimator(num_disparities=224)(sample.left, sample.right), sample.disparity)
    # Measured (defaults, 224 disparities, all GT pixels: Aloe has no occlusion mask): bad-2 1.87 %, density
    # 69.9 % (the 224 unsearchable left columns alone are 17 % of the image), EPE 0.78 px.
    assert metrics.bad2 < 0.028
    assert metrics.density > 0.66
    assert metrics.epe < 0.95


def test_motorcycle_quarter_size():
    sample = next(motorcycle())  # bundled in scikit-image's wheel: no shared data needed
    search = sample.search_range()
    metrics = disparity_metrics(SgbmEstimator(num_disparities=search)(sample.left, sample.right), sample.disparity)
    # Measured (defaults, stereo-eval's search range): bad-2 5.08 %, density 84.3 %, EPE 0.855 px.
    assert metrics.bad2 < 0.065
    assert metrics.density > 0.80
    assert metrics.epe < 1.0
