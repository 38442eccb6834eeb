"""Model-learning actor-critic (MLAC, Grondman et al., IEEE Trans. SMC-B 42(3), 2012): the process model.

The model is learned online from the observed transitions and never calls the simulator.
It is affine in the input and linear in the critic's RBF features of the observation,

    f^(x, u) = x + sum_i phi_i(x) (a_i + b_i u),       r^_x(x, u) = sum_i phi_i(x) (c_i + d_i u),

predicting the next observation and the state part of the reward, r + P u^2 (the reward is
computed on the true state, so with an encoder the model learns it in the code's space).
It is fitted by normalised least mean squares. The actor then follows the gradient of the
one-step lookahead instead of waiting for lucky exploration:

    dQ/du = dr^/du + gamma dV/dx'(f^(x, u)) df^/du,  dr^/du = sum_i phi_i d_i - 2 P u,
    vartheta <- vartheta + alpha_a dQ/du phi(x)       at u = pi(x),

masked where the policy is saturated and the gradient pushes it further out.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from segctl.compiled import kernel
from segctl.rl.kernel.features import GridRecord, linear_value, value_gradient
from segctl.rl.kernel.records import LearnerRecord, PlantRecord, SparseFeatures, Weights
from segctl.rl.kernel.updates import Trace, add_features, pending_gradient, saturate
from segctl.segway.reward import wrapped


class ModelWork(NamedTuple):
    """Scratch space for the model's steps, allocated once per trial."""

    prediction: np.ndarray  # (outputs,)
    slope: np.ndarray  # (outputs,)
    target: np.ndarray  # (outputs,)
    next_observation: np.ndarray  # (dims,)
    gradient: np.ndarray  # (dims,)
    scratch: np.ndarray  # (2 * dims, widest)
    starts: np.ndarray  # (dims,) int64
    dots: np.ndarray  # (2, dims): the pending gradient's per-dimension dot products


@kernel
def model_work(dims: int, widest: int) -> ModelWork:
    return ModelWork(np.empty(dims + 1), np.empty(dims + 1), np.empty(dims + 1), np.empty(dims), np.empty(dims),
                     np.empty((2 * dims, widest)), np.empty(dims, dtype=np.int64), np.empty((2, dims)))


@kernel
def model_prediction(model: np.ndarray, indices: np.ndarray, values: np.ndarray, n: int, u: float, out: np.ndarray) -> None:
    """out_o = sum_i phi_i(x) (a_io + b_io u): the predicted change of each observation and r^_x."""
    for o in range(out.shape[0]):
        total = 0.0
        for j in range(n):
            total += values[j] * (model[indices[j], o, 0] + model[indices[j], o, 1] * u)
        out[o] = total


@kernel
def model_input_slope(model: np.ndarray, indices: np.ndarray, values: np.ndarray, n: int, out: np.ndarray) -> None:
    """out_o = d/du of the prediction: sum_i phi_i(x) b_io."""
    for o in range(out.shape[0]):
        total = 0.0
        for j in range(n):
            total += values[j] * model[indices[j], o, 1]
        out[o] = total


@kernel
def model_targets(
    observation: np.ndarray, next_observation: np.ndarray, reward: float, u: float, input_weight: float,
    periodic: np.ndarray, out: np.ndarray,
) -> None:
    """What the model learns from one transition: x' - x (angles wrapped) and r + P u^2."""
    dims = observation.shape[0]
    for d in range(dims):
        change = next_observation[d] - observation[d]
        out[d] = wrapped(change) if periodic[d] else change
    out[dims] = reward + input_weight * u * u


@kernel
def model_update(
    model: np.ndarray, indices: np.ndarray, values: np.ndarray, n: int, u: float, rate: float, work: ModelWork
) -> None:
    """One normalised LMS step towards `work.target`: each output's error spread over phi(x) (1, u)."""
    model_prediction(model, indices, values, n, u, work.prediction)
    norm = 0.0
    for j in range(n):
        norm += values[j] * values[j]
    norm *= 1.0 + u * u
    if norm <= 0.0:
        return
    for o in range(work.target.shape[0]):
        step = rate * (work.target[o] - work.prediction[o]) / norm
        for j in range(n):
            model[indices[j], o, 0] += step * values[j]
            model[indices[j], o, 1] += step * values[j] * u


@kernel
def predict_next(
    model: np.ndarray, indices: np.ndarray, values: np.ndarray, n: int, u: float, observation: np.ndarray,
    periodic: np.ndarray, work: ModelWork,
) -> None:
    """work.next_observation = f^(x, u) (angles wrapped); work.prediction[-1] = r^_x(x, u)."""
    model_prediction(model, indices, values, n, u, work.prediction)
    for d in range(observation.shape[0]):
        following = observation[d] + work.prediction[d]
        work.next_observation[d] = wrapped(following) if periodic[d] else following


@kernel
def add_critic_lookahead(
    gradient: float, critic: np.ndarray, following: np.ndarray, grid: GridRecord, rates: LearnerRecord,
    work: ModelWork, trace: Trace,
) -> float:
    """gradient + gamma dV/dx'(x') dx'/du, with dx'/du in `work.slope`: the critic's part of dQ/du (Eq. 2.1.16).

    With pending trace updates, dV/dx' includes the trace's pending part of theta."""
    dims = following.shape[0]
    value_gradient(critic, following, grid, work.gradient, work.scratch, work.starts)
    if rates.pending_trace:
        pending_gradient(trace, work.starts, work.scratch[:dims], work.scratch[dims:], grid.active, work.gradient,
                         work.dots)
    for d in range(dims):
        gradient += rates.discount * work.gradient[d] * work.slope[d]
    return gradient


@kernel
def followable(gradient: float, raw: float, u_max: float) -> float:
    """The actor's gradient, or 0 where the saturated policy sat(raw) cannot follow it (pushing past u_max)."""
    if (raw >= u_max and gradient > 0.0) or (raw <= -u_max and gradient < 0.0):
        return 0.0
    return gradient


@kernel
def lookahead_gradient(
    weights: Weights, grid: GridRecord, phi: SparseFeatures, observation: np.ndarray, plant: PlantRecord,
    rates: LearnerRecord, work: ModelWork, trace: Trace,
) -> float:
    """dQ/du at u = pi(x) through the learned model; 0 where the saturated policy cannot follow it."""
    raw = linear_value(weights.actor, phi.indices, phi.values, phi.size)
    u = saturate(raw, plant.u_max)
    dims = observation.shape[0]
    predict_next(weights.model, phi.indices, phi.values, phi.size, u, observation, plant.periodic, work)
    model_input_slope(weights.model, phi.indices, phi.values, phi.size, work.slope)
    gradient = work.slope[dims] - 2.0 * plant.input_weight * u
    gradient = add_critic_lookahead(gradient, weights.critic, work.next_observation, grid, rates, work, trace)
    return followable(gradient, raw, plant.u_max)


@kernel
def critic_model_update(
    weights: Weights, grid: GridRecord, phi: SparseFeatures, observation: np.ndarray, plant: PlantRecord,
    rates: LearnerRecord, work: ModelWork,
) -> None:
    """A TD(0) update of the critic on the model's transition under the current policy (Dyna-style):

    u = sat(pi(x)), x' = f^(x, u), r = r^_x(x, u) - P u^2, delta = r + gamma V(x') - V(x),
    theta <- theta + alpha delta phi(x), alpha = rates.model_critic_rate. The critic then learns
    the value of the policy itself, not of the exploring behaviour, at no cost in trials.
    """
    u = saturate(linear_value(weights.actor, phi.indices, phi.values, phi.size), plant.u_max)
    dims = observation.shape[0]
    predict_next(weights.model, phi.indices, phi.values, phi.size, u, observation, plant.periodic, work)
    following_value = value_gradient(weights.critic, work.next_observation, grid, work.gradient, work.scratch,
                                     work.starts)
    reward = work.prediction[dims] - plant.input_weight * u * u
    delta = reward + rates.discount * following_value - linear_value(weights.critic, phi.indices, phi.values, phi.size)
    add_features(weights.critic, phi.indices, phi.values, phi.size, rates.model_critic_rate * delta)


@kernel
def actor_model_update(
    weights: Weights, grid: GridRecord, phi: SparseFeatures, observation: np.ndarray, plant: PlantRecord,
    rates: LearnerRecord, work: ModelWork, trace: Trace,
) -> None:
    """vartheta <- vartheta + alpha_a dQ/du phi(x): MLAC's actor step."""
    gradient = lookahead_gradient(weights, grid, phi, observation, plant, rates, work, trace)
    add_features(weights.actor, phi.indices, phi.values, phi.size, rates.actor_rate * gradient)
