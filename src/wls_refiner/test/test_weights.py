"""Λ (eq. 9), S (eq. 10) and the edge weights on hand-made inputs."""
import numpy as np
import pytest

from wls_refiner import weights

SHAPE = (6, 8)
# Box A covers rows 1-3, columns 1-4; box B rows 2-4, columns 3-6 (overlap: rows 2-3, columns 3-4).
BOXES = np.array([[1.0, 1.0, 5.0, 4.0], [3.0, 2.0, 7.0, 5.0]])
SCORES = np.array([0.5, 0.8])


def expected_response(values):
    response = np.zeros(SHAPE)
    response[1:4, 1:5] = values[0]
    response[2:5, 3:7] = np.maximum(response[2:5, 3:7], values[1])
    return response


def test_smoothing_map_is_equation_9_with_the_maximum_over_overlapping_boxes():
    smoothing = weights.smoothing_map(SHAPE, BOXES, SCORES, lambda_background=10.0, lambda_target=2.0)
    expected = 10.0 - expected_response(SCORES) * (10.0 - 2.0)
    np.testing.assert_allclose(smoothing, expected)
    assert smoothing[0, 0] == 10.0            # background
    assert smoothing[1, 1] == pytest.approx(6.0)   # box A only: 10 - 0.5 * 8
    assert smoothing[2, 3] == pytest.approx(3.6)   # overlap, box B's 0.8 wins: 10 - 0.8 * 8


def test_fidelity_map_is_equation_10_with_the_maximum_over_overlapping_boxes():
    fidelity = weights.fidelity_map(SHAPE, BOXES, SCORES, s_min=0.1)
    np.testing.assert_allclose(fidelity, 0.1 + 0.9 * expected_response(SCORES))
    assert fidelity[0, 0] == pytest.approx(0.1)
    assert fidelity[2, 3] == pytest.approx(0.82)


def test_confidence_map_changes_smoothing_but_not_fidelity():
    squared = weights.smoothing_map(SHAPE, BOXES, SCORES, lambda_background=10.0, lambda_target=2.0,
                                    confidence_map=np.square)
    np.testing.assert_allclose(squared, 10.0 - expected_response(SCORES ** 2) * 8.0)


def test_box_pixel_convention_and_clipping():
    # Centres at c + 0.5: box x 0.4..2.6 holds columns 0, 1, 2; y 0.6..1.4 holds no centre.
    assert weights.box_response((3, 4), np.array([[0.4, 0.0, 2.6, 1.0]]), np.array([1.0]))[0].tolist() == [1, 1, 1, 0]
    assert not weights.box_response((3, 4), np.array([[0.0, 0.6, 4.0, 1.4]]), np.array([1.0])).any()
    partly_off = weights.box_response((3, 4), np.array([[-5.0, 2.0, 2.0, 9.0]]), np.array([1.0]))
    assert partly_off.tolist() == [[0, 0, 0, 0], [0, 0, 0, 0], [1, 1, 0, 0]]
    off_image = np.array([[10.0, 10.0, 20.0, 20.0], [-9.0, -9.0, -1.0, -1.0], [3.0, 1.0, 1.0, 2.0]])
    assert not weights.box_response((3, 4), off_image, np.ones(3)).any()


@pytest.mark.parametrize('boxes, scores, problem', [
    (np.zeros((2, 3)), np.zeros(2), 'Nx4'),
    (np.zeros((2, 4)), np.zeros(3), 'scores must have shape'),
    (np.array([[0, 0, np.nan, 1]]), np.ones(1), 'NaN'),
    (np.zeros((1, 4)), np.array([1.5]), r'\[0, 1\]'),
])
def test_bad_detections_are_refused(boxes, scores, problem):
    with pytest.raises(ValueError, match=problem):
        weights.check_detections(boxes, scores)


def test_no_detections_is_an_empty_pair():
    boxes, scores = weights.check_detections([], [])
    assert boxes.shape == (0, 4) and scores.shape == (0,)


def test_grey_is_bt601_in_unit_range():
    rgb = np.zeros((1, 2, 3), np.uint8)
    rgb[0, 0] = (255, 0, 0)
    rgb[0, 1] = (255, 255, 255)
    np.testing.assert_allclose(weights.grey(rgb), [[0.299, 1.0]])
    with pytest.raises(ValueError, match='uint8'):
        weights.grey(np.zeros((2, 2), np.float32))


def test_edge_weights_follow_the_exponential_form():
    intensity = np.array([[0.0, 0.1, 0.3], [0.0, 0.1, 0.3]])
    w_x, w_y = weights.edge_weights(intensity, alpha=2.0, sigma=0.01)
    assert w_x.dtype == w_y.dtype == np.float32   # the solver's precision
    np.testing.assert_allclose(w_x, [[np.exp(-1.0), np.exp(-4.0)]] * 2, rtol=1e-6)
    np.testing.assert_allclose(w_y, np.ones((1, 3)))
    w_x, _ = weights.edge_weights(np.array([[0.0, 1.0]]), alpha=1.0, sigma=1e-3)
    assert w_x[0, 0] == pytest.approx(weights.MIN_EDGE_WEIGHT, rel=1e-6)   # exp(-1000) floored: still connected
    with pytest.raises(ValueError, match='positive'):
        weights.edge_weights(intensity, sigma=0.0)


def test_pair_weights_add_both_ends_smoothing():
    smoothing = np.array([[1.0, 3.0], [5.0, 7.0]])
    c_x, c_y = weights.pair_weights(smoothing, np.full((2, 1), 0.5), np.full((1, 2), 2.0))
    np.testing.assert_allclose(c_x, [[2.0], [6.0]])
    np.testing.assert_allclose(c_y, [[12.0, 20.0]])
