"""The standard actor-critic of thesis Algorithm 1 (and Algorithm 3 with an encoder).

One trial runs in one compiled call (`run_trial`), over sparse RBF features:

    delta_k  = r_k + gamma V(x_k) - V(x_{k-1})                        (Eq. 2.1.10)
    e_k      = lambda gamma e_{k-1} + phi(x_{k-1})                     (Eq. 2.1.12, accumulating)
    theta_k  = theta_{k-1} + alpha_c delta_k e_k                       (Eq. 2.1.13)
    u_k      = sat(pi(x_k) + Delta u_k)                                 (Eq. 2.1.15)
    vartheta_k = vartheta_{k-1} + alpha_a delta_k Delta u_{k-1} phi(x_{k-1})   (Eq. 2.1.16)

The trace is truncated: it keeps the last `trace_window` feature vectors, the ones whose
weight (lambda gamma)^age is at least `trace_tolerance` (a config value); older entries
would add less than that fraction. Delta u_k is the exploration actually applied,
sat(pi + Delta u) - sat(pi), so a saturated input teaches the actor nothing it cannot do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from segctl.rl.encoder_kernel import EncoderArrays, encode_state
from segctl.rl.features import RbfGrid, active_features, linear_value
from segctl.segway.angles import wrap_angle
from segctl.segway.dynamics import rk4_step
from segctl.segway.reward import observe, quadratic_reward, wrapped


def trace_window(trace_decay: float, discount: float, tolerance: float) -> int:
    """Steps kept in the truncated trace: the ages j with (lambda gamma)^j >= tolerance."""
    decay = trace_decay * discount
    if decay <= 0.0:
        return 1
    return max(1, int(math.floor(math.log(tolerance) / math.log(decay))) + 1)


@dataclass(frozen=True)
class LearnerSettings:
    """Everything fixed during learning, in the form the compiled trial takes."""

    grid: RbfGrid
    observed_indices: np.ndarray
    state_weights: np.ndarray
    input_weight: float
    discount: float
    trace_decay: float
    critic_rate: float
    actor_rate: float
    trace_window: int
    sample_time: float
    substeps: int
    steps: int
    segway: np.ndarray
    encoder: EncoderArrays


@dataclass
class TrialResult:
    states: np.ndarray  # (steps + 1, 4), x_0 .. x_N
    inputs: np.ndarray  # (steps,), u_0 .. u_{N-1}
    rewards: np.ndarray  # (steps,), r_1 .. r_N
    td_errors: np.ndarray  # (steps,), delta_1 .. delta_N
    failed_step: int  # 0, or the first step whose values became non-finite

    @property
    def total_reward(self) -> float:
        return float(np.sum(self.rewards))


@njit(cache=True)
def learner_observation(
    state: np.ndarray, observed: np.ndarray, enc_w: np.ndarray, enc_b: np.ndarray, enc_shapes: np.ndarray,
    enc_act: int, enc_mean: np.ndarray, enc_scale: np.ndarray, out: np.ndarray,
) -> None:
    """What the learner sees: the observed variables (alpha wrapped), or the code of the full state."""
    if enc_shapes.shape[0] > 0:
        full = state.copy()
        full[0] = wrapped(full[0])
        encode_state(full, enc_w, enc_b, enc_shapes, enc_act, enc_mean, enc_scale, out)
    else:
        observe(state, observed, out)


@njit(cache=True)
def run_trial(
    x0: np.ndarray, first_input: float, exploration: np.ndarray, learn: bool, random_first: bool,
    critic: np.ndarray, actor: np.ndarray,
    lows: np.ndarray, spacings: np.ndarray, counts: np.ndarray, variances: np.ndarray,
    active: np.ndarray, strides: np.ndarray,
    observed: np.ndarray, q: np.ndarray, input_weight: float,
    enc_w: np.ndarray, enc_b: np.ndarray, enc_shapes: np.ndarray, enc_act: int,
    enc_mean: np.ndarray, enc_scale: np.ndarray,
    discount: float, trace_decay: float, critic_rate: float, actor_rate: float, window: int,
    dt: float, substeps: int, p: np.ndarray, steps: int,
    states: np.ndarray, inputs: np.ndarray, rewards: np.ndarray, td_errors: np.ndarray,
) -> int:
    """One trial of Algorithm 1 (Algorithm 3 when an encoder is given); updates weights in place if `learn`.

    Returns 0, or the 1-based step at which the TD error or the policy became non-finite
    (the trial stops there; the caller keeps its last good checkpoint).
    """
    u_max = p[14]
    dims = lows.shape[0]
    max_active = 1
    for d in range(dims):
        max_active *= active[d]
    widest = 0
    for d in range(dims):
        widest = max(widest, active[d])
    scratch = np.empty((dims, widest))
    observation = np.empty(dims)
    # ring buffer of the last `window` feature vectors: the truncated eligibility trace
    trace_indices = np.empty((window, max_active), dtype=np.int64)
    trace_values = np.empty((window, max_active))
    trace_sizes = np.zeros(window, dtype=np.int64)
    head = 0
    filled = 0
    decay = trace_decay * discount

    x = x0.copy()
    states[0] = x
    learner_observation(x, observed, enc_w, enc_b, enc_shapes, enc_act, enc_mean, enc_scale, observation)
    prev_indices = np.empty(max_active, dtype=np.int64)
    prev_values = np.empty(max_active)
    indices = np.empty(max_active, dtype=np.int64)
    values = np.empty(max_active)
    n_prev = active_features(observation, lows, spacings, counts, variances, active, strides, prev_indices, prev_values, scratch)
    policy = min(max(linear_value(actor, prev_indices, prev_values, n_prev), -u_max), u_max)
    u = min(max(first_input, -u_max), u_max) if random_first else policy
    applied_exploration = u - policy  # Delta u_0: the random first input is exploration too

    for k in range(1, steps + 1):
        inputs[k - 1] = u
        x = rk4_step(x, u, dt, substeps, p)
        states[k] = x
        reward = quadratic_reward(x, u, observed, q, input_weight)
        rewards[k - 1] = reward
        learner_observation(x, observed, enc_w, enc_b, enc_shapes, enc_act, enc_mean, enc_scale, observation)
        n = active_features(observation, lows, spacings, counts, variances, active, strides, indices, values, scratch)
        value = linear_value(critic, indices, values, n)
        prev_value = linear_value(critic, prev_indices, prev_values, n_prev)
        raw_policy = linear_value(actor, indices, values, n)  # pi(x_k, vartheta_{k-1}), before the update
        delta = reward + discount * value - prev_value
        td_errors[k - 1] = delta
        if not (math.isfinite(delta) and math.isfinite(raw_policy)):
            return k
        if learn:
            # e_k = lambda gamma e_{k-1} + phi(x_{k-1}), kept as the last `window` feature vectors
            head = (head + 1) % window
            trace_sizes[head] = n_prev
            for j in range(n_prev):
                trace_indices[head, j] = prev_indices[j]
                trace_values[head, j] = prev_values[j]
            filled = min(filled + 1, window)
            weight = critic_rate * delta
            for age in range(filled):
                slot = (head - age) % window
                for j in range(trace_sizes[slot]):
                    critic[trace_indices[slot, j]] += weight * trace_values[slot, j]
                weight *= decay
            step_size = actor_rate * delta * applied_exploration
            if step_size != 0.0:
                for j in range(n_prev):
                    actor[prev_indices[j]] += step_size * prev_values[j]
        policy = min(max(raw_policy, -u_max), u_max)
        u = min(max(policy + exploration[k], -u_max), u_max)
        applied_exploration = u - policy
        for j in range(n):
            prev_indices[j] = indices[j]
            prev_values[j] = values[j]
        n_prev = n
    return 0


class ActorCritic:
    """Critic and actor weights on one RBF grid, and the trials that change them."""

    def __init__(self, settings: LearnerSettings, critic: np.ndarray | None = None, actor: np.ndarray | None = None):
        self.settings = settings
        size = settings.grid.size
        self.critic = np.zeros(size) if critic is None else np.ascontiguousarray(critic, dtype=np.float64)
        self.actor = np.zeros(size) if actor is None else np.ascontiguousarray(actor, dtype=np.float64)
        if self.critic.shape != (size,) or self.actor.shape != (size,):
            raise ValueError(f"weights must have {size} entries, one per feature")

    def trial(
        self,
        start_state: np.ndarray,
        exploration: np.ndarray,
        first_input: float | None,
        learn: bool,
    ) -> TrialResult:
        """Run one trial; `first_input=None` starts with the policy's own input (greedy)."""
        s = self.settings
        states = np.empty((s.steps + 1, 4))
        inputs = np.empty(s.steps)
        rewards = np.zeros(s.steps)
        td_errors = np.zeros(s.steps)
        if exploration.shape != (s.steps + 1,):
            raise ValueError(f"exploration must have {s.steps + 1} entries")
        failed = run_trial(
            np.asarray(start_state, dtype=np.float64), 0.0 if first_input is None else float(first_input),
            exploration, learn, first_input is not None,
            self.critic, self.actor,
            *s.grid.kernel_arrays(),
            s.observed_indices, s.state_weights, s.input_weight,
            *s.encoder.kernel_arrays(),
            s.discount, s.trace_decay, s.critic_rate, s.actor_rate, s.trace_window,
            s.sample_time, s.substeps, s.segway, s.steps,
            states, inputs, rewards, td_errors,
        )
        return TrialResult(states, inputs, rewards, td_errors, failed)

    def greedy_trial(self, start_state: np.ndarray) -> TrialResult:
        """No exploration, no learning: the policy as it stands."""
        return self.trial(start_state, np.zeros(self.settings.steps + 1), None, learn=False)


def first_balanced_index(balanced_flags: list[bool]) -> int | None:
    """The index of the first greedy evaluation from which every later one balanced (None if the last fell)."""
    first = None
    for index, is_balanced in enumerate(balanced_flags):
        if not is_balanced:
            first = None
        elif first is None:
            first = index
    return first


def balanced(states: np.ndarray, sample_time: float, window: float = 2.0, threshold: float = 0.1) -> bool:
    """|alpha| < threshold (wrapped) throughout the last `window` seconds of a trial."""
    last = max(1, int(round(window / sample_time)))
    alphas = np.abs(wrap_angle(states[-last:, 0]))
    return bool(np.all(alphas < threshold))
