"""One sweep worker: ask Optuna for a configuration, run it on every tuning seed, tell the result.

A worker runs each seed as an ordinary train-ac run, in-process (the compiled kernel is
loaded once per worker), whose parent is the sweep run and whose run.json records the
host. The per-seed figures are stored as trial attributes, so a sweep's results can be
read from the storage alone. Workers on one machine and on many share nothing but the
storage: a worker stops when the study holds `trials` configurations done or running.
"""

from __future__ import annotations

import json
import os
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from segctl.config import Choices, FloatRange, IntRange, SweepConfig, TrainAcConfig
from segctl.errors import RunInterrupted, SegctlError

WORKER_ATTR = "worker"
SEEDS_ATTR = "seeds"
OVERRIDES_ATTR = "overrides"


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


def penalised(result: dict[str, Any], objective: str) -> float:
    """One seed's figure for an objective; a seed that never balanced counts as twice the budget."""
    if objective in ("train_mse", "validation_mse", "seconds"):  # train-sae: as measured
        return float(result[objective])
    budget = 2 * result["trials"]
    if objective == "first_balanced_trial":
        first = result["first_balanced_trial"]
        return float(first if first is not None else budget)
    if objective == "seconds_to_balance":
        first = result["first_balanced_trial"]
        return float((first if first is not None else budget) * result["ms_per_trial"] / 1000.0)
    ratio = result["return_ratio"]
    return float(ratio if ratio is not None else 1e6)


def objective_values(results: list[dict[str, Any]], objectives: list[str]) -> list[float]:
    """The median over seeds of each objective (each minimised)."""
    return [float(np.median([penalised(r, objective) for r in results])) for objective in objectives]


@dataclass
class WorkerSpec:
    """Everything a worker process needs (picklable: it crosses a process boundary)."""

    study: str
    storage: dict[str, Any]
    config: dict[str, Any]
    base: dict[str, Any]
    encoder_run: str | None
    sweep_run: str
    root: str
    memory_budget: float
    index: int = 0


_LQR_RETURNS: dict[str, float] = {}


def lqr_return(config: TrainAcConfig) -> float:
    """The saturated LQR's return on the configuration's own reward, from its start (cached)."""
    from segctl.commands.evaluate import env_for, lqr_baseline
    from segctl.rl.policy import rollout

    key = json.dumps(config.model_dump(mode="json", exclude={"seed", "trials", "eval_every", "checkpoint_every"}),
                     sort_keys=True)
    if key not in _LQR_RETURNS:
        trajectory = rollout(lqr_baseline(config), env_for(config), np.array(config.trial.start_state))
        _LQR_RETURNS[key] = trajectory.total_reward
    return _LQR_RETURNS[key]


def run_seed(spec: WorkerSpec, overrides: list[str], seed: int) -> dict[str, Any]:
    """One run of a configuration (its parent: the sweep run); its headline figures."""
    from segctl.commands import train_ac, train_sae
    from segctl.runner import Context, execute

    context = Context(Path(spec.root), spec.memory_budget)
    sweep = SweepConfig.model_validate(spec.config)
    if sweep.command == "train-sae":
        plan = train_sae.prepare(context, sweep.data, sweep.validation, None, overrides, seed, preset=spec.base)
        plan.parents = [*plan.parents, spec.sweep_run]
        run, summary = execute(plan, context)
        return {"seed": seed, "run": run.id, "host": socket.gethostname(), "train_mse": summary["train_mse"],
                "validation_mse": summary["validation_mse"], "seconds": summary["seconds"]}
    plan = train_ac.prepare(context, None, overrides, seed, encoder=spec.encoder_run, preset=spec.base)
    plan.parents = [*plan.parents, spec.sweep_run]
    run, summary = execute(plan, context)
    config = plan.config
    assert isinstance(config, TrainAcConfig)
    final = summary["final_greedy_return"]
    lqr = lqr_return(config)
    return {
        "seed": seed, "run": run.id, "host": socket.gethostname(),
        "first_balanced_trial": summary["first_balanced_trial"],
        "final_greedy_return": final,
        "return_ratio": abs(final) / abs(lqr) if final is not None and lqr else None,
        "lqr_return": lqr,
        "ms_per_trial": summary["ms_per_trial"], "trials": summary["trials"],
    }


def make_sampler(config: SweepConfig, index: int) -> Any:
    import optuna

    seed = config.seed + 7919 * index  # a fixed, distinct stream per worker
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


def next_trial(study: Any, total: int) -> Any | None:
    """A new trial, or None once `total` configurations are done or running somewhere."""
    from optuna.trial import TrialState

    counted = (TrialState.COMPLETE, TrialState.RUNNING)
    waiting = study.get_trials(deepcopy=False, states=(TrialState.WAITING,))
    if len(study.get_trials(deepcopy=False, states=counted)) >= total and not waiting:
        return None
    trial = study.ask()
    ahead = sum(1 for t in study.get_trials(deepcopy=False, states=counted) if t.number < trial.number)
    if ahead >= total:  # another worker took the last one meanwhile: this ask was one too many
        study.tell(trial, state=TrialState.PRUNED)
        return None
    trial.set_user_attr(WORKER_ATTR, f"{socket.gethostname()}:{os.getpid()}")
    return trial


def worker_main(spec: WorkerSpec) -> int:
    """The worker loop; returns the number of configurations this worker completed."""
    import optuna
    from optuna.trial import TrialState

    from segctl.commands.sweep_storage import open_storage
    from segctl.progress import show_progress

    show_progress(False)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    config = SweepConfig.model_validate(spec.config)
    study = optuna.load_study(study_name=spec.study, storage=open_storage(spec.storage),
                              sampler=make_sampler(config, spec.index))
    done = 0
    failures = 0  # in a row, while the study has completed nothing
    while (trial := next_trial(study, config.trials)) is not None:
        overrides = [*config.set, *suggest(trial, config.space)]
        trial.set_user_attr(OVERRIDES_ATTR, overrides)
        try:
            results = [run_seed(spec, overrides, seed) for seed in config.seeds]
        except RunInterrupted:
            raise  # the worker stops; the supervisor queues its configuration again
        except SegctlError as error:  # not a valid config, or e.g. a diverging learner: this configuration failed
            trial.set_user_attr("error", str(error))
            study.tell(trial, state=TrialState.FAIL)
            failures += 1
            if failures >= FAILURES_BEFORE_STOP and not study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
                raise ConfigurationsFail(str(error))
            continue
        trial.set_user_attr(SEEDS_ATTR, results)
        study.tell(trial, objective_values(results, config.objectives))
        done += 1
        failures = 0
    return done


FAILURES_BEFORE_STOP = 5
"""A worker whose first configurations all fail, with none completed anywhere, stops the sweep
(an error every point of the space shares) instead of asking for configurations forever."""
CONFIGURATIONS_FAIL = 3
"""The exit code of a worker that stopped for that reason."""


class ConfigurationsFail(SegctlError):
    """The configurations keep failing; the sweep stops."""


def failing_configurations(study: Any) -> str:
    """The sweep's message when its configurations keep failing: how many, and the last error."""
    from optuna.trial import TrialState

    failed = [t for t in study.get_trials(deepcopy=False, states=(TrialState.FAIL,)) if "error" in t.user_attrs]
    last = failed[-1].user_attrs["error"] if failed else "unknown"
    return f"{len(failed)} configurations failed and none completed; the last: {last}"


def worker_process(spec: WorkerSpec) -> None:
    """Entry of a worker process: exit 0 when the study is full, 1 when interrupted or failed."""
    import sys

    try:
        worker_main(spec)
    except ConfigurationsFail as error:
        print(f"sweep worker {os.getpid()}: configurations keep failing: {error}", file=sys.stderr)
        sys.exit(CONFIGURATIONS_FAIL)
    except (SegctlError, KeyboardInterrupt) as error:
        print(f"sweep worker {os.getpid()}: {error}", file=sys.stderr)
        sys.exit(1)
