"""Minimisers of E(D) = Σ_p a_p (D_p - f_p)² + Σ_{edges pq} c_pq (D_p - D_q)² on the 4-neighbour grid.

a is the data weight (S of eq. 10, 0 where the initial value is invalid), f the initial map and
c the symmetric edge weights ((Λ_p + Λ_q) w_pq, see weights.pair_weights). Setting the gradient to
zero gives the normal equations (A + L_c) D = A f, A = diag(a), L_c the weighted graph Laplacian.

Both solvers return an (H, W) float64 map that is, at every pixel, a weighted mean of the valid
initial values (the operators are non-negative and keep constants), so an invalid initial value
never leaks into the result; pixels no valid data reaches are NaN.
"""
from __future__ import annotations

import numba
import numpy as np
import scipy.sparse
import scipy.sparse.linalg

# The fast solver's data weight floor: keeps every 1D system strictly diagonally dominant
# (rows or columns with no valid pixel stay solvable); the result is normalised by the
# confidence smoothed with the same operator (Min et al.'s scheme for sparse data), so the
# floor pulls nothing towards zero.
DATA_WEIGHT_FLOOR = 1e-6
# Row/column pass pairs of the fast solver. Median relative difference from the exact minimiser
# inside the boxes, for 1 / 2 / 3 iterations: 0.080 / 0.084 / 0.086 % on the tests' synthetic
# scene (largest 0.85 / 0.59 / 0.61 %), 0.010 / 0.018 / 0.020 % on a simulated 640x400 frame;
# all far inside the 1 % asked for, and the time grows with the count: two.
DEFAULT_ITERATIONS = 2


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


@numba.njit(parallel=True, cache=True)
def smooth_columns(data_weight: np.ndarray, edges: np.ndarray, channels: np.ndarray, scale: float = 1.0) -> None:
    """One 1D WLS pass down every column: channels[k] <- (A + s L_col)^-1 A channels[k], in place.

    data_weight (H, W) > 0, edges (H - 1, W) >= 0 joining (r, c)-(r + 1, c) and scaled by s =
    `scale`, channels (K, H, W). Each column is a symmetric, diagonally dominant tridiagonal
    system, solved by the Thomas algorithm (no pivoting needed), its factorisation kept as
    multipliers and inverse pivots. The sweeps are sequential along a column, so a block of
    columns is swept together, innermost: their independent recurrences overlap in the CPU
    instead of each waiting on its own previous step (a division in the factorisation); blocks
    run in parallel.
    """
    height, width = data_weight.shape
    block = 16   # columns swept together: of 8, 16, 32 and 64, 16 was fastest at 1280x800 (rows too)
    for b in numba.prange((width + block - 1) // block):
        c0, c1 = b * block, min(width, (b + 1) * block)
        n = c1 - c0
        c = np.empty((max(height - 1, 0), n))
        for i in range(height - 1):
            for j in range(n):
                c[i, j] = scale * edges[i, c0 + j]
        ratio = np.empty((height, n))     # ratio[i] = c[i - 1] / pivot[i - 1]
        inverse = np.empty((height, n))   # 1 / pivot[i]
        for j in range(n):
            inverse[0, j] = 1.0 / (data_weight[0, c0 + j] + (c[0, j] if height > 1 else 0.0))
        for i in range(1, height):
            for j in range(n):
                below = c[i, j] if i < height - 1 else 0.0
                ratio[i, j] = c[i - 1, j] * inverse[i - 1, j]
                inverse[i, j] = 1.0 / (data_weight[i, c0 + j] + c[i - 1, j] + below - ratio[i, j] * c[i - 1, j])
        for k in range(channels.shape[0]):
            x = channels[k]
            for j in range(n):
                x[0, c0 + j] *= data_weight[0, c0 + j]
            for i in range(1, height):
                for j in range(n):
                    x[i, c0 + j] = data_weight[i, c0 + j] * x[i, c0 + j] + ratio[i, j] * x[i - 1, c0 + j]
            for j in range(n):
                x[height - 1, c0 + j] *= inverse[height - 1, j]
            for i in range(height - 2, -1, -1):
                for j in range(n):
                    x[i, c0 + j] = (x[i, c0 + j] + c[i, j] * x[i + 1, c0 + j]) * inverse[i, j]


def smooth_rows(data_weight: np.ndarray, edges: np.ndarray, channels: np.ndarray, scale: float = 1.0) -> None:
    """smooth_columns along every row (edges (H, W - 1) join (r, c)-(r, c + 1)), on transposed views.

    Measured at 1280x800, one thread: 11.7 ms a pass this way against 16.6 ms for a kernel walking
    each row on its own with contiguous reads, whose single recurrence cannot overlap.
    """
    smooth_columns(data_weight.T, edges.T, channels.transpose(0, 2, 1), scale)


def solve_fast(initial: np.ndarray, data_weight: np.ndarray, c_x: np.ndarray, c_y: np.ndarray, *,
               iterations: int = DEFAULT_ITERATIONS) -> np.ndarray:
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
    channels = np.zeros((2, *initial.shape))
    np.copyto(channels[0], initial, where=valid)
    channels[1] = valid
    for scale in fgs_schedule(iterations):
        smooth_rows(weight, c_x, channels, scale)
        smooth_columns(weight, c_y, channels, scale)
    numerator, confidence = channels
    result = np.full(initial.shape, np.nan)
    np.divide(numerator, confidence, out=result, where=confidence > 0)
    return result
