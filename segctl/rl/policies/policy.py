"""Policies as functions of the full state, and the one rollout path they all share.

`rollout` steps `segctl/Segway-v1` with any `Policy` (the learned RBF actor, the
saturated discrete LQR, a policy from another library), so every method is judged by
the same dynamics, reward and balance test. The RBF policy is stored as `policy.npz`:
plain arrays only, loaded with `allow_pickle=False`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from segctl.config import TrainAcConfig
from segctl.errors import InputError
from segctl.files import load_npz, write_npz_atomic
from segctl.rl.kernel.features import RbfGrid
from segctl.rl.kernel.input_compensation import NO_COMPENSATION, check_compensation, compensated_input
from segctl.rl.kernel.link_filter import check_link_filter, filtered_link_angle
from segctl.rl.kernel.wheel_integral import check_wheel_integral, integral_input
from segctl.rl.kernel.learned_model import filter_input
from segctl.sae.encoder_kernel import EncoderArrays
from segctl.segway.angles import with_wrapped_link_angle
from segctl.segway.control import delayed_lqr, discrete_lqr, discretise, kalman_gain, linearise
from segctl.segway.env import SegwayEnv
from segctl.segway.parameters import STATE_NAMES, SegwayParameters
from segctl.segway.plant import PlantConfig, sensor_variances
from segctl.segway.reward import observe, observed_indices, weight_matrix

POLICY_FORMAT = 1


class Policy(Protocol):
    def input(self, state: np.ndarray) -> float:
        """The input u for a full state [alpha, beta, alpha_dot, beta_dot] (a policy with a memory may also
        have `reset()`, which `rollout` calls at the start of each episode)."""


@dataclass
class RbfPolicy:
    """pi(x) = sat(vartheta' phi(x)) (Eq. 2.1.19), phi on the observed variables or the code, and the
    learner's input memory h when it has one (config's `input_memory`; rl/kernel/actor_critic.py). With an
    `input_compensation` (mbac's `compensate_dead_zone`) the motor gets the dead-zone inverse's command of
    pi(x) (rl/kernel/input_compensation.py), and with a `wheel_integral` g (mbac's `wheel_integral`) of
    pi(x) - g s, s the measured wheel rates summed so far (rl/kernel/wheel_integral.py), and with a
    `link_filter` c (the config's `link_angle_filter`) pi reads the link angle through a complementary filter
    (rl/kernel/link_filter.py), as in the learner's own trials."""

    grid: RbfGrid
    actor: np.ndarray
    critic: np.ndarray
    observed: tuple[str, ...]
    u_max: float
    encoder: EncoderArrays
    metadata: dict[str, Any]
    input_memory: np.ndarray = field(default_factory=lambda: np.zeros(0))  # the memory's poles rho_i
    input_compensation: np.ndarray = field(default_factory=lambda: NO_COMPENSATION.copy())  # (band, width)
    wheel_integral: float = 0.0  # g, the integral's gain per sample; 0: none
    link_filter: float = 0.0  # c of the link angle's complementary filter; 0: none
    sample_time: float = 0.02  # dt of the filter's integration (the training trial's)
    memory: np.ndarray = field(init=False)  # h, zero at an episode's start
    wheel_sum: float = field(init=False)  # s, zero at an episode's start
    link_angle: float | None = field(init=False)  # a, the filtered link angle; None before the first measurement

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """The start of an episode: the input memory at rest and the wheel's sum at zero, as in a learning trial."""
        self.memory = np.zeros(len(self.input_memory))
        self.wheel_sum = 0.0
        self.link_angle = None

    def observation(self, state: np.ndarray) -> np.ndarray:
        """What the learner observes: the observed variables (or the code), then the input memory."""
        return self.observations(np.asarray(state, dtype=np.float64)[None])[0]

    def observations(self, states: np.ndarray) -> np.ndarray:
        """`observation` of each of a batch of full states (N, 4), all with the memory as it stands."""
        full = np.atleast_2d(np.asarray(states, dtype=np.float64))
        if self.encoder.enabled:
            seen = self.encoder.encode(with_wrapped_link_angle(full))
        else:
            indices = observed_indices(self.observed)
            seen = np.empty((full.shape[0], len(indices)))
            for row, state in zip(seen, full):
                observe(state, indices, row)
        return np.hstack([seen, np.broadcast_to(self.memory, (full.shape[0], len(self.memory)))])

    def input_for(self, observation: np.ndarray) -> float:
        """sat(vartheta' phi(observation)), changing nothing."""
        return float(np.clip(self.grid.values_sparse(self.actor, observation), -self.u_max, self.u_max))

    def input(self, state: np.ndarray) -> float:
        """The command for the next step of an episode; the memory then remembers the policy's input."""
        seen = state
        if self.link_filter:
            seen = np.array(state, dtype=np.float64)
            self.link_angle = seen[0] if self.link_angle is None else filtered_link_angle(
                self.link_angle, seen[0], seen[2], self.link_filter, self.sample_time)
            seen[0] = self.link_angle
        u = self.input_for(self.observation(seen))
        filter_input(self.memory, self.input_memory, u)
        shaped = integral_input(u, self.wheel_integral, self.wheel_sum, self.u_max) if self.wheel_integral else u
        self.wheel_sum += float(state[3])
        return float(compensated_input(shaped, self.input_compensation, self.u_max))

    def value_for(self, observation: np.ndarray) -> float:
        """V(observation) = theta' phi(observation), the critic's value."""
        return self.grid.values_sparse(self.critic, observation)

    def value(self, state: np.ndarray) -> float:
        return self.value_for(self.observation(state))


@dataclass
class LqrPolicy:
    """The saturated discrete LQR on the reward's own weights: u = sat(-K x)."""

    gain: np.ndarray  # on [alpha, beta, alpha_dot, beta_dot]; zero where a state is dropped
    u_max: float

    @classmethod
    def for_reward(
        cls,
        observed: list[str] | tuple[str, ...],
        state_weights: np.ndarray,
        input_weight: float,
        sample_time: float,
        params: SegwayParameters,
        beta_weight: float = 0.0,
    ) -> "LqrPolicy":
        """LQR for Q, P of Eq. 3.1.6 at the learner's sampling time.

        beta does not enter the dynamics, so with no weight on it it is dropped from the
        design (the discrete Riccati equation has no solution otherwise).
        """
        q_full = np.zeros((4, 4))
        indices = observed_indices(observed)
        q_full[np.ix_(indices, indices)] = state_weights
        if beta_weight > 0:
            q_full[1, 1] += beta_weight
        keep = [i for i in range(4) if i != 1 or q_full[1, 1] > 0]
        a_matrix, b_vector = linearise(params)
        ad, bd = discretise(a_matrix[np.ix_(keep, keep)], b_vector[keep], sample_time)
        gain_kept = discrete_lqr(ad, bd, q_full[np.ix_(keep, keep)], max(input_weight, 1e-8))
        gain = np.zeros(4)
        gain[keep] = gain_kept
        return cls(gain, params.max_input)

    def input(self, state: np.ndarray) -> float:
        x = with_wrapped_link_angle(state)
        return float(np.clip(-self.gain @ x, -self.u_max, self.u_max))


@dataclass
class ObserverLqrPolicy:
    """The LQR of `LqrPolicy.for_reward` on what a learner sees: a steady-state Kalman filter estimates the
    design's state from the measured observed variables, and the design knows the plant's input delay (its
    state carries the inputs still on their way, so the gain acts on them too). The control engineer's
    answer to a plant with sensors: exact model, measured signals, no knowledge of the draw."""

    gain: np.ndarray  # on [x_kept, u_{k-1} .. u_{k-d}]
    kept: np.ndarray  # indices of the design's states in the full state
    measured: np.ndarray  # rows of the measured (observed) variables in the kept state
    ad: np.ndarray
    bd: np.ndarray
    filter_gain: np.ndarray  # L of x = x- + L (y - C x-)
    u_max: float
    delay: int
    estimate: np.ndarray = field(init=False)
    pending: np.ndarray = field(init=False)  # the commands not yet applied, newest first
    started: bool = field(init=False)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.estimate = np.zeros(len(self.kept))
        self.pending = np.zeros(self.delay)
        self.started = False

    @classmethod
    def design(cls, trained: TrainAcConfig, plant: PlantConfig, beta_weight: float = 0.0) -> "ObserverLqrPolicy":
        observed = observed_indices(trained.observed)
        weights = weight_matrix(trained.reward.state_weights, len(observed))
        q_full = np.zeros((4, 4))
        q_full[np.ix_(observed, observed)] = weights
        q_full[1, 1] += beta_weight
        kept = np.array([i for i in range(4) if i != 1 or q_full[1, 1] > 0 or 1 in observed], dtype=np.int64)
        a_matrix, b_vector = linearise(trained.segway)
        ad, bd = discretise(a_matrix[np.ix_(kept, kept)], b_vector[kept], trained.trial.sample_time)
        delay, n = plant.delay_samples(trained.trial.sample_time), len(kept)
        gain = delayed_lqr(ad, bd, q_full[np.ix_(kept, kept)], trained.reward.input_weight, delay)
        measured = np.array([int(np.where(kept == i)[0][0]) for i in observed if i in kept], dtype=np.int64)
        c = np.zeros((len(measured), n))
        c[np.arange(len(measured)), measured] = 1.0
        variances = sensor_variances(plant, trained.trial.sample_time)[kept[measured]] + 1e-8
        process = 1e-6 * np.eye(n) + 1e-3 * np.outer(bd, bd)  # the input's path is where the plant is least known
        filter_gain = kalman_gain(ad, c, process, np.diag(variances))
        return cls(gain, kept, measured, ad, bd, filter_gain, trained.segway.max_input, delay)

    def input(self, state: np.ndarray) -> float:
        """The input for the measured full state `state` (only its observed variables are read)."""
        y = with_wrapped_link_angle(state)[self.kept[self.measured]]
        if not self.started:  # the first measurement: what is seen is taken as it is, the rest from rest
            prior = np.zeros(len(self.kept))
            prior[self.measured] = y
            self.started = True
        else:
            prior = self.estimate  # already predicted after the last input
        self.estimate = prior + self.filter_gain @ (y - prior[self.measured])
        z = np.concatenate([self.estimate, self.pending])
        u = float(np.clip(-self.gain @ z, -self.u_max, self.u_max))
        applied = u if self.delay == 0 else self.pending[-1]
        if self.delay:
            self.pending = np.concatenate([[u], self.pending[:-1]])
        self.estimate = self.ad @ self.estimate + self.bd * applied
        return u


@dataclass
class Trajectory:
    states: np.ndarray  # (steps + 1, 4)
    inputs: np.ndarray  # (steps,)
    rewards: np.ndarray  # (steps,)

    @property
    def total_reward(self) -> float:
        return float(np.sum(self.rewards))


def lqr_baseline(trained: TrainAcConfig, beta_weight: float = 0.0) -> LqrPolicy:
    """The saturated discrete LQR on a training config's own reward, sampling time and model."""
    weights = weight_matrix(trained.reward.state_weights, len(trained.observed))
    return LqrPolicy.for_reward(trained.observed, weights, trained.reward.input_weight, trained.trial.sample_time,
                                trained.segway, beta_weight)


def env_for(trained: TrainAcConfig, plant: PlantConfig | None = None, horizon: float | None = None) -> SegwayEnv:
    """The environment of a training config: same reward, sampling time, model; its trial length or
    `horizon` seconds, on its own plant or `plant`."""
    duration = trained.trial.duration if horizon is None else horizon
    return SegwayEnv(
        observed=trained.observed,
        state_weights=trained.reward.state_weights,
        input_weight=trained.reward.input_weight,
        sample_time=trained.trial.sample_time,
        max_steps=max(1, int(round(duration / trained.trial.sample_time))),
        parameters=trained.segway,
        max_substep=trained.max_substep,
        integrator=trained.integrator,
        plant=trained.plant if plant is None else plant,
    )


_LQR_RETURNS: dict[str, float] = {}


def lqr_return(trained: TrainAcConfig) -> float:
    """The saturated LQR's return on a training config's own reward, from its start (cached per reward,
    model and trial: a sweep asks for it once per seed). On an imperfect plant it is the LQR that sees
    through a Kalman filter, as `segctl evaluate` compares (the plain LQR falls on link-only there), on
    one fixed draw (seed 0), so the figure is a number of the config, not of the moment."""
    key = json.dumps(trained.model_dump(mode="json", exclude={"seed", "trials", "eval_every", "checkpoint_every"}),
                     sort_keys=True)
    if key not in _LQR_RETURNS:
        ideal = trained.plant.ideal
        lqr = lqr_baseline(trained) if ideal else ObserverLqrPolicy.design(trained, trained.plant)
        trajectory = rollout(lqr, env_for(trained), np.array(trained.trial.start_state), None if ideal else 0)
        _LQR_RETURNS[key] = trajectory.total_reward
    return _LQR_RETURNS[key]


def rollout(policy: Policy, env: SegwayEnv, start_state: np.ndarray, seed: int | None = None) -> Trajectory:
    """One greedy episode of `policy` in `env` from `start_state`, the policy acting on what the sensors
    report and the rewards on the true state; `seed` draws the episode's plant (segway/plant.py)."""
    env.reset(seed=seed, options={"state": np.asarray(start_state, dtype=np.float64)})
    if hasattr(policy, "reset"):  # a policy with a memory starts each episode from rest
        policy.reset()
    states = [env.state.copy()]
    inputs, rewards = [], []
    truncated = False
    while not truncated:
        u = policy.input(env.measured)  # what the sensors report (the state itself on an exact plant)
        _, _, _, truncated, info = env.step(np.array([u / env.u_max]))
        states.append(info["state"])
        inputs.append(info["u"])
        rewards.append(info["true_reward"])
    return Trajectory(np.array(states), np.array(inputs), np.array(rewards))


def save_policy(path: Path, policy: RbfPolicy) -> None:
    """Write policy.npz (plain arrays only) in one atomic write."""
    grid, encoder = policy.grid, policy.encoder
    write_npz_atomic(path, dict(
        format=np.array(POLICY_FORMAT),
        actor=policy.actor, critic=policy.critic,
        lows=grid.lows, highs=grid.highs, counts=grid.counts, widths=grid.widths, active=grid.active,
        taper=np.array(grid.taper),
        observed=np.array(policy.observed, dtype=np.str_),
        u_max=np.array(policy.u_max),
        input_memory=np.asarray(policy.input_memory, dtype=np.float64),
        input_compensation=np.asarray(policy.input_compensation, dtype=np.float64),
        wheel_integral=np.array([policy.wheel_integral], dtype=np.float64),
        link_filter=np.array([policy.link_filter, policy.sample_time], dtype=np.float64),
        encoder_weights=encoder.weights, encoder_biases=encoder.biases, encoder_shapes=encoder.shapes,
        encoder_activation=np.array(encoder.activation),
        encoder_mean=encoder.input_mean, encoder_scale=encoder.input_scale, encoder_skip=encoder.skip,
        encoder_transform_scales=encoder.transform_scales,
        metadata=np.array(json.dumps(policy.metadata)),
    ))


def load_policy(path: Path) -> RbfPolicy:
    """Read policy.npz without unpickling anything; a malformed file is an InputError."""
    arrays = load_npz(path, "policy file")
    required = {"format", "actor", "critic", "lows", "highs", "counts", "widths", "active", "observed", "u_max"}
    missing = sorted(required - arrays.keys())
    if missing:
        raise InputError(f"{path} lacks {', '.join(missing)}")
    try:
        return _policy_from_arrays(arrays)
    except (ValueError, TypeError, IndexError, OverflowError, json.JSONDecodeError) as error:
        raise InputError(f"{path} is not a usable policy: {error}") from None


def _policy_from_arrays(arrays: dict[str, np.ndarray]) -> RbfPolicy:
    """Rebuild a policy from policy.npz's arrays, checking what the rollout relies on (ValueError)."""
    if int(arrays["format"]) != POLICY_FORMAT:
        raise ValueError(f"policy format {int(arrays['format'])}; this segctl reads {POLICY_FORMAT}")
    if not np.issubdtype(arrays["counts"].dtype, np.integer):
        raise ValueError(f"feature counts are {arrays['counts'].dtype}, not integers")
    counts = arrays["counts"].astype(np.int64)
    if counts.ndim != 1 or not 1 <= len(counts) <= 8 or (counts < 1).any() or np.prod(counts.astype(float)) > 1e9:
        raise ValueError(f"feature counts {arrays['counts'].tolist()} are not a grid segctl makes")
    taper = bool(arrays["taper"]) if "taper" in arrays else False  # files before the taper used the nearest centres
    active = arrays["active"]
    if not np.issubdtype(active.dtype, np.integer):
        raise ValueError(f"the active centres are {active.dtype}, not integers")
    geometry = [np.asarray(arrays[name]) for name in ("lows", "highs", "widths")]
    if not all(np.issubdtype(values.dtype, np.floating) for values in geometry):
        raise ValueError("the feature lows, highs and widths must be floating-point arrays")
    grid = RbfGrid(*(values.astype(np.float64) for values in geometry[:2]), counts, geometry[2].astype(np.float64),
                   active.astype(np.int64), taper)
    grid.check()
    if arrays["actor"].shape != (grid.size,) or arrays["critic"].shape != (grid.size,):
        raise ValueError(f"weights do not match the feature layout ({grid.size} features)")
    if not (np.isfinite(arrays["actor"]).all() and np.isfinite(arrays["critic"]).all()):
        raise ValueError("the weights hold non-finite values")
    u_max = arrays["u_max"]
    if u_max.shape != () or not np.issubdtype(u_max.dtype, np.floating) or not 0 < float(u_max) <= 1e9:
        raise ValueError(f"u_max {u_max.tolist()} is not one positive number")
    observed = tuple(str(name) for name in arrays["observed"])
    if any(name not in STATE_NAMES for name in observed):
        raise ValueError(f"unknown observed variables {observed}")
    encoder = EncoderArrays.none()
    if "encoder_shapes" in arrays and arrays["encoder_shapes"].shape[0] > 0:
        encoder = EncoderArrays(
            arrays["encoder_weights"], arrays["encoder_biases"], arrays["encoder_shapes"].astype(np.int64),
            int(arrays["encoder_activation"]), arrays["encoder_mean"], arrays["encoder_scale"],
            arrays["encoder_skip"] if "encoder_skip" in arrays else np.zeros((0, 0)),
            arrays["encoder_transform_scales"] if "encoder_transform_scales" in arrays else np.zeros(0),
        )
        code, inputs = int(encoder.shapes[-1, 0]), int(encoder.shapes[0, 1])
        if encoder.skip.shape not in ((0, 0), (code, inputs)):
            raise ValueError(f"the encoder's linear path has shape {encoder.skip.shape}, not ({code}, {inputs})")
        scales = encoder.transform_scales
        if scales.shape not in ((0,), (inputs,)) or not (np.isfinite(scales).all() and (scales > 0).all()):
            raise ValueError(f"the encoder's transform scales {scales.tolist()[:8]} are not {inputs} positive numbers")
    memory = arrays["input_memory"] if "input_memory" in arrays else np.zeros(0)  # files before it had none
    if memory.ndim != 1 or not ((memory >= 0) & (memory < 1)).all():
        raise ValueError(f"the input memory's poles {memory.tolist()[:8]} are not in [0, 1)")
    seen = int(encoder.shapes[-1, 0]) if encoder.enabled else len(observed)
    if len(counts) != seen + len(memory):
        raise ValueError(f"the grid has {len(counts)} dimensions for {seen} observed (or code) variables and "
                         f"{len(memory)} input memories")
    compensation = arrays["input_compensation"] if "input_compensation" in arrays else NO_COMPENSATION.copy()
    check_compensation(compensation)  # files before it had none
    integral = arrays["wheel_integral"] if "wheel_integral" in arrays else np.zeros(1)  # nor this
    if integral.shape != (1,):
        raise ValueError(f"the wheel integral's gain has shape {integral.shape}, not (1,)")
    check_wheel_integral(float(integral[0]))
    link_filter = arrays["link_filter"] if "link_filter" in arrays else np.array([0.0, 0.02])  # nor this
    if (link_filter.shape != (2,) or not np.issubdtype(link_filter.dtype, np.floating)
            or not (np.isfinite(link_filter[1]) and link_filter[1] > 0)):
        raise ValueError(f"a link-angle filter is two numbers (weight, sample time > 0), not {link_filter.tolist()[:4]}")
    check_link_filter(float(link_filter[0]))
    metadata = json.loads(str(arrays["metadata"])) if "metadata" in arrays else {}
    return RbfPolicy(grid, arrays["actor"], arrays["critic"], observed, float(arrays["u_max"]), encoder, metadata,
                     memory, compensation.astype(np.float64), float(integral[0]), float(link_filter[0]),
                     float(link_filter[1]))
