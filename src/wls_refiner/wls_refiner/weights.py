"""Weight maps of the adaptive WLS energy (paper eq. 8-10).

    E(D) = Σ_p S(p) (D(p) - D_init(p))² + Λ(p) Σ_{q∈N(p)} w_pq (D(p) - D(q))²

Box convention: a box is (x_min, y_min, x_max, y_max) in edge coordinates, pixel column c spanning
[c, c + 1) (the detector's xyxy convention); the pixels it covers are weed_common.stereo's
`box_pixel_slices`: centre inside the closed box, clipped to the image, none for a box off the
image or with no area.
"""
from __future__ import annotations

from typing import Callable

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
    """max_k M_k(p) · values_k as an (H, W) float64 map; 0 where no box covers a pixel."""
    height, width = shape
    response = np.zeros(shape, dtype=np.float64)
    for box, value in zip(boxes, values):
        covered = response[box_pixel_slices(box, width, height)]
        np.maximum(covered, value, out=covered)
    return response


def smoothing_map(shape: tuple[int, int], boxes: np.ndarray, scores: np.ndarray, *,
                  lambda_background: float, lambda_target: float,
                  confidence_map: ConfidenceMap = identity_confidence) -> np.ndarray:
    """Eq. 9: Λ(p) = λ_bg - max_k M_k(p) f(s_k) (λ_bg - λ_t), (H, W) float64."""
    strength = np.clip(np.asarray(confidence_map(scores), dtype=np.float64), 0.0, 1.0)
    return lambda_background - box_response(shape, boxes, strength) * (lambda_background - lambda_target)


def fidelity_map(shape: tuple[int, int], boxes: np.ndarray, scores: np.ndarray, *, s_min: float) -> np.ndarray:
    """Eq. 10: S(p) = s_min + (1 - s_min) max_k M_k(p) s_k, (H, W) float64 in [s_min, 1]."""
    return s_min + (1.0 - s_min) * box_response(shape, boxes, scores)


def grey(guide: np.ndarray) -> np.ndarray:
    """(H, W) float32 intensity in [0, 1] of an HxW grey or HxWx3 RGB uint8 guide image."""
    guide = np.asarray(guide)
    if guide.dtype != np.uint8:
        raise ValueError(f'guide must be uint8, got {guide.dtype}')
    if guide.ndim == 3 and guide.shape[2] == 3:
        return guide.astype(np.float32) @ _LUMA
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

    def weight(difference: np.ndarray) -> np.ndarray:
        magnitude = np.abs(difference)
        # alpha = 2 (the default) as a product: a general power costs several times more.
        powered = magnitude * magnitude if alpha == 2.0 else magnitude ** np.float32(alpha)
        return np.maximum(np.exp(powered * np.float32(-1.0 / sigma)), np.float32(MIN_EDGE_WEIGHT))

    return weight(np.diff(intensity, axis=1)), weight(np.diff(intensity, axis=0))


def pair_weights(smoothing: np.ndarray, w_x: np.ndarray, w_y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edge weights of the energy's smoothness term with the per-pixel Λ folded in.

    Eq. 8 sums Λ(p) w_pq (D(p) - D(q))² over ordered neighbour pairs, so each unordered edge {p, q}
    appears twice and carries (Λ(p) + Λ(q)) w_pq: the exact energy, and symmetric by construction.
    """
    return ((smoothing[:, :-1] + smoothing[:, 1:]) * w_x,
            (smoothing[:-1, :] + smoothing[1:, :]) * w_y)
