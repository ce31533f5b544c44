"""Minimisers of E(D) = Σ_p a_p (D_p - f_p)² + Σ_{edges pq} c_pq (D_p - D_q)² on the 4-neighbour grid.

a is the data weight (S of eq. 10, 0 where the initial value is invalid), f the initial map and
c the symmetric edge weights ((Λ_p + Λ_q) w_pq, see weights.pair_weights). Setting the gradient to
zero gives the normal equations (A + L_c) D = A f, A = diag(a), L_c the weighted graph Laplacian.

Both solvers return an (H, W) map (the exact one in float64, the fast one in its weights'
precision) that is, at every pixel, a weighted mean of the valid initial values (the operators are
non-negative and keep constants), so an invalid initial value never leaks into the result; pixels
no valid data reaches are NaN.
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
    if any(np.min(array, initial=0.0) < 0 for array in (data_weight, c_x, c_y)):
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
    """The exact minimiser by a sparse direct solve of (A + L_c) D = A f (the reference), in float64.

    Nonsingular whenever one pixel has data and the grid is connected (weights.MIN_EDGE_WEIGHT);
    all-invalid input gives all NaN. Cost grows faster than linearly: for tests and offline use.
    """
    _check(initial, data_weight, c_x, c_y)
    initial, data_weight, c_x, c_y = (np.asarray(array, np.float64) for array in (initial, data_weight, c_x, c_y))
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


# Columns swept side by side in one parallel task of the column pass, and rows in one task of the
# row pass. A column pass walks down whole row segments, so its inner loop runs along contiguous
# memory and vectorises; a row pass first copies its block of rows into a column-major buffer, for
# the same inner loop (16 float32 rows: one AVX-512 vector per step).
COLUMN_CHUNK = 128
ROW_BLOCK = 16


@numba.njit(parallel=True, cache=True)
def _sweep_columns(weight, edges, numerator, confidence, scale, one):
    height, width = weight.shape
    for chunk in numba.prange((width + COLUMN_CHUNK - 1) // COLUMN_CHUNK):
        c0 = chunk * COLUMN_CHUNK
        c1 = min(width, c0 + COLUMN_CHUNK)
        inverse = np.empty((height - 1, c1 - c0), weight.dtype)   # 1 / pivot of each row but the last
        for j in range(c0, c1):
            a = weight[0, j]
            inverse[0, j - c0] = one / (a + scale * edges[0, j])
            numerator[0, j] *= a
            confidence[0, j] *= a
        for i in range(1, height - 1):
            for j in range(c0, c1):
                above = scale * edges[i - 1, j]
                ratio = above * inverse[i - 1, j - c0]
                a = weight[i, j]
                inverse[i, j - c0] = one / (a + above + scale * edges[i, j] - ratio * above)
                numerator[i, j] = a * numerator[i, j] + ratio * numerator[i - 1, j]
                confidence[i, j] = a * confidence[i, j] + ratio * confidence[i - 1, j]
        last = height - 1
        for j in range(c0, c1):
            above = scale * edges[last - 1, j]
            ratio = above * inverse[last - 1, j - c0]
            a = weight[last, j]
            pivot = a + above - ratio * above
            numerator[last, j] = (a * numerator[last, j] + ratio * numerator[last - 1, j]) * (one / pivot)
            confidence[last, j] = (a * confidence[last, j] + ratio * confidence[last - 1, j]) * (one / pivot)
        for i in range(height - 2, -1, -1):
            for j in range(c0, c1):
                below = scale * edges[i, j]
                numerator[i, j] = (numerator[i, j] + below * numerator[i + 1, j]) * inverse[i, j - c0]
                confidence[i, j] = (confidence[i, j] + below * confidence[i + 1, j]) * inverse[i, j - c0]


@numba.njit(parallel=True, cache=True)
def _sweep_rows(weight, edges, numerator, confidence, scale, one):
    height, width = weight.shape
    for block in numba.prange((height + ROW_BLOCK - 1) // ROW_BLOCK):
        r0 = block * ROW_BLOCK
        n = min(height, r0 + ROW_BLOCK) - r0
        # The block's rows as columns: a[i, j] is row r0 + j at column i.
        a = np.empty((width, n), weight.dtype)
        e = np.zeros((width, n), weight.dtype)   # e[width - 1] = 0: no edge after the last column
        x = np.empty((width, n), weight.dtype)
        y = np.empty((width, n), weight.dtype)
        for j in range(n):
            for i in range(width):
                a[i, j] = weight[r0 + j, i]
                x[i, j] = numerator[r0 + j, i]
                y[i, j] = confidence[r0 + j, i]
            for i in range(width - 1):
                e[i, j] = scale * edges[r0 + j, i]
        inverse = np.empty((width, n), weight.dtype)
        for j in range(n):
            inverse[0, j] = one / (a[0, j] + e[0, j])
            x[0, j] *= a[0, j]
            y[0, j] *= a[0, j]
        for i in range(1, width):
            for j in range(n):
                ratio = e[i - 1, j] * inverse[i - 1, j]
                inverse[i, j] = one / (a[i, j] + e[i - 1, j] + e[i, j] - ratio * e[i - 1, j])
                x[i, j] = a[i, j] * x[i, j] + ratio * x[i - 1, j]
                y[i, j] = a[i, j] * y[i, j] + ratio * y[i - 1, j]
        for j in range(n):
            x[width - 1, j] *= inverse[width - 1, j]
            y[width - 1, j] *= inverse[width - 1, j]
        for i in range(width - 2, -1, -1):
            for j in range(n):
                x[i, j] = (x[i, j] + e[i, j] * x[i + 1, j]) * inverse[i, j]
                y[i, j] = (y[i, j] + e[i, j] * y[i + 1, j]) * inverse[i, j]
        for j in range(n):
            for i in range(width):
                numerator[r0 + j, i] = x[i, j]
                confidence[r0 + j, i] = y[i, j]


def _pass_arguments(weight: np.ndarray, edges: np.ndarray, numerator: np.ndarray, confidence: np.ndarray,
                    scale: float) -> tuple:
    dtype = weight.dtype
    for name, array in (('edges', edges), ('numerator', numerator), ('confidence', confidence)):
        if array.dtype != dtype:
            raise ValueError(f'{name} is {array.dtype}, the data weight {dtype}: one precision for a pass')
    if numerator.shape != weight.shape or confidence.shape != weight.shape:
        raise ValueError(f'channels {numerator.shape}, {confidence.shape} do not match the data weight {weight.shape}')
    return weight, edges, numerator, confidence, dtype.type(scale), dtype.type(1.0)


def smooth_columns(weight: np.ndarray, edges: np.ndarray, numerator: np.ndarray, confidence: np.ndarray,
                   scale: float = 1.0) -> None:
    """One 1D WLS pass down every column: x <- (A + s L_col)^-1 A x for both channels, in place.

    weight (H, W) > 0 (the diagonal A), edges (H - 1, W) >= 0 joining (r, c)-(r + 1, c) and scaled by
    s = `scale`, numerator and confidence (H, W) the two channels; one float dtype for all, H >= 2.
    Each column is a symmetric, diagonally dominant tridiagonal system, solved by the Thomas
    algorithm (no pivoting needed); its factorisation is computed once for both channels.
    """
    if weight.shape[0] < 2 or edges.shape != (weight.shape[0] - 1, weight.shape[1]):
        raise ValueError(f'column edges {edges.shape} do not fit a {weight.shape} map of at least 2 rows')
    _sweep_columns(*_pass_arguments(weight, edges, numerator, confidence, scale))


def smooth_rows(weight: np.ndarray, edges: np.ndarray, numerator: np.ndarray, confidence: np.ndarray,
                scale: float = 1.0) -> None:
    """smooth_columns along every row: edges (H, W - 1) join (r, c)-(r, c + 1), W >= 2."""
    if weight.shape[1] < 2 or edges.shape != (weight.shape[0], weight.shape[1] - 1):
        raise ValueError(f'row edges {edges.shape} do not fit a {weight.shape} map of at least 2 columns')
    _sweep_rows(*_pass_arguments(weight, edges, numerator, confidence, scale))


@numba.njit(parallel=True, cache=True)
def _start_channels(initial, data_weight, weight, numerator, confidence, floor):
    height, width = data_weight.shape
    for r in numba.prange(height):
        for c in range(width):
            a = data_weight[r, c]
            valid = a > 0
            weight[r, c] = max(a, floor)
            numerator[r, c] = initial[r, c] if valid else 0
            confidence[r, c] = 1 if valid else 0


@numba.njit(parallel=True, cache=True)
def _ratio(numerator, confidence, result):
    height, width = numerator.shape
    for r in numba.prange(height):
        for c in range(width):
            result[r, c] = numerator[r, c] / confidence[r, c] if confidence[r, c] > 0 else np.nan


def solve_fast(initial: np.ndarray, data_weight: np.ndarray, c_x: np.ndarray, c_y: np.ndarray, *,
               iterations: int = DEFAULT_ITERATIONS) -> np.ndarray:
    """Separable approximation in O(HW): Min et al.'s fast global smoother with varying Λ and S.

    Each iteration t solves the 1D problems of the energy along every row, then along every column,
    with the edge weights scaled by fgs_schedule(t) and the data weight a (floored at
    DATA_WEIGHT_FLOOR) in every pass. Two channels go through the same passes: f (0 where invalid)
    and the validity mask, as Min et al. do for sparse input; the result is their ratio, so holes
    are filled from valid neighbours and the floor's pull towards zero cancels out.

    Computes in the data weight's precision (float32, the refiner's, or float64), and returns it.
    """
    _check(initial, data_weight, c_x, c_y)
    dtype = data_weight.dtype if data_weight.dtype in (np.float32, np.float64) else np.dtype(np.float64)
    data_weight = np.asarray(data_weight, dtype)
    c_x, c_y = (np.ascontiguousarray(edges, dtype) for edges in (c_x, c_y))
    weight, numerator, confidence = (np.empty(initial.shape, dtype) for _ in range(3))
    _start_channels(initial, data_weight, weight, numerator, confidence, dtype.type(DATA_WEIGHT_FLOOR))
    for scale in fgs_schedule(iterations):
        smooth_rows(weight, c_x, numerator, confidence, scale)
        smooth_columns(weight, c_y, numerator, confidence, scale)
    result = np.empty(initial.shape, dtype)
    _ratio(numerator, confidence, result)
    return result
