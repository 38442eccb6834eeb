"""The learning loop around Algorithm 1: trials, greedy evaluations, checkpoints as arrays.

Knows nothing of files: `Trainer.next_trial()` returns one metrics record, and
`Trainer.state()` / `Trainer.restore()` give and take everything needed to continue
bit-for-bit (weights, random generator, evaluations so far).
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np

from segctl.config import LearningConfig, TrainAcConfig
from segctl.rl.kernel.actor_critic import (
    ActorCritic,
    LearnerSettings,
    TrialResult,
    balanced,
    first_balanced_index,
    trace_window,
)
from segctl.rl.kernel.features import RbfGrid
from segctl.rl.kernel.replay import replay_shapes
from segctl.rl.learners import BetweenTrials, learner_for
from segctl.rl.policies.policy import RbfPolicy
from segctl.sae.encoder_kernel import EncoderArrays
from segctl.segway.dynamics import integrator_steps
from segctl.segway.plant import PlantDraw, draw_plant
from segctl.segway.reward import observed_indices, weight_matrix


def build_grid(config: TrainAcConfig, code_ranges: list[tuple[float, float]] | None = None) -> RbfGrid:
    """The RBF grid of the config; 'auto' ranges and widths come from `code_ranges` (1 and 99 % points)."""
    features = config.features
    if features.ranges == "auto":
        if code_ranges is None:
            raise ValueError("features.ranges = 'auto' needs stored code ranges (train-ac --encoder)")
        ranges = [auto_range(low, high, features.auto_margin) for low, high in code_ranges]
    else:
        ranges = [tuple(r) for r in features.ranges]
    lows = [low for low, _ in ranges]
    highs = [high for _, high in ranges]
    if features.widths == "auto":
        widths = auto_widths(lows, highs, features.counts, features.width_overlap)
    else:
        widths = list(features.widths)
    return RbfGrid.build(lows, highs, features.counts, widths, [features.active] * len(features.counts),
                         taper=features.window == "taper")


def auto_range(low: float, high: float, margin: float) -> tuple[float, float]:
    """A grid range: the stored percentile range widened by `margin` of its width on each side."""
    span = max(high - low, 1e-9)
    return low - margin * span, high + margin * span


def auto_widths(lows: list[float], highs: list[float], counts: list[int], overlap: float) -> list[float]:
    """Variances with std = overlap * grid spacing, the rule the thesis's presets follow."""
    widths = []
    for low, high, count in zip(lows, highs, counts):
        spacing = (high - low) / max(count - 1, 1)
        widths.append((overlap * spacing) ** 2)
    return widths


def check_observation_layout(config: TrainAcConfig, on_code: bool) -> None:
    """ValueError unless features.counts has an entry for each variable the learner observes: the observed
    ones and the input memory (on a code, encoder.py checks the code's size)."""
    memory = len(config.input_memory)
    if on_code:
        if memory:
            raise ValueError("input_memory on a code (train-ac --encoder) is not supported yet: set input_memory = []")
        return
    observes = len(config.observed) + memory
    if len(config.features.counts) != observes:
        inputs = f" and {memory} input memor{'y' if memory == 1 else 'ies'}" if memory else ""
        raise ValueError(f"features.counts has {len(config.features.counts)} entries, but the learner observes "
                         f"{observes} variables: {config.observed}{inputs}")


def learner_settings(
    config: TrainAcConfig, encoder: EncoderArrays | None = None, grid: RbfGrid | None = None
) -> LearnerSettings:
    encoder = encoder or EncoderArrays.none()
    check_observation_layout(config, encoder.enabled)
    grid = grid or build_grid(config)
    indices = observed_indices(config.observed)
    learning = config.learning
    steps = int(round(config.trial.duration / config.trial.sample_time))
    return LearnerSettings(
        grid=grid,
        observed_indices=indices,
        state_weights=weight_matrix(config.reward.state_weights, len(indices)),
        input_weight=config.reward.input_weight,
        discount=learning.discount,
        trace_decay=learning.trace_decay,
        critic_rate=learning.critic_rate,
        actor_rate=learning.actor_rate,
        trace_window=trace_window(learning.trace_decay, learning.discount, learning.trace_tolerance),
        sample_time=config.trial.sample_time,
        substeps=integrator_steps(config.trial.sample_time, config.integrator, config.max_substep),
        integrator=config.integrator,
        trace_update=learning.trace_update,
        steps=steps,
        segway=config.segway.as_array(),
        encoder=encoder,
        algorithm=learning.algorithm,
        model_rate=config.model.rate,
        model_critic_rate=config.model.critic_rate,
        replay_capacity=config.replay.capacity if config.replay.updates > 0 else 0,
        replay_updates=config.replay.updates,
        replay_critic_rate=config.replay.critic_rate,
        replay_actor_rate=config.replay.actor_rate,
        arrays=extra_state_shapes(config),
        input_memory=np.array(config.input_memory, dtype=np.float64),
        actor_lag=learning.actor_lag,
        link_filter=config.link_angle_filter,
        step_kind=learner_for(learning.algorithm).online_actor,  # resolved here, once: the kernel never reads the table
    )


def extra_state_shapes(config: TrainAcConfig) -> dict[str, tuple[int, ...]]:
    """Checkpoint arrays beyond actor and critic: the replay buffer's and the learner's own (and their shapes)."""
    shapes: dict[str, tuple[int, ...]] = {}
    if config.replay.updates > 0:
        shapes.update(replay_shapes(config.replay.capacity, len(config.features.counts)))
    shapes.update(learner_for(config.learning.algorithm).array_shapes(config))
    return shapes


def check_extra_state(state: dict[str, np.ndarray], config: TrainAcConfig) -> None:
    """ValueError unless the checkpoint holds the arrays this config's learner needs, finite and of the right shape."""
    for name, shape in extra_state_shapes(config).items():
        if name not in state:
            raise ValueError(f"it has no {name!r} array (written by another learning.algorithm or replay setting)")
        if state[name].shape != shape:
            raise ValueError(f"its {name!r} has shape {state[name].shape}; this config needs {shape}")
        expected = np.int64 if name == "replay_counters" else np.float64
        if state[name].dtype != expected:  # another dtype would be cast silently, and a model wiped
            raise ValueError(f"its {name!r} holds {state[name].dtype}, not {np.dtype(expected)}")
        if not np.isfinite(state[name]).all():
            raise ValueError(f"its {name!r} holds non-finite values")
    if "input_compensation" in state:  # the kernel divides by its width
        from segctl.rl.kernel.input_compensation import check_compensation

        check_compensation(state["input_compensation"])
    if "replay_counters" in state:
        held, slot = (int(v) for v in state["replay_counters"])
        if not (0 <= held <= config.replay.capacity and 0 <= slot < max(config.replay.capacity, 1)):
            raise ValueError(f"its replay counters {held}, {slot} do not fit capacity {config.replay.capacity}")


def exploration_sequence(
    learning: LearningConfig, trials_done: int, steps: int, rng: np.random.Generator
) -> np.ndarray:
    """Delta u_k: Gaussian with the (decaying) variance at every N-th step, zero otherwise."""
    variance = max(
        learning.exploration_variance * learning.exploration_decay**trials_done,
        min(learning.min_exploration_variance, learning.exploration_variance),
    )
    noise = rng.normal(0.0, np.sqrt(variance), steps + 1)
    mask = np.zeros(steps + 1)
    mask[:: learning.exploration_every] = 1.0
    return noise * mask


PLANT_STREAMS = {"trial": 1, "evaluation": 2}
"""The plant's own random streams, apart from the trainer's generator: the ideal plant draws nothing, so
its runs stay bit for bit, and a trial's plant depends only on the seed and the trial's number."""


def trial_plant(config: TrainAcConfig, purpose: str, trial: int, steps: int) -> PlantDraw | None:
    """The plant of real trial `trial` (or of the greedy evaluation after it); None on the ideal plant."""
    if config.plant.ideal:
        return None
    rng = np.random.default_rng([config.seed, PLANT_STREAMS[purpose], trial])
    return draw_plant(config.segway, config.plant, config.trial.sample_time, steps, rng)


class Trainer:
    """Runs trials one at a time and keeps what a checkpoint needs."""

    def __init__(self, config: TrainAcConfig, settings: LearnerSettings):
        self.config = config
        self.settings = settings
        self.learner = ActorCritic(settings)
        self.rng = np.random.default_rng(config.seed)
        self.trials_done = 0
        self.evaluations: list[tuple[int, bool, float]] = []  # (trial, balanced, greedy return)
        self.learning_seconds = 0.0
        self.evaluation_seconds = 0.0
        self.last_greedy: TrialResult | None = None
        ActorCritic(settings).greedy_trial(self.start_state)  # compile or load the kernel outside the timings

    @property
    def start_state(self) -> np.ndarray:
        return np.array(self.config.trial.start_state)

    def policy(self, metadata: dict[str, Any]) -> RbfPolicy:
        """The greedy policy learned so far (what policy.npz holds), with `metadata` for its file."""
        return RbfPolicy(self.settings.grid, self.learner.policy_actor, self.learner.critic,
                         tuple(self.config.observed), self.config.segway.max_input, self.settings.encoder, metadata,
                         np.array(self.config.input_memory, dtype=np.float64), self.learner.compensation.copy(),
                         self.learner.wheel_integral, self.learner.link_filter, self.config.trial.sample_time)

    def exploration(self) -> np.ndarray:
        """The next real trial's exploration (Eq. 2.1.15's noise), scaled as the learner asks; draws from the generator."""
        exploration = exploration_sequence(self.config.learning, self.trials_done, self.settings.steps, self.rng)
        scale = learner_for(self.settings.algorithm).exploration_scale
        return exploration if scale is None else exploration * scale(self.learner, self.config)

    def is_balanced(self, result: TrialResult) -> bool:
        b = self.config.balance
        return balanced(result.states, self.settings.sample_time, b.window, b.threshold)

    def next_trial(self) -> dict[str, Any]:
        """Run the next learning trial (and a greedy evaluation when due); its metrics record."""
        u_max = self.config.segway.max_input
        exploration = self.exploration()
        first_input = self.rng.uniform(-u_max, u_max) if self.config.trial.random_first_input else None
        started = time.perf_counter()
        plant = trial_plant(self.config, "trial", self.trials_done + 1, self.settings.steps)
        result = self.learner.trial(self.start_state, exploration, first_input, learn=True, plant_draw=plant)
        extra_metrics: dict[str, Any] = {}
        if not result.failed_step:
            if self.settings.replay_updates:
                self.learner.replay(self.rng.integers(0, self.learner.transitions_held, self.settings.replay_updates))
            hook = learner_for(self.settings.algorithm).between_trials
            if hook is not None:
                extra_metrics = hook(BetweenTrials(self.learner, result, self.rng, self.config, self.trials_done + 1))
        seconds = time.perf_counter() - started
        self.learning_seconds += seconds
        self.trials_done += 1
        trial = self.trials_done
        if result.failed_step:
            raise FloatingPointError(f"non-finite values at trial {trial}, step {result.failed_step}")
        if not all(np.isfinite(array).all() for array in self.learner.arrays.values()):
            raise FloatingPointError(f"non-finite values in the learner's arrays after trial {trial}")
        n = self.settings.steps
        record: dict[str, Any] = {
            "trial": trial,
            "return": result.total_reward,
            "mean_abs_td": float(np.mean(np.abs(result.td_errors[:n]))),
            "final_td": float(result.td_errors[n - 1]),
            "final_state": result.states[-1].tolist(),
            "balanced": self.is_balanced(result),
            "seconds": seconds,
            **extra_metrics,
        }
        if trial % self.config.eval_every == 0 or trial == self.config.trials:
            started = time.perf_counter()
            greedy = self.learner.greedy_trial(self.start_state, trial_plant(self.config, "evaluation", trial,
                                                                             self.settings.steps))
            self.evaluation_seconds += time.perf_counter() - started
            if greedy.failed_step:
                raise FloatingPointError(f"non-finite values in the greedy evaluation after trial {trial}")
            self.last_greedy = greedy
            greedy_balanced = self.is_balanced(greedy)
            self.evaluations.append((trial, greedy_balanced, greedy.total_reward))
            record["greedy_return"] = greedy.total_reward
            record["greedy_balanced"] = greedy_balanced
        return record

    def first_balanced_trial(self) -> int | None:
        """The first trial from which every later greedy evaluation balanced (None if the last did not)."""
        index = first_balanced_index([is_balanced for _, is_balanced, _ in self.evaluations])
        return None if index is None else self.evaluations[index][0]

    def summary(self) -> dict[str, Any]:
        final = self.evaluations[-1] if self.evaluations else None
        return {
            "first_balanced_trial": self.first_balanced_trial(),
            "final_greedy_return": final[2] if final else None,
            "final_greedy_balanced": final[1] if final else None,
            "ms_per_trial": 1000.0 * self.learning_seconds / max(self.trials_done, 1),
            "learning_seconds": self.learning_seconds,
            "evaluation_seconds": self.evaluation_seconds,
            "trials": self.trials_done,
            "features": self.settings.grid.size,
            "active_features": self.settings.grid.max_active,
            "trace_window": self.settings.trace_window,
        }

    def state(self) -> dict[str, np.ndarray]:
        """Everything needed to continue exactly where this trainer is."""
        meta = {
            "trials_done": self.trials_done,
            "rng": self.rng.bit_generator.state,
            "evaluations": self.evaluations,
            "learning_seconds": self.learning_seconds,
            "evaluation_seconds": self.evaluation_seconds,
        }
        state = {"critic": self.learner.critic, "actor": self.learner.actor, "meta": np.array(json.dumps(meta))}
        state.update(self.learner.arrays)
        return state

    def restore(self, state: dict[str, np.ndarray]) -> None:
        meta = json.loads(str(state["meta"]))
        self.learner.critic[:] = state["critic"]
        self.learner.actor[:] = state["actor"]
        check_extra_state(state, self.config)
        for name, array in self.learner.arrays.items():
            array[:] = state[name]
        self.trials_done = int(meta["trials_done"])
        self.rng.bit_generator.state = meta["rng"]
        self.evaluations = [(int(t), bool(b), float(r)) for t, b, r in meta["evaluations"]]
        self.learning_seconds = float(meta["learning_seconds"])
        self.evaluation_seconds = float(meta.get("evaluation_seconds", 0.0))
