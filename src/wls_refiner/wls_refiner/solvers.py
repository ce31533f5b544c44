"""Minimisers of E(D) = Σ_p a_p (D_p - f_p)² + Σ_{edges pq} c_pq (D_p - D_q)² on the 4-neighbour grid.

a is the data weight (S of eq. 10, 0 where the initial value is invalid), f the initial map and
c the symmetric edge weights ((Λ_p + Λ_q) w_pq, see weights.pair_weights). Setting the gradient to
zero gives the normal equations (A + L_c) D = A f, A = diag(a), L_c the weighted graph Laplacian.

Both solvers return an (H, W) float64 map that is, at every pixel, a weighted mean of the valid
initial values (the operators are non-negative and keep constants), so an invalid initial value
never leaks into the result; pixels no valid data reaches are NaN.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

# The fast solver's data weight floor: keeps every 1D system strictly diagonally dominant
# (rows or columns with no valid pixel stay solvable); the result is normalised by the
# confidence smoothed with the same operator (Min et al.'s scheme for sparse data), so the
# floor pulls nothing towards zero.
DATA_WEIGHT_FLOOR = 1e-6


def _check(initial: np.ndarray, data_weight: np.ndarray, c_x: np.ndarray, c_y: np.ndarray) -> None:
    height, width = initial.shape
    if data_weight.shape != initial.shape or c_x.shape != (height, width - 1) or c_y.shape != (height - 1, width):
        raise ValueError(f'weights do not match the {height}x{width} map: data {data_weight.shape}, '
                         f'edges x {c_x.shape}, y {c_y.shape}')
    if np.any(data_weight < 0) or np.any(c_x < 0) or np.any(c_y < 0):
        raise ValueError('weights must be non-negative')


def _data_target(initial: np.ndarray, data_weight: np.ndarray) -> np.ndarray:
    """A f with 0 where a is 0 (NaN * 0 would otherwise be NaN)."""
    return np.where(data_weight > 0, data_weight * np.where(data_weight > 0, initial, 0.0), 0.0)


def laplacian(c_x: np.ndarray, c_y: np.ndarray) -> scipy.sparse.csr_matrix:
    """The (HW, HW) graph Laplacian of the edge weights, pixels in row-major order."""
    height, width = c_x.shape[0], c_y.shape[1]
    index = np.arange(height * width).reshape(height, width)
    rows = np.concatenate([index[:, :-1].ravel(), index[:-1, :].ravel()])
    cols = np.concatenate([index[:, 1:].ravel(), index[1:, :].ravel()])
    values = np.concatenate([c_x.ravel(), c_y.ravel()])
    adjacency = scipy.sparse.coo_matrix((values, (rows, cols)), shape=(height * width,) * 2)
    adjacency = (adjacency + adjacency.T).tocsr()
    return (scipy.sparse.diags(np.asarray(adjacency.sum(axis=1)).ravel()) - adjacency).tocsr()


def energy(result: np.ndarray, initial: np.ndarray, data_weight: np.ndarray,
           c_x: np.ndarray, c_y: np.ndarray) -> float:
    """E(D) of the module docstring; invalid initial values (a = 0) contribute nothing."""
    residual = np.where(data_weight > 0, result - np.where(data_weight > 0, initial, 0.0), 0.0)
    return float(np.sum(data_weight * residual ** 2) + np.sum(c_x * np.diff(result, axis=1) ** 2)
                 + np.sum(c_y * np.diff(result, axis=0) ** 2))


def solve_exact(initial: np.ndarray, data_weight: np.ndarray, c_x: np.ndarray, c_y: np.ndarray) -> np.ndarray:
    """The exact minimiser by a sparse direct solve of (A + L_c) D = A f (the reference).

    Nonsingular whenever one pixel has data and the grid is connected (weights.MIN_EDGE_WEIGHT);
    all-invalid input gives all NaN. Cost grows faster than linearly: for tests and offline use.
    """
    _check(initial, data_weight, c_x, c_y)
    if not np.any(data_weight > 0):
        return np.full(initial.shape, np.nan)
    system = (scipy.sparse.diags(data_weight.ravel()) + laplacian(c_x, c_y)).tocsc()
    solution = scipy.sparse.linalg.spsolve(system, _data_target(initial, data_weight).ravel())
    return solution.reshape(initial.shape)


def fgs_schedule(iterations: int) -> np.ndarray:
    """Share of the smoothing given to iteration t = 1..T: 3 · 4^(T-t) / (4^T - 1), summing to 1.

    Min et al.'s (2014) geometric decay (each iteration a quarter of the previous one, so later
    passes remove the first passes' streaks), scaled to sum to 1 rather than their 1/2: on the
    96x128 synthetic scene of the tests this took the median relative difference to the exact
    minimiser over the image from 0.26 % to 0.08 % (λ_bg = 20) and from 0.31 % to 0.21 % (λ_bg = 200).
    """
    if iterations < 1:
        raise ValueError(f'iterations must be >= 1, got {iterations}')
    t = np.arange(1, iterations + 1)
    return 3.0 * 4.0 ** (iterations - t) / (4.0 ** iterations - 1.0)


def solve_tridiagonal(diagonal: np.ndarray, off: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Thomas algorithm for many symmetric tridiagonal systems at once, along axis 0.

    diagonal (n, m), off (n - 1, m) the sub/super diagonal, rhs (n, m, k): m independent systems of
    size n with k right-hand sides each; rhs is overwritten with the solution, which is returned.
    Needs diagonal dominance (no pivoting). The loops run over the n positions; each step is one
    in-place vector operation over all systems.
    """
    n = diagonal.shape[0]
    # LDL^T factorisation: pivot[i] = D_ii, ratio[i] = off[i] / pivot[i] = L_(i+1),i.
    pivot = np.empty_like(diagonal)
    ratio = np.empty_like(off)
    pivot[0] = diagonal[0]
    for i in range(1, n):
        np.divide(off[i - 1], pivot[i - 1], out=ratio[i - 1])
        pivot[i] = diagonal[i] - off[i - 1] * ratio[i - 1]
    ratio_k = ratio[:, :, None]
    result = rhs
    for i in range(1, n):        # L y = rhs
        result[i] -= ratio_k[i - 1] * result[i - 1]
    result /= pivot[:, :, None]  # D z = y
    for i in range(n - 2, -1, -1):   # L^T x = z
        result[i] -= ratio_k[i] * result[i + 1]
    return result


def _smooth_lines(data_weight: np.ndarray, edges: np.ndarray, channels: np.ndarray) -> np.ndarray:
    """Solve (A + L_1D) x = A b along axis 0 for every column and channel: one 1D WLS pass."""
    diagonal = data_weight.copy()
    diagonal[:-1] += edges
    diagonal[1:] += edges
    return solve_tridiagonal(diagonal, -edges, data_weight[:, :, None] * channels)


def solve_fast(initial: np.ndarray, data_weight: np.ndarray, c_x: np.ndarray, c_y: np.ndarray, *,
               iterations: int = 3) -> np.ndarray:
    """Separable approximation in O(HW): Min et al.'s fast global smoother with varying Λ and S.

    Each iteration t solves the 1D problems of the energy along every row, then along every column,
    with the edge weights scaled by fgs_schedule(t) and the data weight a (floored at
    DATA_WEIGHT_FLOOR) in every pass. Two channels go through the same passes: f (0 where invalid)
    and the validity mask, as Min et al. do for sparse input; the result is their ratio, so holes
    are filled from valid neighbours and the floor's pull towards zero cancels out.
    """
    _check(initial, data_weight, c_x, c_y)
    weight = np.maximum(data_weight, DATA_WEIGHT_FLOOR)
    valid = data_weight > 0
    # Channel 0: f where valid, 0 elsewhere; channel 1: validity (1 everywhere stays 1: L 1 = 0).
    channels = np.stack([np.where(valid, initial, 0.0), valid.astype(np.float64)], axis=-1)
    # Rows are solved in the transposed layout so the Thomas loop walks contiguous memory.
    weight_t, c_x_t = np.ascontiguousarray(weight.T), np.ascontiguousarray(c_x.T)
    channels = np.ascontiguousarray(channels.transpose(1, 0, 2))
    for scale in fgs_schedule(iterations):
        channels = _smooth_lines(weight_t, scale * c_x_t, channels)
        channels = np.ascontiguousarray(channels.transpose(1, 0, 2))
        channels = _smooth_lines(weight, scale * c_y, channels)
        channels = np.ascontiguousarray(channels.transpose(1, 0, 2))
    numerator, confidence = channels[..., 0].T, channels[..., 1].T
    result = np.full(initial.shape, np.nan)
    np.divide(numerator, confidence, out=result, where=confidence > 0)
    return result
