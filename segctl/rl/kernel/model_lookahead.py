"""MLAC's lookahead actor (Grondman et al. 2012) through mbac's least-squares model, in imagined trials.

With `learner.imagined_actor = "lookahead"`, an imagined step updates the actor along the
gradient of the one-step lookahead at the policy's own input rather than along the exploration
that happened to be applied (Eq. 2.1.16):

    u* = sat(pi(x)),  y' = y + W_0' psi(x, h) + u* W_1' psi(x, h)   (alpha wrapped),
    h'_i = rho_i h_i + (1 - rho_i) u*                                 (the learner's input memory),
    dQ/du = dr/du + gamma dV/dx'(y', h') dx'/du,
    dr/du = -y'' (Q + Q') dy'/du - 2 P u*,    dy'/du = W_1' psi(x, h),  dh'_i/du = 1 - rho_i,
    vartheta <- vartheta + alpha_a dQ/du phi(x),   0 where the saturated policy cannot follow it.

Unlike MLAC's own process model (rl/kernel/process_model.py, learned by LMS on the critic's grid), the
model here is the one the imagined trial steps in, and the reward is the task's known function,
so no reward model is learned. Why: the exploration gradient's noise is what keeps the
link-only policy's return moving from one real trial to the next; the lookahead gradient is a
deterministic direction wherever the model is right. Only for the observed variables (no encoder):
on a code dx'/du would need the encoder's Jacobian.
"""

from __future__ import annotations

import numpy as np

from segctl.compiled import kernel
from segctl.rl.kernel.features import GridRecord, linear_value
from segctl.rl.kernel.learned_model import ModelStepWork
from segctl.rl.kernel.process_model import ModelWork, add_critic_lookahead, followable
from segctl.rl.kernel.records import LearnerRecord, PlantRecord, SparseFeatures, Transition, Weights
from segctl.rl.kernel.updates import Trace, add_features, saturate
from segctl.segway.reward import wrapped


@kernel
def model_input_response(model_weights: np.ndarray, step_work: ModelStepWork, drift: np.ndarray,
                         slope: np.ndarray) -> None:
    """drift_o = sum_j psi_j W_0[j, o] and slope_o = sum_j psi_j W_1[j, o] at the psi the model's last step
    was taken from (left in `step_work` by `model_step`; on the observed variables every psi entry is in use)."""
    for o in range(model_weights.shape[1]):
        moved = 0.0
        driven = 0.0
        for j in range(step_work.indices.shape[0]):
            row = step_work.indices[j]
            moved += step_work.values[j] * model_weights[row, o, 0]
            driven += step_work.values[j] * model_weights[row, o, 1]
        drift[o] = moved
        slope[o] = driven


@kernel
def reward_input_gradient(following: np.ndarray, slope: np.ndarray, u: float, plant: PlantRecord) -> float:
    """dr/du of r = -y' Q y - P u^2 at y = `following`'s observed entries: -y' (Q + Q') dy/du - 2 P u."""
    gradient = -2.0 * plant.input_weight * u
    q = plant.state_weights
    for i in range(q.shape[0]):
        for j in range(q.shape[0]):
            gradient -= q[i, j] * (slope[i] * following[j] + following[i] * slope[j])
    return gradient


@kernel
def lookahead_gradient_through_model(
    weights: Weights, grid: GridRecord, phi: SparseFeatures, step: Transition, plant: PlantRecord,
    rates: LearnerRecord, work: ModelWork, trace: Trace,
) -> float:
    """dQ/du at u* = sat(pi(x)), x = step.observation, phi = phi(x); `work.prediction` and `work.slope` hold
    the model's drift and input slope at x (`model_input_response`). 0 where the saturated policy cannot
    follow it. With pending trace updates, dV/dx' includes the trace's pending part of theta."""
    raw = linear_value(weights.actor, phi.indices, phi.values, phi.size)
    u = saturate(raw, plant.u_max)
    observed = plant.observed.shape[0]
    dims = step.observation.shape[0]
    following = work.next_observation
    for j in range(observed):
        value = step.observation[j] + work.prediction[j] + u * work.slope[j]
        following[j] = wrapped(value) if plant.periodic[j] else value
    for i in range(dims - observed):  # the learner's memory of its input, which it computes itself
        rho = plant.memory_poles[i]
        following[observed + i] = rho * step.observation[observed + i] + (1.0 - rho) * u
        work.slope[observed + i] = 1.0 - rho
    gradient = reward_input_gradient(following, work.slope, u, plant)
    gradient = add_critic_lookahead(gradient, weights.critic, following, grid, rates, work, trace)
    return followable(gradient, raw, plant.u_max)


@kernel
def lookahead_actor_update(
    weights: Weights, grid: GridRecord, phi: SparseFeatures, step: Transition, plant: PlantRecord,
    rates: LearnerRecord, work: ModelWork, trace: Trace,
) -> None:
    """vartheta <- vartheta + alpha_a dQ/du phi(x) (`lookahead_gradient_through_model`)."""
    gradient = lookahead_gradient_through_model(weights, grid, phi, step, plant, rates, work, trace)
    add_features(weights.actor, phi.indices, phi.values, phi.size, rates.actor_rate * gradient)
