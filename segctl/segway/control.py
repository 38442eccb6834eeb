"""Linearisation, discrete LQR and steady-state Kalman observer (thesis Section 4.1.2).

The feedback controller that collects the auto-encoder's training data: an observer
estimates the full state from the measured link and wheel angles, and a discrete LQR
designed at the controller's sampling time tracks a wheel-angle reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from segctl.compiled import kernel
from segctl.segway.dynamics import U_MAX_INDEX, integrate, state_derivative
from segctl.segway.parameters import SegwayParameters
from segctl.segway.plant import applied_input, quantised

MEASURED_STATES = (0, 1)
"""The observer measures the link angle alpha and the wheel angle beta."""


def linearise(params: SegwayParameters, epsilon: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """A, b of x_dot = A x + b u about the upright rest state (segway-model.md).

    Central differences of Eq. 3.1.4; the input is u, so the N_s / u_max scaling is inside b.
    """
    p = params.as_array()
    rest = np.zeros(4)
    a_matrix = np.empty((4, 4))
    for j in range(4):
        dx = np.zeros(4)
        dx[j] = epsilon
        a_matrix[:, j] = (state_derivative(rest + dx, 0.0, p) - state_derivative(rest - dx, 0.0, p)) / (2 * epsilon)
    b_vector = (state_derivative(rest, epsilon, p) - state_derivative(rest, -epsilon, p)) / (2 * epsilon)
    return a_matrix, b_vector


def discretise(a_matrix: np.ndarray, b_vector: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation: Ad = exp(A dt), bd = int_0^dt exp(A s) ds b."""
    n = a_matrix.shape[0]
    augmented = np.zeros((n + 1, n + 1))
    augmented[:n, :n] = a_matrix
    augmented[:n, n] = b_vector
    exponential = scipy.linalg.expm(augmented * dt)
    return np.ascontiguousarray(exponential[:n, :n]), np.ascontiguousarray(exponential[:n, n])


def discrete_lqr(ad: np.ndarray, bd: np.ndarray, q: np.ndarray, r: float) -> np.ndarray:
    """Gain K of u = -K x minimising sum x' Q x + r u^2 for x+ = Ad x + bd u (discrete Riccati)."""
    b = bd.reshape(-1, 1)
    riccati = scipy.linalg.solve_discrete_are(ad, b, q, np.array([[r]]))
    gain = np.linalg.solve(np.array([[r]]) + b.T @ riccati @ b, b.T @ riccati @ ad)
    return gain.ravel()


def delayed_lqr(ad: np.ndarray, bd: np.ndarray, q: np.ndarray, r: float, delay: int) -> np.ndarray:
    """`discrete_lqr` of x+ = Ad x + bd u_{k-delay}: the design's state z = [x, u_{k-1} .. u_{k-delay}] carries
    the inputs still on their way, so the gain (on z; its first len(x) entries on x) acts on them too.
    A tiny weight on every state of z keeps the Riccati equation well posed where Q leaves some unweighted."""
    n = ad.shape[0]
    a_aug = np.zeros((n + delay, n + delay))
    a_aug[:n, :n] = ad
    b_aug = np.zeros(n + delay)
    if delay:
        a_aug[:n, n + delay - 1] = bd
        a_aug[n + 1:, n:n + delay - 1] = np.eye(delay - 1)
        b_aug[n] = 1.0
    else:
        b_aug[:n] = bd
    q_aug = np.zeros((n + delay, n + delay))
    q_aug[:n, :n] = q
    return discrete_lqr(a_aug, b_aug, q_aug + 1e-9 * np.eye(n + delay), max(r, 1e-8))


def kalman_gain(
    ad: np.ndarray, c: np.ndarray, process_covariance: np.ndarray, measurement_covariance: np.ndarray
) -> np.ndarray:
    """Steady-state Kalman gain L of the current-estimate form x = x- + L (y - C x-)."""
    prior = scipy.linalg.solve_discrete_are(ad.T, c.T, process_covariance, measurement_covariance)
    return prior @ c.T @ np.linalg.inv(c @ prior @ c.T + measurement_covariance)


def measurement_matrix() -> np.ndarray:
    """C of y = C x: the link angle and the wheel angle."""
    c = np.zeros((len(MEASURED_STATES), 4))
    for row, column in enumerate(MEASURED_STATES):
        c[row, column] = 1.0
    return c


@dataclass(frozen=True)
class FeedbackController:
    """A designed observer-based LQR: everything the closed loop needs, as arrays."""

    sample_time: float
    ad: np.ndarray
    bd: np.ndarray
    lqr_gain: np.ndarray
    observer_gain: np.ndarray


def design_controller(
    params: SegwayParameters,
    sample_time: float,
    state_weights: np.ndarray,
    input_weight: float,
    process_noise: np.ndarray,
    measurement_noise: np.ndarray,
) -> FeedbackController:
    """Design the discrete LQR and the observer at the controller's sampling time."""
    a_matrix, b_vector = linearise(params)
    ad, bd = discretise(a_matrix, b_vector, sample_time)
    gain = discrete_lqr(ad, bd, np.diag(state_weights), input_weight)
    c = measurement_matrix()
    observer = kalman_gain(ad, c, np.diag(process_noise), np.diag(measurement_noise))
    return FeedbackController(sample_time, ad, bd, gain, observer)


@kernel
def simulate_closed_loop(
    initial_state: np.ndarray,
    initial_estimate: np.ndarray,
    reference: np.ndarray,
    reference_rate: np.ndarray,
    measurement_noise: np.ndarray,
    input_excitation: np.ndarray,
    controller_on: np.ndarray,
    ad: np.ndarray,
    bd: np.ndarray,
    lqr_gain: np.ndarray,
    observer_gain: np.ndarray,
    dt: float,
    substeps: int,
    p: np.ndarray,
    integrator: int,
    quantum: np.ndarray,
    delay_line: np.ndarray,
    dead_band: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run the observer-based tracking LQR on the nonlinear segway for len(reference) samples.

    At sample k: measure y = [alpha, beta] + noise (each angle through its encoder's `quantum`,
    segway/plant.py), correct the estimate, apply u = clip(-K (x_hat - x_ref) + excitation) (zero
    when the controller is off, leaving only the excitation), step the plant (the motor getting u
    through the plant's delay line and dead zone), and predict the estimate with the linear model.
    x_ref = [0, reference, 0, reference_rate]. Returns states, estimates and inputs (as commanded) at each k.
    """
    n = reference.shape[0]
    u_max = p[U_MAX_INDEX]
    states = np.empty((n, 4))
    estimates = np.empty((n, 4))
    inputs = np.empty(n)
    x = initial_state.copy()
    prior = initial_estimate.copy()
    shapes_input = delay_line.shape[0] > 0 or dead_band > 0.0
    for k in range(n):
        innovation_alpha = quantised(x[0], quantum[0]) + measurement_noise[k, 0] - prior[0]
        innovation_beta = quantised(x[1], quantum[1]) + measurement_noise[k, 1] - prior[1]
        estimate = prior.copy()
        for i in range(4):
            estimate[i] += observer_gain[i, 0] * innovation_alpha + observer_gain[i, 1] * innovation_beta
        u = input_excitation[k]
        if controller_on[k]:
            u -= (
                lqr_gain[0] * estimate[0]
                + lqr_gain[1] * (estimate[1] - reference[k])
                + lqr_gain[2] * estimate[2]
                + lqr_gain[3] * (estimate[3] - reference_rate[k])
            )
        u = min(max(u, -u_max), u_max)
        states[k] = x
        estimates[k] = estimate
        inputs[k] = u
        x = integrate(x, applied_input(u, k, delay_line, dead_band, u_max) if shapes_input else u, dt, substeps,
                      integrator, p)
        prior = ad @ estimate + bd * u
    return states, estimates, inputs
