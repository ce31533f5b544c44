"""refine(): detection-guided adaptive WLS of a disparity (or depth) map, paper eq. 8-10."""
from __future__ import annotations

from typing import Literal

import numpy as np

from wls_refiner import solvers, weights

DEFAULT_LAMBDA_BACKGROUND = 20.0
DEFAULT_LAMBDA_TARGET = 0.5
DEFAULT_S_MIN = 0.1


def valid_mask(initial: np.ndarray, valid_range: tuple[float, float] | None = None) -> np.ndarray:
    """Pixels whose initial value is usable: finite, > 0 and, if given, inside [low, high]."""
    with np.errstate(invalid='ignore'):
        valid = np.isfinite(initial) & (initial > 0)
        if valid_range is not None:
            low, high = valid_range
            valid &= (initial >= low) & (initial <= high)
    return valid


def refine(initial: np.ndarray, guide: np.ndarray, boxes: np.ndarray, scores: np.ndarray, *,
           lambda_background: float = DEFAULT_LAMBDA_BACKGROUND,
           lambda_target: float = DEFAULT_LAMBDA_TARGET,
           s_min: float = DEFAULT_S_MIN,
           solver: Literal['fast', 'exact'] = 'fast',
           confidence_map: weights.ConfidenceMap = weights.identity_confidence,
           valid_range: tuple[float, float] | None = None,
           iterations: int = solvers.DEFAULT_ITERATIONS,
           **edge_params: float) -> np.ndarray:
    """Minimise eq. 8 with Λ from eq. 9 and S from eq. 10; returns the refined (H, W) float32 map.

    initial: (H, W) disparity in pixels (or depth; the energy is the same). Zero, negative, NaN,
        inf and values outside valid_range are invalid: their data weight is 0, so the result there
        is interpolated from valid neighbours, and pixels no valid value reaches (all-invalid
        input) come out NaN.
    guide: (H, W) grey or (H, W, 3) RGB uint8 left image; its BT.601 grey sets w_pq.
    boxes: (N, 4) pixel x_min, y_min, x_max, y_max (clipped; see weights for the pixel convention);
        scores: (N,) confidences in [0, 1]. N = 0 is plain WLS with lambda_background everywhere.
    lambda_background > lambda_target >= 0 are λ_bg and λ_t; s_min in (0, 1] the data weight
        outside boxes. confidence_map is f of eq. 9 (default f(s) = s), applied to an array.
    solver: 'fast' (separable, O(HW), `iterations` passes; the node's choice) or 'exact' (sparse
        direct solve, the reference).
    edge_params: alpha, sigma of w_pq = exp(-|ΔI|^alpha / sigma), ΔI in [0, 1] (weights.edge_weights).
    """
    initial = np.asarray(initial)
    if initial.ndim != 2 or initial.shape[0] < 2 or initial.shape[1] < 2:
        raise ValueError(f'initial must be an HxW map of at least 2x2, got shape {initial.shape}')
    intensity = weights.grey(guide)
    if intensity.shape != initial.shape:
        raise ValueError(f'guide is {intensity.shape[0]}x{intensity.shape[1]}, '
                         f'initial {initial.shape[0]}x{initial.shape[1]}')
    if not 0.0 <= lambda_target <= lambda_background:
        raise ValueError(f'need 0 <= lambda_target <= lambda_background, got {lambda_target}, {lambda_background}')
    if not 0.0 < s_min <= 1.0:
        raise ValueError(f's_min must lie in (0, 1], got {s_min}')
    if solver not in ('fast', 'exact'):
        raise ValueError(f"solver must be 'fast' or 'exact', got {solver!r}")
    boxes, scores = weights.check_detections(boxes, scores)

    shape = initial.shape
    smoothing = weights.smoothing_map(shape, boxes, scores, lambda_background=lambda_background,
                                      lambda_target=lambda_target, confidence_map=confidence_map)
    data_weight = weights.fidelity_map(shape, boxes, scores, s_min=s_min)
    np.copyto(data_weight, 0.0, where=~valid_mask(initial, valid_range))
    c_x, c_y = weights.pair_weights(smoothing, *weights.edge_weights(intensity, **edge_params))
    if solver == 'exact':
        refined = solvers.solve_exact(initial, data_weight, c_x, c_y)
    else:
        refined = solvers.solve_fast(initial, data_weight, c_x, c_y, iterations=iterations)
    return refined.astype(np.float32, copy=False)
