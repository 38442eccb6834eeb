"""Figures of a sweep run: its Pareto front, each objective against each parameter, and the
hold-out learning curves of the chosen configuration with a 95 % bootstrap band over seeds.

Read from the sweep run's trials.csv and summary.json and its hold-out train-ac runs: no
Optuna, no storage needed to draw them.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from segctl.report.figures import Figure, _save  # noqa: E402
from segctl.runs import Run  # noqa: E402


def _complete_rows(run: Run) -> list[dict[str, str]]:
    path = run.artifact("trials.csv")
    if not path.is_file():
        return []
    with open(path, newline="") as handle:
        return [row for row in csv.DictReader(handle) if row["state"] == "complete"]


def _number(text: str) -> float | None:
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _front_figure(run: Run, rows: list[dict[str, str]], summary: dict[str, Any], folder: Path, prefix: str) -> Figure:
    objectives = summary["objectives"]
    front = {str(m["trial"]) for m in summary["front"]}
    fig, axis = plt.subplots(figsize=(7, 5))
    if len(objectives) >= 2:
        x_name, y_name = objectives[:2]
        for is_front, colour, label in ((False, "tab:gray", "configuration"), (True, "tab:red", "Pareto front")):
            chosen = [r for r in rows if (r["trial"] in front) == is_front]
            axis.scatter([float(r[x_name]) for r in chosen], [float(r[y_name]) for r in chosen], c=colour, s=22,
                         label=label, zorder=3 if is_front else 2)
        axis.set_xlabel(f"{x_name} (median over tuning seeds)")
        axis.set_ylabel(f"{y_name} (median over tuning seeds)")
        axis.set_yscale("log")
        caption = f"The sweep's configurations by {x_name} and {y_name} (both minimised); red: the Pareto front."
    else:
        name = objectives[0]
        values = [float(r[name]) for r in rows]
        axis.scatter([int(r["trial"]) for r in rows], values, s=18, c="tab:gray", label="configuration")
        axis.plot([int(r["trial"]) for r in rows], np.minimum.accumulate(values), c="tab:red", label="best so far")
        axis.set_xlabel("configuration (Optuna trial number)")
        axis.set_ylabel(f"{name} (median over tuning seeds)")
        caption = f"{name} of each configuration in the order tried, and the best so far."
    axis.legend(fontsize=8)
    return _save(fig, folder, f"{prefix}-front.png"), caption


def _parameter_figure(rows: list[dict[str, str]], summary: dict[str, Any], folder: Path, prefix: str) -> Figure:
    objective = summary["objectives"][0]
    parameters = [k for k in rows[0] if k not in ("trial", "state", "balanced_seeds", "seeds", "worker", "runs")
                  and k not in summary["objectives"]]
    columns = min(3, len(parameters))
    lines = math.ceil(len(parameters) / columns)
    fig, axes = plt.subplots(lines, columns, figsize=(4.2 * columns, 3.3 * lines), squeeze=False)
    values = [float(r[objective]) for r in rows]
    for axis, parameter in zip(axes.flat, parameters):
        numbers = [_number(r[parameter]) for r in rows]
        if all(n is not None for n in numbers):
            axis.scatter(numbers, values, s=14)
            positive = all(n > 0 for n in numbers)  # type: ignore[operator]
            if positive and max(numbers) / min(numbers) > 20:  # type: ignore[type-var, operator]
                axis.set_xscale("log")
        else:  # choices: one column each
            labels = sorted({r[parameter] for r in rows})
            axis.scatter([labels.index(r[parameter]) for r in rows], values, s=14)
            axis.set_xticks(range(len(labels)), [label[:12] for label in labels], rotation=30, fontsize=7)
        axis.set_xlabel(parameter, fontsize=8)
        axis.set_ylabel(objective, fontsize=8)
    for axis in list(axes.flat)[len(parameters):]:
        axis.set_visible(False)
    return _save(fig, folder, f"{prefix}-parameters.png"), f"{objective} of every configuration against each parameter."


def _band(curves: np.ndarray, seed: int = 0, resamples: int = 1000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per evaluation point: the IQM over seeds and its 95 % percentile-bootstrap band."""
    from scipy.stats import trim_mean

    rng = np.random.default_rng(seed)
    picks = rng.integers(0, curves.shape[0], size=(resamples, curves.shape[0]))
    resampled = trim_mean(curves[picks], 0.25, axis=1)  # (resamples, points)
    return trim_mean(curves, 0.25, axis=0), np.percentile(resampled, 2.5, axis=0), np.percentile(resampled, 97.5, axis=0)


def _holdout_figure(run: Run, summary: dict[str, Any], folder: Path, prefix: str) -> list[Figure]:
    chosen = summary["front"][0] if summary.get("front") else None
    if not chosen or not chosen.get("holdout"):
        return []
    store = run.path.parent.parent / "train-ac"
    curves = []
    for run_id in chosen["holdout"]["runs"]:
        records = Run(store / run_id).metrics() if (store / run_id).is_dir() else []
        greedy = [(r["trial"], r["greedy_return"]) for r in records if "greedy_return" in r]
        if greedy:
            curves.append(greedy)
    if len(curves) < 2:
        return []
    points = min(len(c) for c in curves)
    trials = np.array([t for t, _ in curves[0][:points]])
    returns = np.array([[value for _, value in c[:points]] for c in curves])
    middle, low, high = _band(returns)
    fig, axis = plt.subplots(figsize=(9, 4.5))
    axis.fill_between(trials, low, high, alpha=0.3, label="95 % bootstrap band of the IQM")
    axis.plot(trials, middle, lw=1.5, label=f"IQM over {len(curves)} hold-out seeds")
    axis.set_yscale("symlog")
    axis.set_xlabel("trial")
    axis.set_ylabel("greedy return")
    axis.legend(fontsize=8)
    caption = (f"Hold-out learning curves of the chosen configuration (trial {chosen['trial']}: "
               f"{', '.join(chosen['overrides'])[:200]}), seeds that no configuration was chosen on.")
    return [(_save(fig, folder, f"{prefix}-holdout.png"), caption)]


def sweep_figures(run: Run, folder: Path, prefix: str) -> list[Figure]:
    summary = run.summary()
    rows = _complete_rows(run)
    if not summary or not rows:
        return []
    return [_front_figure(run, rows, summary, folder, prefix), _parameter_figure(rows, summary, folder, prefix),
            *_holdout_figure(run, summary, folder, prefix)]
