"""What a sweep tries next: Optuna's sampler, made anew for each configuration, and the space's draws.

The sampler is seeded by the sweep's seed and the trial's number, never by which worker asks,
so a replacement worker, a joined machine or a resumed sweep draws new configurations from the
study's history; a draw that repeats a configuration done, running or waiting is recognised
(`repeated`) and drawn again, at most MAX_REDRAWS times.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from segctl.config import Choices, FloatRange, IntRange, SweepConfig

DUPLICATE_ATTR = "duplicate_of"


MAX_REDRAWS = 50
"""Draws in a row that only repeat configurations before a worker takes the space as exhausted."""


def toml_value(value: Any) -> str:
    """A value as TOML for `--set` (JSON's numbers, strings, booleans and arrays are TOML too)."""
    return json.dumps(value)


def suggest(trial: Any, space: dict[str, Any]) -> list[str]:
    """The trial's point in the space, as `--set key=value` overrides."""
    overrides = []
    for key, dimension in space.items():
        if isinstance(dimension, FloatRange):
            value: Any = trial.suggest_float(key, dimension.low, dimension.high, log=dimension.log)
        elif isinstance(dimension, IntRange):
            value = trial.suggest_int(key, dimension.low, dimension.high, log=dimension.log)
        else:  # Optuna's choices must be scalars: choose among their TOML texts
            assert isinstance(dimension, Choices)
            value = json.loads(trial.suggest_categorical(key, [toml_value(c) for c in dimension.choices]))
        overrides.append(f"{key}={toml_value(value)}")
    return overrides


def trial_seed(config: SweepConfig, number: int) -> int:
    """The sampler's seed for trial `number`: the sweep's seed and the trial, not the worker."""
    return int(np.random.SeedSequence([config.seed, number]).generate_state(1)[0])


def fresh_draw_sampler(config: SweepConfig) -> Any:
    """A sampler that makes the configured one afresh for each trial, seeded by `trial_seed`.

    Optuna's samplers are stateless but for their random stream; drawing each trial with its
    own stream keeps a sweep's proposals the same whichever worker asks, and new after a resume.
    """
    import optuna

    class FreshDrawSampler(optuna.samplers.BaseSampler):
        def __init__(self) -> None:
            self.inner = make_sampler(config, config.seed)

        def before_trial(self, study: Any, trial: Any) -> None:
            self.inner = make_sampler(config, trial_seed(config, trial.number))
            self.inner.before_trial(study, trial)

        def infer_relative_search_space(self, study: Any, trial: Any) -> Any:
            return self.inner.infer_relative_search_space(study, trial)

        def sample_relative(self, study: Any, trial: Any, search_space: Any) -> Any:
            return self.inner.sample_relative(study, trial, search_space)

        def sample_independent(self, study: Any, trial: Any, name: str, distribution: Any) -> Any:
            return self.inner.sample_independent(study, trial, name, distribution)

        def after_trial(self, study: Any, trial: Any, state: Any, values: Any) -> None:
            # GridSampler's after_trial only calls study.stop() once the grid is used up, which raises
            # outside study.optimize (and before tell stores the trial: the last configuration would
            # never complete); a sweep ends by its own count of configurations
            if not isinstance(self.inner, optuna.samplers.GridSampler):
                self.inner.after_trial(study, trial, state, values)

        def reseed_rng(self) -> None:
            self.inner.reseed_rng()

    return FreshDrawSampler()


def make_sampler(config: SweepConfig, seed: int) -> Any:
    import optuna

    name = config.sampler if config.sampler != "auto" else ("tpe" if len(config.objectives) == 1 else "nsga2")
    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True)
    if name == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed)
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    grid = {}
    for key, dimension in config.space.items():
        if isinstance(dimension, IntRange):
            grid[key] = list(range(dimension.low, dimension.high + 1))
        else:
            assert isinstance(dimension, Choices)
            grid[key] = [toml_value(c) for c in dimension.choices]
    return optuna.samplers.GridSampler(grid, seed=seed)


def repeated(study: Any, trial: Any) -> int | None:
    """The number of a configuration done, running or waiting with the same parameters, if any."""
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    this = next(t for t in trials if t.number == trial.number)
    if "fixed_params" in this.system_attrs:
        return None  # a queued trial (a retry) runs its configuration again on purpose
    counted = (TrialState.COMPLETE, TrialState.RUNNING, TrialState.WAITING)
    for other in trials:
        if other.number != trial.number and other.state in counted and other.params == trial.params:
            return other.number
    return None
