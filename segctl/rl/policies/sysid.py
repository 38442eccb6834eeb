"""A control engineer's baseline: identify a linear model by least squares, balance with its LQR.

The recipe (`sysid-lqr` in benchmarks/compare.py): the first trial applies random input from
the start state; after every trial, fit y_{k+1} = A y_k + B u_k by least squares on every
transition so far whose link angle is within `fit_angle` of the upright, and run the discrete
LQR of (A, B) on the reward's own Q and P as the next trial's policy. Only the observed
variables y enter: on link-only control the wheel velocity is missing and the linear model
of (alpha, alpha_dot) is wrong, which is where this recipe fails.

Trials are real: each one steps the simulator through `rollout`; an identification trial is
a trial. A model whose Riccati equation has no stabilising solution gives another random trial.
On an imperfect plant every trial and every greedy evaluation meets its own seeded draw, and the
policy acts on what the sensors report; the fit reads the true states, an advantage a real engineer
does not have (so the recipe's figures there are a bound on what it can do).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg

from segctl.rl.kernel.actor_critic import balanced
from segctl.rl.policies.policy import Trajectory, rollout
from segctl.segway.control import discrete_lqr
from segctl.segway.env import SegwayEnv
from segctl.segway.reward import observe, observed_indices

DEFAULT_FIT_ANGLE = 0.8
"""rad: transitions from |alpha| >= this are left out of the fit (the link has fallen too far
for a model linear about the upright)."""


def fit_linear_model(
    observations: np.ndarray, inputs: np.ndarray, next_observations: np.ndarray, ridge: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """A, B minimising sum_k |y_{k+1} - A y_k - B u_k|^2 (+ ridge |[A B]|^2): ordinary least squares.

    observations, next_observations: (n, d); inputs: (n,). ValueError with fewer than d + 1
    transitions or a rank-deficient regressor (no ridge), where the fit is not determined.
    """
    observations = np.asarray(observations, dtype=np.float64)
    next_observations = np.asarray(next_observations, dtype=np.float64)
    inputs = np.asarray(inputs, dtype=np.float64).reshape(-1, 1)
    if observations.ndim != 2 or observations.shape != next_observations.shape or len(inputs) != len(observations):
        raise ValueError("observations, inputs and next observations must be (n, d), (n,) and (n, d)")
    dims = observations.shape[1]
    regressor = np.hstack([observations, inputs])
    if ridge <= 0 and (len(regressor) < dims + 1 or np.linalg.matrix_rank(regressor) < dims + 1):
        raise ValueError(f"{len(regressor)} transitions do not determine a model of {dims} variables and one input")
    gram = regressor.T @ regressor + ridge * np.eye(dims + 1)
    theta = np.linalg.solve(gram, regressor.T @ next_observations)  # (d + 1, d)
    return np.ascontiguousarray(theta[:dims].T), np.ascontiguousarray(theta[dims])


@dataclass
class ObservedLqrPolicy:
    """u = sat(-K y) on the observed variables y (alpha wrapped), K the LQR of an identified model."""

    gain: np.ndarray
    indices: np.ndarray
    u_max: float

    def input(self, state: np.ndarray) -> float:
        observed = np.empty(len(self.indices))
        observe(np.asarray(state, dtype=np.float64), self.indices, observed)
        return float(np.clip(-self.gain @ observed, -self.u_max, self.u_max))


@dataclass
class RandomInputPolicy:
    """Independent uniform inputs in [-u_max, u_max] at every step: an identification trial."""

    rng: np.random.Generator
    u_max: float

    def input(self, state: np.ndarray) -> float:
        return float(self.rng.uniform(-self.u_max, self.u_max))


@dataclass
class SysidLqr:
    """The recipe as a learner: `next_trial()` runs one real trial and returns its record.

    The record's greedy evaluation after trial t is the LQR fitted on trials 1..t, from the
    start state (the policy the next trial will run, which is deterministic).
    """

    env: SegwayEnv
    observed: tuple[str, ...]
    state_weights: np.ndarray
    input_weight: float
    start_state: np.ndarray
    seed: int
    fit_angle: float = DEFAULT_FIT_ANGLE
    balance_window: float = 2.0
    balance_threshold: float = 0.1
    trials_done: int = 0
    policy: Any = None
    data: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.indices = observed_indices(self.observed)
        self.rng = np.random.default_rng(self.seed)
        self.policy = RandomInputPolicy(self.rng, self.env.u_max)
        self.greedy: Trajectory | None = None

    def plant_seed(self, stream: int) -> int | None:
        """The seed of the plant draw for stream 1 (the next trial) or 2 (its greedy evaluation); None on the
        ideal plant, which draws nothing."""
        if self.env.plant.ideal:
            return None
        return int(np.random.SeedSequence([self.seed, stream, self.trials_done]).generate_state(1)[0])

    def observations(self, states: np.ndarray) -> np.ndarray:
        out = np.empty((len(states), len(self.indices)))
        for k, state in enumerate(states):
            observe(state, self.indices, out[k])
        return out

    def model(self) -> tuple[np.ndarray, np.ndarray]:
        """A, B fitted on every transition so far that starts within `fit_angle` of the upright."""
        observations = np.vstack([o for o, _, _ in self.data])
        inputs = np.concatenate([u for _, u, _ in self.data])
        following = np.vstack([n for _, _, n in self.data])
        near = np.abs(observations[:, 0]) < self.fit_angle
        return fit_linear_model(observations[near], inputs[near], following[near])

    def design(self) -> ObservedLqrPolicy | None:
        """The LQR of the current model, or None where the fit or the Riccati equation has no solution."""
        try:
            a_matrix, b_vector = self.model()
            gain = discrete_lqr(a_matrix, b_vector, self.state_weights, max(self.input_weight, 1e-8))
        except (ValueError, np.linalg.LinAlgError, scipy.linalg.LinAlgError):
            return None
        if not np.all(np.isfinite(gain)):
            return None
        return ObservedLqrPolicy(gain, self.indices, self.env.u_max)

    def next_trial(self) -> dict[str, Any]:
        trajectory = (self.greedy if isinstance(self.policy, ObservedLqrPolicy) and self.greedy is not None
                      else rollout(self.policy, self.env, self.start_state, self.plant_seed(1)))
        observed = self.observations(trajectory.states)
        self.data.append((observed[:-1], trajectory.inputs, observed[1:]))
        self.trials_done += 1
        record: dict[str, Any] = {"trial": self.trials_done, "return": trajectory.total_reward,
                                  "identification": not isinstance(self.policy, ObservedLqrPolicy)}
        designed = self.design()
        self.policy = designed if designed is not None else RandomInputPolicy(self.rng, self.env.u_max)
        if designed is None:
            # no policy to evaluate: the next trial identifies again; its own return stands in
            record.update(greedy_return=trajectory.total_reward, greedy_balanced=False)
            self.greedy = None
            return record
        self.greedy = rollout(designed, self.env, self.start_state, self.plant_seed(2))
        record["greedy_return"] = self.greedy.total_reward
        record["greedy_balanced"] = balanced(self.greedy.states, self.env.sample_time, self.balance_window,
                                             self.balance_threshold)
        return record
