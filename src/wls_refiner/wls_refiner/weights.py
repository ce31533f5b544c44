"""Weight maps of the adaptive WLS energy (paper eq. 8-10).

    E(D) = Σ_p S(p) (D(p) - D_init(p))² + Λ(p) Σ_{q∈N(p)} w_pq (D(p) - D(q))²

Box convention: a box is (x_min, y_min, x_max, y_max) in edge coordinates, pixel column c spanning
[c, c + 1) (the detector's xyxy convention); the pixels it covers are weed_common.stereo's
`box_pixel_slices`: centre inside the closed box, clipped to the image, none for a box off the
image or with no area.
"""
from __future__ import annotations

from typing import Callable

import numba
import numpy as np

from weed_common.stereo import box_pixel_slices

ConfidenceMap = Callable[[np.ndarray], np.ndarray]

# BT.601 luma, the usual grey of an RGB camera image (float32: a uint8 image needs no more, and
# the edge weights of a 1280x800 frame cost half the time).
_LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32) / np.float32(255.0)
# Smallest edge weight: keeps the 4-neighbour grid connected (so the linear system is
# nonsingular whenever one pixel has data) without changing any result measurably.
MIN_EDGE_WEIGHT = 1e-8


def identity_confidence(scores: np.ndarray) -> np.ndarray:
    """f(s) = s, the paper's mapping of a detection confidence to smoothing reduction."""
    return scores


# Named choices of f for the node's `confidence_mapping` parameter.
CONFIDENCE_MAPS: dict[str, ConfidenceMap] = {
    'linear': identity_confidence,
    'square': np.square,   # only confident detections relax the smoothing much
    'sqrt': np.sqrt,       # even weak detections relax it
}


def check_detections(boxes: np.ndarray, scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4) float64 boxes and (N,) float64 scores in [0, 1]; ValueError naming the problem."""
    boxes = np.asarray(boxes, dtype=np.float64)
    scores = np.asarray(scores, dtype=np.float64)
    if boxes.size == 0 and scores.size == 0:
        return boxes.reshape(0, 4), scores.reshape(0)
    if boxes.ndim != 2 or boxes.shape[1] != 4:
        raise ValueError(f'boxes must be an Nx4 array (x_min, y_min, x_max, y_max), got shape {boxes.shape}')
    if scores.shape != (boxes.shape[0],):
        raise ValueError(f'scores must have shape ({boxes.shape[0]},) to match the boxes, got {scores.shape}')
    if not np.all(np.isfinite(boxes)):
        raise ValueError('boxes contain NaN or inf')
    if not np.all((scores >= 0.0) & (scores <= 1.0)):
        raise ValueError(f'scores must lie in [0, 1], got {scores}')
    return boxes, scores


def box_response(shape: tuple[int, int], boxes: np.ndarray, values: np.ndarray) -> np.ndarray:
    """max_k M_k(p) · values_k as an (H, W) float32 map; 0 where no box covers a pixel."""
    height, width = shape
    response = np.zeros(shape, dtype=np.float32)
    for box, value in zip(boxes, np.asarray(values, dtype=np.float32)):
        covered = response[box_pixel_slices(box, width, height)]
        np.maximum(covered, value, out=covered)
    return response


def smoothing_map(shape: tuple[int, int], boxes: np.ndarray, scores: np.ndarray, *,
                  lambda_background: float, lambda_target: float,
                  confidence_map: ConfidenceMap = identity_confidence) -> np.ndarray:
    """Eq. 9: Λ(p) = λ_bg - max_k M_k(p) f(s_k) (λ_bg - λ_t), (H, W) float32."""
    strength = np.clip(np.asarray(confidence_map(scores), dtype=np.float64), 0.0, 1.0)
    smoothing = box_response(shape, boxes, strength)
    smoothing *= np.float32(lambda_target - lambda_background)
    smoothing += np.float32(lambda_background)
    return smoothing


def fidelity_map(shape: tuple[int, int], boxes: np.ndarray, scores: np.ndarray, *, s_min: float) -> np.ndarray:
    """Eq. 10: S(p) = s_min + (1 - s_min) max_k M_k(p) s_k, (H, W) float32 in [s_min, 1]."""
    fidelity = box_response(shape, boxes, scores)
    fidelity *= np.float32(1.0 - s_min)
    fidelity += np.float32(s_min)
    return fidelity


@numba.njit(parallel=True, cache=True)
def _luma(rgb, luma, out):
    for r in numba.prange(rgb.shape[0]):
        for c in range(rgb.shape[1]):
            out[r, c] = luma[0] * rgb[r, c, 0] + luma[1] * rgb[r, c, 1] + luma[2] * rgb[r, c, 2]


def grey(guide: np.ndarray) -> np.ndarray:
    """(H, W) float32 intensity in [0, 1] of an HxW grey or HxWx3 RGB uint8 guide image."""
    guide = np.asarray(guide)
    if guide.dtype != np.uint8:
        raise ValueError(f'guide must be uint8, got {guide.dtype}')
    if guide.ndim == 3 and guide.shape[2] == 3:
        intensity = np.empty(guide.shape[:2], np.float32)
        _luma(guide, _LUMA, intensity)
        return intensity
    if guide.ndim == 2:
        return guide.astype(np.float32) / np.float32(255.0)
    raise ValueError(f'guide must be HxW or HxWx3, got shape {guide.shape}')


DEFAULT_EDGE_ALPHA = 2.0
DEFAULT_EDGE_SIGMA = 0.01


def edge_weights(intensity: np.ndarray, *, alpha: float = DEFAULT_EDGE_ALPHA,
                 sigma: float = DEFAULT_EDGE_SIGMA) -> tuple[np.ndarray, np.ndarray]:
    """w_pq = exp(-|I_p - I_q|^alpha / sigma) on the 4-neighbour edges, I in [0, 1].

    Returns (w_x, w_y): w_x[r, c] joins (r, c)-(r, c+1), shape (H, W-1); w_y[r, c] joins
    (r, c)-(r+1, c), shape (H-1, W). Values in [MIN_EDGE_WEIGHT, 1]. The defaults make an edge of
    0.1 (25 grey levels) weigh exp(-1) and one of 0.2 weigh exp(-4): a Gaussian range kernel.
    """
    if not alpha > 0.0 or not sigma > 0.0:
        raise ValueError(f'edge parameters must be positive, got alpha={alpha}, sigma={sigma}')

    intensity = np.ascontiguousarray(intensity, dtype=np.float32)
    height, width = intensity.shape
    exponents = (np.empty((height, width - 1), np.float32), np.empty((height - 1, width), np.float32))
    _edge_exponents(intensity, np.float32(alpha), np.float32(-1.0 / sigma), *exponents)
    for exponent in exponents:   # numpy's exp is vectorised, a compiled loop's is not
        np.exp(exponent, out=exponent)
        np.maximum(exponent, np.float32(MIN_EDGE_WEIGHT), out=exponent)
    return exponents


@numba.njit(parallel=True, cache=True)
def _edge_exponents(intensity, alpha, factor, along_rows, along_columns):
    """-|ΔI|^alpha / sigma (factor = -1 / sigma) on the edges of both directions."""
    height, width = intensity.shape
    for r in numba.prange(height):
        for c in range(width - 1):
            difference = intensity[r, c + 1] - intensity[r, c]
            # alpha = 2 (the default) as a product: a general power costs several times more.
            powered = difference * difference if alpha == 2 else abs(difference) ** alpha
            along_rows[r, c] = powered * factor
        if r < height - 1:
            for c in range(width):
                difference = intensity[r + 1, c] - intensity[r, c]
                powered = difference * difference if alpha == 2 else abs(difference) ** alpha
                along_columns[r, c] = powered * factor


def pair_weights(smoothing: np.ndarray, w_x: np.ndarray, w_y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edge weights of the energy's smoothness term with the per-pixel Λ folded in, float32.

    Eq. 8 sums Λ(p) w_pq (D(p) - D(q))² over ordered neighbour pairs, so each unordered edge {p, q}
    appears twice and carries (Λ(p) + Λ(q)) w_pq: the exact energy, and symmetric by construction.
    """
    smoothing = np.ascontiguousarray(smoothing, dtype=np.float32)
    c_x, c_y = np.asarray(w_x, np.float32).copy(), np.asarray(w_y, np.float32).copy()
    _fold_smoothing(smoothing, c_x, c_y)
    return c_x, c_y


@numba.njit(parallel=True, cache=True)
def _fold_smoothing(smoothing, c_x, c_y):
    """Multiply every edge's weight by Λ_p + Λ_q, in place."""
    height, width = smoothing.shape
    for r in numba.prange(height):
        for c in range(width - 1):
            c_x[r, c] *= smoothing[r, c] + smoothing[r, c + 1]
        if r < height - 1:
            for c in range(width):
                c_y[r, c] *= smoothing[r, c] + smoothing[r + 1, c]
