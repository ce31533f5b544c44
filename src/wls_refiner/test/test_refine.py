"""refine() on a synthetic scene: a raised box-shaped plant on a sloped soil, noise and holes."""
import time

import numpy as np
import pytest

from wls_refiner import refine, solvers, weights
from wls_refiner.refinement import valid_mask

BOX = (40.0, 30.0, 90.0, 70.0)   # the detection: columns 40-89, rows 30-69


@pytest.fixture(scope='module')
def scene():
    rng = np.random.default_rng(0)
    height, width = 96, 128
    rows, cols = np.mgrid[0:height, 0:width]
    truth = 40.0 + 0.05 * rows                       # soil, disparity in pixels
    plant = (cols >= 50) & (cols < 80) & (rows >= 38) & (rows < 62)
    truth[plant] += 12.0                             # the plant stands out of the soil
    guide = 90.0 + 0.3 * cols
    guide[plant] = 170.0
    guide = np.clip(guide + rng.normal(0.0, 3.0, truth.shape), 0, 255).astype(np.uint8)
    initial = (truth + rng.normal(0.0, 1.0, truth.shape)).astype(np.float32)
    holes = rng.random(truth.shape) < 0.1
    initial[holes] = 0.0
    initial[5:20, 5:30] = np.nan
    inside = (cols >= 40) & (cols < 90) & (rows >= 30) & (rows < 70)
    return {'truth': truth, 'guide': guide, 'initial': initial, 'holes': holes, 'inside': inside}


def detections(score=0.9):
    return np.array([BOX]), np.array([score])


def test_fast_matches_exact_inside_the_box(scene):
    boxes, scores = detections()
    started = time.perf_counter()
    exact = refine(scene['initial'], scene['guide'], boxes, scores, solver='exact')
    exact_s = time.perf_counter() - started
    started = time.perf_counter()
    fast = refine(scene['initial'], scene['guide'], boxes, scores, solver='fast')
    fast_s = time.perf_counter() - started
    print(f'96x128: exact {exact_s * 1e3:.1f} ms, fast {fast_s * 1e3:.1f} ms')
    assert fast.dtype == np.float32 and fast.shape == scene['initial'].shape
    relative = np.abs(fast - exact) / np.abs(exact)
    assert np.median(relative[scene['inside']]) < 0.01   # measured 0.09 %
    assert np.all(np.isfinite(fast)) and np.all(np.isfinite(exact))   # holes and the NaN patch filled


def test_the_float32_solve_is_the_float64_one_to_single_precision(scene):
    # The refiner solves in float32; in float64 the same passes are the solver's earlier arithmetic.
    boxes, scores = detections()
    data_weight = weights.fidelity_map(scene['initial'].shape, boxes, scores, s_min=0.1)
    data_weight[~valid_mask(scene['initial'])] = 0.0
    smoothing = weights.smoothing_map(scene['initial'].shape, boxes, scores, lambda_background=20.0, lambda_target=0.5)
    c_x, c_y = weights.pair_weights(smoothing, *weights.edge_weights(weights.grey(scene['guide'])))
    single = solvers.solve_fast(scene['initial'], data_weight, c_x, c_y)
    double = solvers.solve_fast(scene['initial'], *(a.astype(np.float64) for a in (data_weight, c_x, c_y)))
    assert single.dtype == np.float32 and double.dtype == np.float64
    relative = np.abs(single - double) / np.abs(double)
    print(f'float32 against float64: median {np.median(relative):.1e}, largest {relative.max():.1e}')
    assert relative.max() < 1e-4


def test_refinement_moves_the_box_towards_the_truth(scene):
    refined = refine(scene['initial'], scene['guide'], *detections())
    usable = scene['inside'] & ~scene['holes']
    before = np.median(np.abs(scene['initial'] - scene['truth'])[usable])
    after = np.median(np.abs(refined - scene['truth'])[scene['inside']])
    assert after < 0.3 * before   # measured 0.66 px before, about 0.1 px after


def plain_wls(initial, guide, lambda_background, s_min):
    """Non-adaptive WLS built by hand: Λ = λ_bg and S = s_min everywhere."""
    smoothing = np.full(initial.shape, lambda_background)
    data_weight = np.where(valid_mask(initial), s_min, 0.0)
    c_x, c_y = weights.pair_weights(smoothing, *weights.edge_weights(weights.grey(guide)))
    return solvers.solve_exact(initial.astype(np.float64), data_weight, c_x, c_y)


@pytest.mark.parametrize('boxes, scores', [
    (np.zeros((0, 4)), np.zeros(0)),                           # no detections
    (np.array([[200.0, 10.0, 260.0, 50.0]]), np.array([0.9])),  # a box off the image
    (np.array([BOX]), np.array([0.0])),                         # a zero-confidence box
])
def test_no_effective_detection_is_plain_wls_with_lambda_background(scene, boxes, scores):
    refined = refine(scene['initial'], scene['guide'], boxes, scores, solver='exact',
                     lambda_background=20.0, s_min=0.1)
    expected = plain_wls(scene['initial'], scene['guide'], 20.0, 0.1)
    np.testing.assert_allclose(refined, expected, rtol=1e-5)


def test_invalid_values_never_leak(scene):
    initial = scene['initial'].copy()
    initial[50, 60] = 1e6        # out of the valid range
    initial[10, 100] = -5.0
    initial[80, 20] = np.inf
    for solver in ('fast', 'exact'):
        refined = refine(initial, scene['guide'], *detections(), solver=solver, valid_range=(1.0, 200.0))
        assert np.all(np.isfinite(refined))
        assert refined.max() < 60.0 and refined.min() > 35.0   # truth spans 40-56.75, noise 1 px


def test_all_invalid_gives_nan():
    initial = np.full((8, 9), np.nan, np.float32)
    initial[0, 0] = 0.0
    guide = np.zeros((8, 9), np.uint8)
    for solver in ('fast', 'exact'):
        refined = refine(initial, guide, *detections(), solver=solver)
        assert refined.dtype == np.float32 and np.all(np.isnan(refined))


def test_rgb_guide_is_accepted(scene):
    rgb = np.repeat(scene['guide'][..., None], 3, axis=2)
    np.testing.assert_allclose(refine(scene['initial'], rgb, *detections()),
                               refine(scene['initial'], scene['guide'], *detections()), rtol=1e-5)   # float32


@pytest.mark.parametrize('change, problem', [
    ({'guide': np.zeros((4, 4), np.uint8)}, 'guide is 4x4'),
    ({'solver': 'sparse'}, 'solver'),
    ({'lambda_target': 50.0}, 'lambda_target'),
    ({'s_min': 0.0}, 's_min'),
    ({'scores': np.array([2.0])}, r'\[0, 1\]'),
    ({'sigma': -1.0}, 'positive'),
])
def test_bad_arguments_are_refused(scene, change, problem):
    boxes, scores = detections()
    arguments = {'initial': scene['initial'], 'guide': scene['guide'], 'boxes': boxes, 'scores': scores} | change
    with pytest.raises(ValueError, match=problem):
        refine(**arguments)
