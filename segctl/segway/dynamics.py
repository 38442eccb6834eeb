"""Equations of motion of the link + wheel segway and two fixed-step integrators.

State x = [alpha, beta, alpha_dot, beta_dot] (thesis Eq. 3.1.5); input u is clipped to
[-u_max, u_max] and scaled to the motor voltage V = N_s / u_max * u (segway-model.md).
All kernels are numba-compiled and read the parameters as the flat array of
`SegwayParameters.as_array()`, so the learner's inner loop can call them directly.
"""

from __future__ import annotations

import math

import numpy as np

from segctl.compiled import inlined_kernel, kernel
from segctl.segway import dop853_tableau
from segctl.segway.parameters import (
    DEFAULT_INTEGRATOR,
    DEFAULT_MAX_SUBSTEP,
    SegwayParameters,
)

INTEGRATORS = ("dop853", "rk4")
RK4 = INTEGRATORS.index("rk4")
"""The integrator code of RK4 (the compiled kernels take an integrator's index in INTEGRATORS)."""
DOP853_MAX_STEP = 0.01
"""Two 8th-order steps per 0.02 s keep one sample within 3e-5 of a tight DOP853 reference over the
required range (|alpha_dot| <= 8, |beta_dot| <= 20, any input): 24 derivative evaluations where RK4
needs 18 sub-steps, 72 evaluations, for 6.6e-5."""

# Dormand and Prince's 8th-order tableau (its 12 stages; segway/dop853_tableau.py cites the source)
_DOP_A = np.ascontiguousarray(dop853_tableau.A)
_DOP_B = np.ascontiguousarray(dop853_tableau.B)

# Indices into the parameter array (see PARAMETER_ORDER).
_IB, _MB, _IW, _MW, _G, _L, _R, _BG, _BJ, _KT, _KE, _RM, _NG, _NS, _UMAX = range(15)
U_MAX_INDEX = _UMAX
"""Where the parameter array holds u_max (for compiled code that is given only that array)."""


@kernel
def motor_voltage(u: float, p: np.ndarray) -> float:
    """V = (N_s / u_max) * clip(u, -u_max, u_max): the input scaling of segway-model.md."""
    u_max = p[_UMAX]
    return p[_NS] / u_max * min(max(u, -u_max), u_max)


@kernel
def accelerations(
    alpha: float, alpha_dot: float, beta_dot: float, u: float, p: np.ndarray
) -> tuple[float, float]:
    """Solve Eq. 3.1.4, M(q) q_dd + C(q, q_d) q_d + G(q) = B tau + F_ext, for q_dd.

    With c = 0 (thesis Eq. 3.1.1 to 3.1.4) and the two typos of the thesis's F_ext
    corrected as in segway-model.md. Returns (alpha_dd, beta_dd).
    """
    return held_accelerations(alpha, alpha_dot, beta_dot, held_terms(u, p))


@kernel
def held_terms(u: float, p: np.ndarray) -> tuple[float, float, float, float, float, float, float, float, float]:
    """The parts of Eq. 3.1.4 that stay fixed while the input is held over a sample, computed once:
    (V, M_11, m_b r l, M_22, N_g K_t / R_m, N_g k_e, 2 b_j, m_b g l, 2 b_g). Each is the very
    product the equation forms, in its order, so `held_accelerations` gives the same bits."""
    m_b, l, r = p[_MB], p[_L], p[_R]
    return (motor_voltage(u, p), m_b * l * l + p[_IB], m_b * r * l, (p[_MW] + m_b) * r * r + p[_IW],
            p[_NG] * p[_KT] / p[_RM], p[_NG] * p[_KE], 2.0 * p[_BJ], m_b * p[_G] * l, 2.0 * p[_BG])


@kernel
def held_accelerations(
    alpha: float, alpha_dot: float, beta_dot: float,
    terms: tuple[float, float, float, float, float, float, float, float, float],
) -> tuple[float, float]:
    """Eq. 3.1.4 solved for (alpha_dd, beta_dd) from `held_terms`: the integrators' form (an RK4
    sample evaluates it 72 times with the same input)."""
    voltage, m11, m_b_r_l, m22, torque_gain, back_emf, joint_friction, gravity, ground_friction = terms
    relative_velocity = beta_dot - alpha_dot
    # geared DC motor: tau = N_g K_t / R_m * (V - N_g k_e (beta_dot - alpha_dot))
    tau = torque_gain * (voltage - back_emf * relative_velocity)
    cos_a = math.cos(alpha)
    sin_a = math.sin(alpha)
    m12 = m_b_r_l * cos_a
    joint = joint_friction * relative_velocity
    # right-hand side B tau + F_ext - C q_d - G
    rhs1 = -2.0 * tau + joint + gravity * sin_a
    rhs2 = 2.0 * tau - ground_friction * beta_dot - joint + m_b_r_l * alpha_dot * alpha_dot * sin_a
    det = m11 * m22 - m12 * m12
    return (m22 * rhs1 - m12 * rhs2) / det, (m11 * rhs2 - m12 * rhs1) / det


@kernel
def state_derivative(state: np.ndarray, u: float, p: np.ndarray) -> np.ndarray:
    """x_dot = f(x, u) for x = [alpha, beta, alpha_dot, beta_dot] (Eq. 3.1.4 as a first-order system).
    For linearisation and tests; the integrators call `accelerations` and allocate nothing per stage."""
    alpha_dd, beta_dd = accelerations(state[0], state[2], state[3], u, p)
    return np.array([state[2], state[3], alpha_dd, beta_dd])


@inlined_kernel
def rk4_step_into(state: np.ndarray, u: float, dt: float, substeps: int, p: np.ndarray, out: np.ndarray) -> None:
    """Advance one sample time dt with `substeps` classic RK4 steps, input held (zero-order hold), into `out`."""
    h = dt / substeps
    terms = held_terms(u, p)
    a, b, ad, bd = state[0], state[1], state[2], state[3]
    for _ in range(substeps):
        k1a, k1b = held_accelerations(a, ad, bd, terms)
        k2a, k2b = held_accelerations(a + 0.5 * h * ad, ad + 0.5 * h * k1a, bd + 0.5 * h * k1b, terms)
        ad2, bd2 = ad + 0.5 * h * k1a, bd + 0.5 * h * k1b
        k3a, k3b = held_accelerations(a + 0.5 * h * ad2, ad + 0.5 * h * k2a, bd + 0.5 * h * k2b, terms)
        ad3, bd3 = ad + 0.5 * h * k2a, bd + 0.5 * h * k2b
        k4a, k4b = held_accelerations(a + h * ad3, ad + h * k3a, bd + h * k3b, terms)
        ad4, bd4 = ad + h * k3a, bd + h * k3b
        a += h / 6.0 * (ad + 2.0 * ad2 + 2.0 * ad3 + ad4)
        b += h / 6.0 * (bd + 2.0 * bd2 + 2.0 * bd3 + bd4)
        ad += h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
        bd += h / 6.0 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b)
    out[0], out[1], out[2], out[3] = a, b, ad, bd


@kernel
def rk4_step(state: np.ndarray, u: float, dt: float, substeps: int, p: np.ndarray) -> np.ndarray:
    """`rk4_step_into` returning a new state."""
    out = np.empty(4)
    rk4_step_into(state, u, dt, substeps, p, out)
    return out


@inlined_kernel
def dop853_step_into(
    state: np.ndarray, u: float, dt: float, steps: int, p: np.ndarray, stages: np.ndarray, out: np.ndarray
) -> None:
    """Advance one sample time dt with `steps` fixed 8th-order Dormand-Prince steps (12 stages each), input
    held, into `out` (not `state`'s memory); `stages` is (13, 4) scratch: the stages and the stage state."""
    h = dt / steps
    terms = held_terms(u, p)
    for j in range(4):
        out[j] = state[j]
    x = out
    for _ in range(steps):
        for i in range(12):
            for j in range(4):
                total = x[j]
                for k in range(i):
                    total += h * _DOP_A[i, k] * stages[k, j]
                stages[12, j] = total
            alpha_dd, beta_dd = held_accelerations(stages[12, 0], stages[12, 2], stages[12, 3], terms)
            stages[i, 0] = stages[12, 2]
            stages[i, 1] = stages[12, 3]
            stages[i, 2] = alpha_dd
            stages[i, 3] = beta_dd
        for j in range(4):
            total = 0.0
            for i in range(12):
                total += _DOP_B[i] * stages[i, j]
            x[j] += h * total


@kernel
def dop853_step(state: np.ndarray, u: float, dt: float, steps: int, p: np.ndarray) -> np.ndarray:
    """`dop853_step_into` returning a new state."""
    out = np.empty(4)
    dop853_step_into(state, u, dt, steps, p, np.empty((13, 4)), out)
    return out


@kernel
def integrate_into(
    state: np.ndarray, u: float, dt: float, steps: int, integrator: int, p: np.ndarray, stages: np.ndarray,
    out: np.ndarray,
) -> None:
    """x_{k+1} = F(x_k, u_k) into `out`, allocating nothing: `stages` is DOP853's (13, 4) scratch."""
    if integrator == RK4:
        rk4_step_into(state, u, dt, steps, p, out)
    else:
        dop853_step_into(state, u, dt, steps, p, stages, out)


@kernel
def integrate(state: np.ndarray, u: float, dt: float, steps: int, integrator: int, p: np.ndarray) -> np.ndarray:
    """x_{k+1} = F(x_k, u_k): one sample with the integrator INTEGRATORS[integrator] and its step count."""
    out = np.empty(4)
    integrate_into(state, u, dt, steps, integrator, p, np.empty((13, 4)), out)
    return out


def integrator_steps(dt: float, integrator: str, max_substep: float = DEFAULT_MAX_SUBSTEP) -> int:
    """Steps per sample: RK4's sub-steps of at most `max_substep`, or DOP853's of at most DOP853_MAX_STEP."""
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator {integrator!r} is not one of {INTEGRATORS}")
    return substeps_for(dt, max_substep) if integrator == "rk4" else max(1, math.ceil(dt / DOP853_MAX_STEP - 1e-9))


@kernel
def integrate_batch(
    states: np.ndarray, inputs: np.ndarray, dt: float, steps: int, integrator: int, p: np.ndarray
) -> np.ndarray:
    """`integrate` for a batch: states (N, 4), inputs (N,) -> next states (N, 4)."""
    out = np.empty_like(states)
    for i in range(states.shape[0]):
        out[i] = integrate(states[i], inputs[i], dt, steps, integrator, p)
    return out


def substeps_for(dt: float, max_substep: float = DEFAULT_MAX_SUBSTEP) -> int:
    """The fewest RK4 sub-steps that keep each sub-step at or below `max_substep`."""
    return max(1, math.ceil(dt / max_substep - 1e-9))


def step(
    state: np.ndarray,
    u: float,
    dt: float,
    params: SegwayParameters,
    max_substep: float = DEFAULT_MAX_SUBSTEP,
    integrator: str = DEFAULT_INTEGRATOR,
) -> np.ndarray:
    """One sample of the segway, from plain Python: x_{k+1} = F(x_k, u_k)."""
    x = np.asarray(state, dtype=np.float64)
    p = params.as_array()
    n = integrator_steps(dt, integrator, max_substep)
    code = INTEGRATORS.index(integrator)
    if x.ndim == 2:
        u_arr = np.broadcast_to(np.asarray(u, dtype=np.float64), (x.shape[0],)).copy()
        return integrate_batch(x, u_arr, dt, n, code, p)
    return integrate(x, float(u), dt, n, code, p)


def mechanical_energy(state: np.ndarray, params: SegwayParameters) -> np.ndarray:
    """Kinetic plus potential energy, 1/2 q_d' M(q) q_d + m_b g l cos(alpha) (J).

    Conserved when friction, back EMF and input are off; used to test the equations.
    """
    x = np.atleast_2d(np.asarray(state, dtype=np.float64))
    alpha, alpha_dot, beta_dot = x[:, 0], x[:, 2], x[:, 3]
    m_b, l, r = params.link_mass, params.link_half_length, params.wheel_radius
    m11 = m_b * l * l + params.link_inertia
    m12 = m_b * r * l * np.cos(alpha)
    m22 = (params.wheel_mass + m_b) * r * r + params.wheel_inertia
    kinetic = 0.5 * (m11 * alpha_dot**2 + 2.0 * m12 * alpha_dot * beta_dot + m22 * beta_dot**2)
    potential = m_b * params.gravity * l * np.cos(alpha)
    energy = kinetic + potential
    return energy if np.ndim(state) == 2 else energy[0]
