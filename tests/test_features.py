"""Sparse separable RBF features against a direct evaluation of Eq. 2.1.20 and 2.1.21, tapered and not."""

from __future__ import annotations

import numpy as np
import pytest

from segctl.rl.kernel.features import RbfGrid


def direct_features(grid: RbfGrid, x: np.ndarray) -> np.ndarray:
    """Eq. 2.1.21 then 2.1.20, literally: one Gaussian per centre, then normalise (no shortcuts)."""
    centres = np.array(np.meshgrid(*(grid.centres(d) for d in range(grid.dimensions)), indexing="ij"))
    centres = centres.reshape(grid.dimensions, -1).T
    inverse_b = np.diag(1.0 / grid.widths)
    unnormalised = np.array([np.exp(-0.5 * (x - c) @ inverse_b @ (x - c)) for c in centres])
    return unnormalised / unnormalised.sum()


THESIS_LINK = RbfGrid.build([-np.pi, -25], [np.pi, 25], [30, 30], [0.035, 2.5], [5, 5], taper=False)
TAPERED_LINK = RbfGrid.build([-np.pi, -25], [np.pi, 25], [30, 30], [0.035, 2.5], [5, 5])


@pytest.mark.parametrize("seed", range(5))
def test_sparse_features_equal_direct_evaluation(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-25, 25)])
    dense = direct_features(THESIS_LINK, x)
    indices, values = THESIS_LINK.sparse(x)
    assert len(indices) == 25 and len(set(indices)) == 25
    np.testing.assert_allclose(values, dense[indices], rtol=1e-12, atol=1e-15)
    left_out = np.delete(dense, indices)
    assert left_out.max() < 5e-3  # the sixth-nearest centre and beyond
    assert values.sum() > 0.97
    np.testing.assert_allclose(THESIS_LINK.dense(x), dense, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("x", [[-3.6, 30.0], [4.0, -40.0], [0.0, 27.0]])
def test_outside_the_grid_matches_direct_evaluation(x: list[float]) -> None:
    x_arr = np.array(x)
    dense = direct_features(THESIS_LINK, x_arr)
    indices, values = THESIS_LINK.sparse(x_arr)
    np.testing.assert_allclose(values, dense[indices], rtol=1e-10, atol=1e-15)


def test_far_outside_the_grid_stays_finite_and_normalised() -> None:
    indices, values = THESIS_LINK.sparse(np.array([50.0, -1e4]))  # every raw Gaussian underflows
    assert np.all(np.isfinite(values)) and values.sum() == pytest.approx(1.0, abs=1e-6)
    assert indices[np.argmax(values)] == 29 * 30 + 0  # the corner centre: alpha highest, alpha_dot lowest


def test_three_and_four_dimensional_grids() -> None:
    grid = RbfGrid.build([-np.pi, -25, -20, -25], [np.pi, 25, 20, 25], [6, 7, 8, 5], [0.3, 4.0, 5.0, 6.0], [3, 3, 3, 3],
                         taper=False)
    x = np.array([0.4, -3.0, 7.0, 11.0])
    dense = direct_features(grid, x)
    indices, values = grid.sparse(x)
    assert grid.size == 6 * 7 * 8 * 5 and len(indices) == 81
    np.testing.assert_allclose(values, dense[indices], rtol=1e-12, atol=1e-15)
    assert np.argmax(dense) in indices  # the window holds the largest feature


def test_full_window_is_exact_partition_of_unity() -> None:
    grid = RbfGrid.build([-1.0, -2.0], [1.0, 2.0], [5, 4], [0.1, 0.5], [5, 4], taper=False)
    x = np.array([0.3, -0.7])
    indices, values = grid.sparse(x)
    dense = direct_features(grid, x)
    np.testing.assert_allclose(np.sort(indices), np.arange(20))
    np.testing.assert_allclose(values.sum(), 1.0, rtol=1e-13)
    np.testing.assert_allclose(values, dense[indices], rtol=1e-12)


def tapered_direct(grid: RbfGrid, x: np.ndarray) -> np.ndarray:
    """The tapered features literally: per centre, prod_d max(G_d - G_d(R_d), 0) with x held in the grid, normalised."""
    centres = np.array(np.meshgrid(*(grid.centres(d) for d in range(grid.dimensions)), indexing="ij"))
    centres = centres.reshape(grid.dimensions, -1).T
    held = np.clip(x, grid.lows, grid.highs)
    radius = 0.5 * grid.active * grid.spacings
    floor = np.exp(-(radius**2) / (2 * grid.widths))
    unnormalised = np.array([np.prod(np.maximum(np.exp(-((held - c) ** 2) / (2 * grid.widths)) - floor, 0.0))
                             for c in centres])
    return unnormalised / unnormalised.sum()


def test_tapered_sparse_features_are_the_whole_tapered_vector_over_the_grid() -> None:
    """Over random states of the whole grid (and beyond it), the window holds every non-zero tapered feature."""
    rng = np.random.default_rng(11)
    for _ in range(300):
        x = rng.uniform([-1.1 * np.pi, -30], [1.1 * np.pi, 30])
        indices, values = TAPERED_LINK.sparse(x)
        dense = tapered_direct(TAPERED_LINK, x)
        np.testing.assert_allclose(values, dense[indices], rtol=1e-12, atol=1e-15)
        assert np.delete(dense, indices).max() == 0.0
        np.testing.assert_allclose(TAPERED_LINK.dense(x), dense, rtol=1e-12, atol=1e-15)


def test_tapered_features_stay_close_to_eq_2_1_20_over_the_whole_grid() -> None:
    """max |phi_taper - phi_Eq.2.1.20| over 20,000 random states: 0.0133 measured, bounded here by 0.02."""
    rng = np.random.default_rng(12)
    worst = 0.0
    for x in rng.uniform([-np.pi, -25], [np.pi, 25], size=(20_000, 2)):
        indices, values = TAPERED_LINK.sparse(x)
        full = np.zeros(TAPERED_LINK.size)
        full[indices] = values
        worst = max(worst, float(np.abs(full - TAPERED_LINK.dense_gaussian(x)).max()))
    assert 0.005 < worst < 0.02


def _jump(grid: RbfGrid, weights: np.ndarray, x: np.ndarray, h: float = 1e-9) -> float:
    below, above = x.copy(), x.copy()
    below[0] -= h
    above[0] += h
    return abs(grid.values_sparse(weights, above) - grid.values_sparse(weights, below))


def test_tapered_policy_is_continuous_at_the_upright_where_the_nearest_window_jumps() -> None:
    """alpha = 0 lies midway between two of the 30 centres: the hard window switches there, the taper does not."""
    rng = np.random.default_rng(13)
    weights = rng.normal(0.0, 1.0, TAPERED_LINK.size)
    midpoints = [np.array([0.0, v]) for v in rng.uniform(-20, 20, 20)]
    assert max(_jump(THESIS_LINK, weights, x) for x in midpoints) > 1e-3
    assert max(_jump(TAPERED_LINK, weights, x) for x in midpoints) < 1e-6
    # and everywhere else: between any two nearby states the value moves by at most a Lipschitz step
    for x in rng.uniform([-np.pi, -25], [np.pi, 25], size=(2000, 2)):
        assert _jump(TAPERED_LINK, weights, x) < 1e-6


@pytest.mark.parametrize("taper", [True, False])
def test_value_gradient_matches_finite_differences(taper: bool) -> None:
    from segctl.rl.kernel.features import value_gradient

    grid = RbfGrid.build([-np.pi, -25, -25], [np.pi, 25, 25], [9, 8, 7], [0.3, 30.0, 40.0], [5, 5, 5], taper=taper)
    rng = np.random.default_rng(14)
    weights = rng.normal(0.0, 1.0, grid.size)
    scratch = np.empty((6, 5))
    for x in rng.uniform([-3.0, -24, -24], [3.0, 24, 24], size=(50, 3)):
        gradient = np.empty(3)
        value = value_gradient(weights, x, grid.record(), gradient, scratch, np.empty(3, dtype=np.int64))
        assert value == pytest.approx(grid.values_sparse(weights, x), abs=1e-12)
        for d in range(3):
            h = 1e-6 * grid.spacings[d]
            up, down = x.copy(), x.copy()
            up[d] += h
            down[d] -= h
            numeric = (grid.values_sparse(weights, up) - grid.values_sparse(weights, down)) / (2 * h)
            assert gradient[d] == pytest.approx(numeric, rel=1e-5, abs=1e-7)
