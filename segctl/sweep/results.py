"""A sweep's results, read from its study alone: the front, its statistics, trials.csv."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from segctl.config import OBJECTIVES_OF, SweepConfig
from segctl.files import write_text_atomic
from segctl.stats import describe
from segctl.sweep.workers import (
    OVERRIDES_ATTR,
    SEEDS_ATTR,
    WORKER_ATTR,
    penalised,
)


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


def figures(results: list[dict[str, Any]], command: str, seed: int) -> dict[str, Any]:
    """Median, IQM and 95 % bootstrap intervals over seeds of every figure the command produces."""
    found: dict[str, Any] = {"seeds": [r["seed"] for r in results], "runs": [r["run"] for r in results]}
    if command == "train-ac":
        found["balanced_seeds"] = sum(r["first_balanced_trial"] is not None for r in results)
    for objective in OBJECTIVES_OF[command]:
        # train-ac's figures are penalised where missing (never balanced); the evaluation's only with one
        if all(objective in r and (r[objective] is not None or command == "train-ac") for r in results):
            found[objective] = describe([penalised(r, objective) for r in results], seed)
    return found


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
            "tuning": figures(trial.user_attrs[SEEDS_ATTR], config.command, config.seed),
            "holdout": figures(holdout, config.command, config.seed) if holdout else None,
        })
    return {
        "configurations": counts["complete"],
        "failed_configurations": counts["fail"],
        "objectives": list(config.objectives),
        "front": members,
        f"best_holdout_{config.objectives[0]}_median": members[0]["holdout"][config.objectives[0]]["median"]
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
                         sum(s.get("first_balanced_trial") is not None for s in seeds), len(seeds),
                         trial.user_attrs.get(WORKER_ATTR, ""), " ".join(s["run"] for s in seeds)])
    write_text_atomic(path, buffer.getvalue())
