"""The exact and fast minimisers of E(D) = Σ a (D - f)² + Σ_edges c (D_p - D_q)²."""
import numpy as np
import pytest

from wls_refiner import solvers

NEIGHBOURS = ((0, 1), (0, -1), (1, 0), (-1, 0))


def random_problem(seed=0, shape=(12, 15), hole_fraction=0.2):
    rng = np.random.default_rng(seed)
    initial = rng.uniform(20.0, 60.0, shape)
    data_weight = rng.uniform(0.1, 1.0, shape)
    data_weight[rng.random(shape) < hole_fraction] = 0.0
    initial[data_weight == 0] = np.nan   # must never reach the result
    smoothing = rng.uniform(0.5, 20.0, shape)
    w_x, w_y = rng.uniform(0.01, 1.0, (shape[0], shape[1] - 1)), rng.uniform(0.01, 1.0, (shape[0] - 1, shape[1]))
    c_x = (smoothing[:, :-1] + smoothing[:, 1:]) * w_x
    c_y = (smoothing[:-1, :] + smoothing[1:, :]) * w_y
    return initial, data_weight, smoothing, (w_x, w_y), (c_x, c_y)


def literal_energy(result, initial, data_weight, smoothing, w_x, w_y):
    """Eq. 8 summed as written: over every pixel p and each of its 4 neighbours q, with Λ(p)."""
    height, width = result.shape
    total = 0.0
    for r in range(height):
        for c in range(width):
            if data_weight[r, c] > 0:
                total += data_weight[r, c] * (result[r, c] - initial[r, c]) ** 2
            for dr, dc in NEIGHBOURS:
                q = (r + dr, c + dc)
                if 0 <= q[0] < height and 0 <= q[1] < width:
                    w = w_x[r, min(c, q[1])] if dr == 0 else w_y[min(r, q[0]), c]
                    total += smoothing[r, c] * w * (result[r, c] - result[q]) ** 2
    return total


def test_energy_equals_equation_8_summed_over_ordered_pairs():
    initial, data_weight, smoothing, (w_x, w_y), (c_x, c_y) = random_problem(shape=(5, 6))
    candidate = np.random.default_rng(1).uniform(20.0, 60.0, initial.shape)
    assert solvers.energy(candidate, initial, data_weight, c_x, c_y) == pytest.approx(
        literal_energy(candidate, initial, data_weight, smoothing, w_x, w_y), rel=1e-12)


def test_laplacian_is_symmetric_with_zero_row_sums():
    *_, (c_x, c_y) = random_problem()
    lap = solvers.laplacian(c_x, c_y)
    assert abs(lap - lap.T).max() == 0.0
    np.testing.assert_allclose(np.asarray(lap.sum(axis=1)).ravel(), 0.0, atol=1e-12)
    assert lap[0, 1] == -c_x[0, 0] and lap[0, 15] == -c_y[0, 0]


def test_exact_solution_satisfies_the_normal_equations_and_lowers_the_energy():
    initial, data_weight, _, _, (c_x, c_y) = random_problem()
    result = solvers.solve_exact(initial, data_weight, c_x, c_y)
    assert np.all(np.isfinite(result))
    system = solvers.laplacian(c_x, c_y) + np.diag(data_weight.ravel())
    target = np.where(data_weight > 0, data_weight * np.nan_to_num(initial), 0.0).ravel()
    residual = np.linalg.norm(system @ result.ravel() - target) / np.linalg.norm(target)
    assert residual < 1e-10   # measured 1.1e-14
    energy = solvers.energy(result, initial, data_weight, c_x, c_y)
    start = np.where(data_weight > 0, initial, np.nanmedian(initial))
    assert energy < 0.5 * solvers.energy(start, initial, data_weight, c_x, c_y)   # measured ratio 0.014
    nudged = result + 1e-3 * np.random.default_rng(2).standard_normal(result.shape)
    assert energy < solvers.energy(nudged, initial, data_weight, c_x, c_y)


def test_results_are_weighted_means_of_valid_values_only():
    initial, data_weight, *_, (c_x, c_y) = random_problem(hole_fraction=0.5)
    low, high = np.nanmin(initial[data_weight > 0]), np.nanmax(initial[data_weight > 0])
    for solve in (solvers.solve_exact, solvers.solve_fast):
        result = solve(initial, data_weight, c_x, c_y)
        assert np.all(np.isfinite(result))
        assert low - 1e-9 <= result.min() and result.max() <= high + 1e-9


def test_a_constant_map_stays_constant():
    _, data_weight, *_, (c_x, c_y) = random_problem()
    constant = np.full(data_weight.shape, 42.0)
    for solve in (solvers.solve_exact, solvers.solve_fast):
        np.testing.assert_allclose(solve(constant, data_weight, c_x, c_y), 42.0, rtol=1e-12)


def test_all_invalid_gives_nan():
    initial, data_weight, *_, (c_x, c_y) = random_problem()
    for solve in (solvers.solve_exact, solvers.solve_fast):
        assert np.all(np.isnan(solve(initial, np.zeros_like(data_weight), c_x, c_y)))


def test_weights_of_the_wrong_shape_are_refused():
    initial, data_weight, *_, (c_x, c_y) = random_problem()
    with pytest.raises(ValueError, match='do not match'):
        solvers.solve_fast(initial, data_weight, c_y, c_y)


def dense_line_solve(data_weight: np.ndarray, edges: np.ndarray, values: np.ndarray) -> np.ndarray:
    """(A + L) x = A b for one line, by a dense solve."""
    system = np.diag(data_weight) + np.diag(-edges, 1) + np.diag(-edges, -1)
    system += np.diag(np.concatenate([edges, [0.0]]) + np.concatenate([[0.0], edges]))
    return np.linalg.solve(system, data_weight * values)


@pytest.mark.parametrize('dtype, rtol', [(np.float64, 1e-10), (np.float32, 1e-4)])
def test_row_and_column_passes_match_dense_solves(dtype, rtol):
    rng = np.random.default_rng(3)
    # More rows than one parallel block of the row pass, more columns than one chunk of the column pass.
    height, width = solvers.ROW_BLOCK + 3, solvers.COLUMN_CHUNK + 2
    data_weight = rng.uniform(0.01, 1.0, (height, width))
    channels = rng.standard_normal((2, height, width))
    c_x, c_y = rng.uniform(0.0, 5.0, (height, width - 1)), rng.uniform(0.0, 5.0, (height - 1, width))
    rows, columns = channels.astype(dtype), channels.astype(dtype)
    solvers.smooth_rows(data_weight.astype(dtype), c_x.astype(dtype), *rows)
    solvers.smooth_columns(data_weight.astype(dtype), c_y.astype(dtype), *columns)
    for k in range(2):
        for r in range(height):
            np.testing.assert_allclose(rows[k, r], dense_line_solve(data_weight[r], c_x[r], channels[k, r]),
                                       rtol=rtol, atol=rtol)
        for c in range(width):
            np.testing.assert_allclose(columns[k, :, c],
                                       dense_line_solve(data_weight[:, c], c_y[:, c], channels[k, :, c]),
                                       rtol=rtol, atol=rtol)


def test_a_pass_refuses_mixed_precision():
    weight = np.ones((3, 4), np.float32)
    with pytest.raises(ValueError, match='one precision'):
        solvers.smooth_rows(weight, np.ones((3, 3)), np.ones((3, 4), np.float32), np.ones((3, 4), np.float32))


def test_schedule_decays_by_four_and_sums_to_one():
    schedule = solvers.fgs_schedule(3)
    np.testing.assert_allclose(schedule, np.array([16.0, 4.0, 1.0]) / 21.0)
    with pytest.raises(ValueError, match='iterations'):
        solvers.fgs_schedule(0)
