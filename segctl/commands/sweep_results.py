"""A sweep's results, read from its study alone: the front, its statistics, trials.csv."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from segctl.commands.sweep_worker import (
    OVERRIDES_ATTR,
    SEEDS_ATTR,
    WORKER_ATTR,
    penalised,
)
from segctl.config import SweepConfig
from segctl.files import write_text_atomic
from segctl.stats import describe


def holdout_attr(number: int) -> str:
    return f"holdout_{number}"


def front(study: Any, config: SweepConfig) -> list[Any]:
    """The Pareto front (best first by the first objective); for one objective, trials best first."""
    from optuna.trial import TrialState

    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not complete:
        return []
    if len(config.objectives) == 1:
        return sorted(complete, key=lambda t: (t.values[0], t.number))
    return sorted(study.best_trials, key=lambda t: (t.values[0], t.number))


def figures(results: list[dict[str, Any]], seed: int) -> dict[str, Any]:
    """Median, IQM and 95 % bootstrap intervals of first balanced trial and return ratio over seeds."""
    return {
        "seeds": [r["seed"] for r in results],
        "runs": [r["run"] for r in results],
        "balanced_seeds": sum(r["first_balanced_trial"] is not None for r in results),
        "first_balanced_trial": describe([penalised(r, "first_balanced_trial") for r in results], seed),
        "return_ratio": describe([penalised(r, "return_ratio") for r in results], seed),
        "seconds_to_balance": describe([penalised(r, "seconds_to_balance") for r in results], seed),
    }


def sweep_summary(study: Any, config: SweepConfig) -> dict[str, Any]:
    from optuna.trial import TrialState

    counts = {state.name.lower(): len(study.get_trials(deepcopy=False, states=(state,)))
              for state in (TrialState.COMPLETE, TrialState.FAIL, TrialState.PRUNED, TrialState.RUNNING)}
    members = []
    for trial in front(study, config)[: config.front_size]:
        holdout = study.user_attrs.get(holdout_attr(trial.number))
        members.append({
            "trial": trial.number,
            "params": dict(trial.params),
            "overrides": trial.user_attrs.get(OVERRIDES_ATTR, []),
            "objectives": dict(zip(config.objectives, trial.values)),
            "tuning": figures(trial.user_attrs[SEEDS_ATTR], config.seed),
            "holdout": figures(holdout, config.seed) if holdout else None,
        })
    return {
        "configurations": counts["complete"],
        "failed_configurations": counts["fail"],
        "objectives": list(config.objectives),
        "front": members,
        "best_holdout_first_balanced_median": members[0]["holdout"]["first_balanced_trial"]["median"]
        if members and members[0]["holdout"] else None,
    }


def write_trials_csv(path: Path, study: Any, config: SweepConfig) -> None:
    """One row per configuration: its number, state, parameters, objectives and per-seed figures."""
    keys = list(config.space)
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(["trial", "state", *keys, *config.objectives, "balanced_seeds", "seeds", "worker", "runs"])
    for trial in study.get_trials(deepcopy=False):
        seeds = trial.user_attrs.get(SEEDS_ATTR, [])
        values = list(trial.values) if trial.values else [""] * len(config.objectives)
        writer.writerow([trial.number, trial.state.name.lower(), *(trial.params.get(k, "") for k in keys), *values,
                         sum(s["first_balanced_trial"] is not None for s in seeds), len(seeds),
                         trial.user_attrs.get(WORKER_ATTR, ""), " ".join(s["run"] for s in seeds)])
    write_text_atomic(path, buffer.getvalue())
