"""Sparse separable RBF features against a direct evaluation of Eq. 2.1.20 and 2.1.21."""

from __future__ import annotations

import numpy as np
import pytest

from segctl.rl.features import RbfGrid


def direct_features(grid: RbfGrid, x: np.ndarray) -> np.ndarray:
    """Eq. 2.1.21 then 2.1.20, literally: one Gaussian per centre, then normalise (no shortcuts)."""
    centres = np.array(np.meshgrid(*(grid.centres(d) for d in range(grid.dimensions)), indexing="ij"))
    centres = centres.reshape(grid.dimensions, -1).T
    inverse_b = np.diag(1.0 / grid.widths)
    unnormalised = np.array([np.exp(-0.5 * (x - c) @ inverse_b @ (x - c)) for c in centres])
    return unnormalised / unnormalised.sum()


THESIS_LINK = RbfGrid.build([-np.pi, -25], [np.pi, 25], [30, 30], [0.035, 2.5], [5, 5])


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
    grid = RbfGrid.build([-np.pi, -25, -20, -25], [np.pi, 25, 20, 25], [6, 7, 8, 5], [0.3, 4.0, 5.0, 6.0], [3, 3, 3, 3])
    x = np.array([0.4, -3.0, 7.0, 11.0])
    dense = direct_features(grid, x)
    indices, values = grid.sparse(x)
    assert grid.size == 6 * 7 * 8 * 5 and len(indices) == 81
    np.testing.assert_allclose(values, dense[indices], rtol=1e-12, atol=1e-15)
    assert np.argmax(dense) in indices  # the window holds the largest feature


def test_full_window_is_exact_partition_of_unity() -> None:
    grid = RbfGrid.build([-1.0, -2.0], [1.0, 2.0], [5, 4], [0.1, 0.5], [5, 4])
    x = np.array([0.3, -0.7])
    indices, values = grid.sparse(x)
    dense = direct_features(grid, x)
    np.testing.assert_allclose(np.sort(indices), np.arange(20))
    np.testing.assert_allclose(values.sum(), 1.0, rtol=1e-13)
    np.testing.assert_allclose(values, dense[indices], rtol=1e-12)
