"""The simulator against the numbers of segway-model.md."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from segctl.segway.control import linearise
from segctl.segway.dynamics import (
    DEFAULT_MAX_SUBSTEP,
    INTEGRATORS,
    dop853_step,
    integrate,
    integrate_batch,
    integrator_steps,
    mechanical_energy,
    rk4_step,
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


def required_range_cases(count: int = 300, seed: int = 42) -> list[tuple[np.ndarray, float]]:
    """Random states of the required range (|alpha_dot| <= 8, |beta_dot| <= 20, any input), and its corners."""
    rng = np.random.default_rng(seed)
    cases = [(np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-10, 10), rng.uniform(-8, 8), rng.uniform(-20, 20)]),
              rng.uniform(-7, 7))  # beyond +-5 too: the input saturates
             for _ in range(count)]
    for alpha in (-np.pi, -np.pi / 2, 0.0, np.pi / 2):
        for alpha_dot in (-8.0, 8.0):
            for beta_dot in (-20.0, 20.0):
                for u in (-5.0, 5.0):
                    cases.append((np.array([alpha, 0.0, alpha_dot, beta_dot]), u))
    return cases


def worst_error(step_function) -> float:
    p = SegwayParameters().as_array()
    worst = 0.0
    for x, u in required_range_cases():
        reference = solve_ivp(
            lambda t, y: state_derivative(y, u, p), (0, 0.02), x, method="DOP853", rtol=1e-11, atol=1e-12
        ).y[:, -1]
        worst = max(worst, float(np.max(np.abs(step_function(x, u, p) - reference))))
    return worst


def test_rk4_step_within_1e4_of_tight_reference() -> None:
    substeps = substeps_for(0.02, DEFAULT_MAX_SUBSTEP)
    assert substeps == 18
    assert worst_error(lambda x, u, p: rk4_step(x, u, 0.02, substeps, p)) < 1e-4


def test_dop853_step_within_1e4_of_tight_reference_with_a_third_of_the_evaluations() -> None:
    """Two fixed 8th-order steps (2 x 12 derivative evaluations) against RK4's 18 x 4 = 72."""
    steps = integrator_steps(0.02, "dop853")
    assert steps == 2 and 12 * steps <= 72 / 2
    worst = worst_error(lambda x, u, p: dop853_step(x, u, 0.02, steps, p))
    assert 1e-7 < worst < 1e-4  # measured 2.8e-5; one step alone is 0.11 off at the corners
    assert worst_error(lambda x, u, p: dop853_step(x, u, 0.02, 1, p)) > 1e-2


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


@pytest.mark.parametrize("integrator", ["rk4", "dop853"])
def test_batch_matches_single_steps(integrator: str) -> None:
    p = SegwayParameters().as_array()
    rng = np.random.default_rng(0)
    states = rng.normal(size=(16, 4))
    inputs = rng.uniform(-5, 5, 16)
    code = INTEGRATORS.index(integrator)
    n = integrator_steps(0.02, integrator)
    batch = integrate_batch(states, inputs, 0.02, n, code, p)
    single = np.array([integrate(s, u, 0.02, n, code, p) for s, u in zip(states, inputs)])
    np.testing.assert_array_equal(batch, single)
    np.testing.assert_array_equal(step(states, 1.5, 0.02, SegwayParameters(), integrator=integrator)[3],
                                  integrate(states[3], 1.5, 0.02, n, code, p))


def test_input_saturates_at_u_max() -> None:
    p = SegwayParameters().as_array()
    x = np.array([0.1, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(rk4_step(x, 5.0, 0.02, 16, p), rk4_step(x, 50.0, 0.02, 16, p))
    assert not np.array_equal(rk4_step(x, 4.0, 0.02, 16, p), rk4_step(x, 5.0, 0.02, 16, p))


def test_parameters_reject_non_positive_mass() -> None:
    with pytest.raises(ValueError, match="link_mass"):
        SegwayParameters(link_mass=0.0)


def test_the_dop853_tableau_is_scipys() -> None:
    """segctl holds Dormand and Prince's constants itself; they are the ones scipy's DOP853 uses."""
    from scipy.integrate._ivp import (
        dop853_coefficients,  # the test may read scipy's private table
    )

    from segctl.segway import dop853_tableau

    np.testing.assert_array_equal(dop853_tableau.A, dop853_coefficients.A[:12, :12])
    np.testing.assert_array_equal(dop853_tableau.B, dop853_coefficients.B)
    np.testing.assert_allclose(dop853_tableau.A.sum(axis=1), dop853_coefficients.C[:12], rtol=1e-14, atol=1e-15)
    assert dop853_tableau.B.sum() == pytest.approx(1.0, abs=1e-14)
