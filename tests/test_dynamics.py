"""The simulator against the numbers of segway-model.md."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from segctl.segway.control import linearise
from segctl.segway.dynamics import (
    DEFAULT_MAX_SUBSTEP,
    mechanical_energy,
    rk4_step,
    rk4_step_batch,
    state_derivative,
    step,
    substeps_for,
)
from segctl.segway.parameters import SegwayParameters

EXPECTED_A = np.array(
    [
        [0, 0, 1, 0],
        [0, 0, 0, 1],
        [103.7131, 0, -43.93346, 44.76639],
        [-221.1857, 0, 145.13266, -148.34150],
    ]
)
EXPECTED_B = np.array([0, 0, -199.1593, 657.9160])


def significant_digits_match(actual: np.ndarray, expected: np.ndarray, digits: int = 4) -> bool:
    scale = np.where(expected == 0, 1.0, np.abs(expected))
    return bool(np.all(np.abs(actual - expected) <= 0.5 * 10 ** (1 - digits) * scale + 1e-9))


def test_linearisation_matches_segway_model() -> None:
    a_matrix, b_vector = linearise(SegwayParameters())
    assert significant_digits_match(a_matrix, EXPECTED_A)
    assert significant_digits_match(b_vector, EXPECTED_B)


def test_eigenvalues_match_segway_model() -> None:
    a_matrix, _ = linearise(SegwayParameters())
    eigenvalues = np.sort(np.linalg.eigvals(a_matrix).real)
    assert significant_digits_match(eigenvalues, np.array([-192.56, -5.195, 0.0, 5.481]), digits=4)


def test_rk4_step_within_1e4_of_tight_reference() -> None:
    p = SegwayParameters().as_array()
    rng = np.random.default_rng(42)
    substeps = substeps_for(0.02, DEFAULT_MAX_SUBSTEP)
    worst = 0.0
    for _ in range(300):
        x = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-10, 10), rng.uniform(-8, 8), rng.uniform(-20, 20)])
        u = rng.uniform(-7, 7)  # beyond +-5 too: the input saturates
        reference = solve_ivp(
            lambda t, y: state_derivative(y, u, p), (0, 0.02), x, method="DOP853", rtol=1e-11, atol=1e-12
        ).y[:, -1]
        worst = max(worst, float(np.max(np.abs(rk4_step(x, u, 0.02, substeps, p) - reference))))
    assert worst < 1e-4


def test_energy_is_conserved_without_losses_and_input() -> None:
    params = SegwayParameters().without_losses()
    x = np.array([0.3, 0.0, 1.0, -2.0])
    start = mechanical_energy(x, params)
    energies = []
    for _ in range(250):  # 5 s, through large swings
        x = step(x, 0.0, 0.02, params)
        energies.append(mechanical_energy(x, params))
    assert np.max(np.abs(np.array(energies) - start)) < 1e-6 * abs(start) + 1e-8
    assert np.ptp([mechanical_energy(np.array([a, 0, 0, 0]), params) for a in (0, 1)]) > 0.1  # not trivially constant


def test_losses_dissipate_energy() -> None:
    params = SegwayParameters()
    x = np.array([0.3, 0.0, 1.0, -2.0])
    start = mechanical_energy(x, params)
    for _ in range(250):
        x = step(x, 0.0, 0.02, params)
    assert mechanical_energy(x, params) < start - 1e-3


def test_batch_matches_single_steps() -> None:
    p = SegwayParameters().as_array()
    rng = np.random.default_rng(0)
    states = rng.normal(size=(16, 4))
    inputs = rng.uniform(-5, 5, 16)
    batch = rk4_step_batch(states, inputs, 0.02, 16, p)
    single = np.array([rk4_step(s, u, 0.02, 16, p) for s, u in zip(states, inputs)])
    np.testing.assert_array_equal(batch, single)
    n = substeps_for(0.02)
    np.testing.assert_array_equal(step(states, 1.5, 0.02, SegwayParameters())[3], rk4_step(states[3], 1.5, 0.02, n, p))


def test_input_saturates_at_u_max() -> None:
    p = SegwayParameters().as_array()
    x = np.array([0.1, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(rk4_step(x, 5.0, 0.02, 16, p), rk4_step(x, 50.0, 0.02, 16, p))
    assert not np.array_equal(rk4_step(x, 4.0, 0.02, 16, p), rk4_step(x, 5.0, 0.02, 16, p))


def test_parameters_reject_non_positive_mass() -> None:
    with pytest.raises(ValueError, match="link_mass"):
        SegwayParameters(link_mass=0.0)
