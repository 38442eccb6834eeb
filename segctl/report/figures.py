"""The thesis's kinds of figures, drawn for any run (matplotlib, Agg backend).

Each function takes a run and a folder, writes PNG files and returns (file name,
caption) pairs; captions name the thesis figure each one corresponds to.
"""

from __future__ import annotations

import io
import json
import statistics
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
import numpy as np  # noqa: E402

from segctl.files import write_bytes_atomic  # noqa: E402
from segctl.rl.learners import learner_colour  # noqa: E402
from segctl.runs import Run  # noqa: E402
from segctl.segway.angles import wrap_angle  # noqa: E402
from segctl.segway.parameters import STATE_NAMES, STATE_UNITS  # noqa: E402

Figure = tuple[str, str]
LABELS = {"alpha": "link angle α", "beta": "wheel angle β", "alpha_dot": "link velocity α̇", "beta_dot": "wheel velocity β̇"}


def _save(fig: plt.Figure, folder: Path, name: str) -> str:
    fig.tight_layout()
    buffer = io.BytesIO()
    try:
        fig.savefig(buffer, format="png", dpi=90)
    finally:
        plt.close(fig)
    write_bytes_atomic(folder / name, buffer.getvalue())  # a full disk fails here, as an OSError
    return name


def _state_axes(rows: int = 4, title: str = "") -> tuple[plt.Figure, np.ndarray]:
    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.0 * rows), sharex=True)
    if title:
        fig.suptitle(title)
    return fig, np.atleast_1d(axes)


def collect_figures(run: Run, folder: Path, prefix: str) -> list[Figure]:
    from segctl.data import read_data

    data = read_data(run.artifact("data.h5"))
    first = data.episode == data.episode[0]
    t = data.time[first]
    figures = []
    fig, axes = _state_axes(title=f"collect {run.id}: states (episode {data.episode[0]})")
    for j, name in enumerate(STATE_NAMES):
        axes[j].plot(t, data.state[first, j], label="state")
        axes[j].plot(t, data.state_estimate[first, j], "--", label="observer estimate", alpha=0.8)
        if name == "beta":
            axes[j].plot(t, data.reference[first], ":", color="k", label="reference")
        axes[j].set_ylabel(f"{LABELS[name]}\n[{STATE_UNITS[j]}]")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    figures.append((_save(fig, folder, f"{prefix}-states.png"),
                    "States, observer estimates and the wheel reference over time (thesis Figures 4.1 to 4.3 in spirit)."))
    fig, axes = _state_axes(2)
    axes[0].plot(t, data.input[first])
    axes[0].set_ylabel("input u")
    error = data.state_estimate[first] - data.state[first]
    for j, name in enumerate(STATE_NAMES):
        axes[1].plot(t, np.abs(error[:, j]) + 1e-16, label=LABELS[name])
    axes[1].set_yscale("log")
    axes[1].set_ylabel("|estimate - state|")
    axes[1].legend(fontsize=8)
    axes[1].set_xlabel("time [s]")
    figures.append((_save(fig, folder, f"{prefix}-input-observer.png"),
                    "Controller input and the observer's estimation error per state variable."))
    return figures


def learning_curve_figure(runs: list[Run], folder: Path, prefix: str) -> Figure:
    """Sum of rewards and mean |TD error| per trial, greedy evaluations marked (Figures 3.4, 3.8, 5.4, 5.7)."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for run in runs:
        records = run.metrics()
        trials = [r["trial"] for r in records]
        label = run.id if len(runs) > 1 else "learning trials"
        axes[0].plot(trials, [r["return"] for r in records], lw=0.8, alpha=0.7, label=label)
        greedy = [(r["trial"], r["greedy_return"], r["greedy_balanced"]) for r in records if "greedy_return" in r]
        if greedy:
            g_trials, g_returns, g_balanced = zip(*greedy)
            colours = ["tab:green" if b else "tab:red" for b in g_balanced]
            axes[0].scatter(g_trials, g_returns, c=colours, s=14, zorder=3)
        axes[1].plot(trials, [r["mean_abs_td"] for r in records], lw=0.8, label=label)
    axes[0].set_ylabel("sum of rewards")
    axes[0].set_yscale("symlog")
    axes[0].legend(fontsize=8, title="dots: greedy evaluation (green balanced, red fell)", title_fontsize=8)
    axes[1].set_ylabel("mean |TD error|")
    axes[1].set_yscale("log")
    axes[1].set_xlabel("trial")
    name = _save(fig, folder, f"{prefix}-learning.png")
    return name, "Sum of rewards and mean |TD error| per trial; dots are greedy evaluations (thesis Figures 3.4, 3.8, 5.4, 5.7)."


def run_algorithm(run: Run) -> str:
    return str(run.config().get("learning", {}).get("algorithm", "ac"))


def algorithm_curve_figure(runs: list[Run], folder: Path, prefix: str) -> Figure:
    """Greedy return per trial, one line per run, coloured by learning.algorithm: the learners side by side."""
    fig, ax = plt.subplots(figsize=(9, 4.5))
    labelled: set[str] = set()
    for run in runs:
        algorithm = run_algorithm(run)
        greedy = [(r["trial"], r["greedy_return"]) for r in run.metrics() if "greedy_return" in r]
        if not greedy:
            continue
        trials, returns = zip(*greedy)
        first = (run.summary() or {}).get("first_balanced_trial")
        costs = [max(-r, 1e-3) for r in returns]  # returns are negative: their magnitude reads on a log axis
        ax.plot(trials, costs, lw=1.2, alpha=0.8, color=learner_colour(algorithm),
                label=algorithm if algorithm not in labelled else None)
        if first is not None:
            ax.axvline(first, color=learner_colour(algorithm), ls=":", lw=0.8)
        labelled.add(algorithm)
    ax.set_yscale("log")
    ax.set_xscale("log")
    ax.set_xlabel("trial (log)")
    ax.set_ylabel("- greedy return (cost, log; lower is better)")
    ax.legend(title="learning.algorithm (dotted: first balanced trial)", fontsize=8, title_fontsize=8)
    name = _save(fig, folder, f"{prefix}-algorithms.png")
    return name, "Greedy return during learning, one line per run, coloured by learning.algorithm; dotted lines mark each run's first balanced trial."


def median_curve_figure(runs: list[Run], folder: Path, prefix: str) -> Figure:
    """Greedy return across seeds sharing a config: median and the spread (min to max)."""
    series = []
    for run in runs:
        greedy = {r["trial"]: r["greedy_return"] for r in run.metrics() if "greedy_return" in r}
        series.append(greedy)
    common = sorted(set.intersection(*(set(s) for s in series)))
    values = np.array([[s[t] for t in common] for s in series])
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.fill_between(common, values.min(axis=0), values.max(axis=0), alpha=0.3, label="min to max")
    ax.plot(common, np.median(values, axis=0), lw=2, label=f"median over {len(runs)} seeds")
    ax.set_yscale("symlog")
    ax.set_xlabel("trial")
    ax.set_ylabel("greedy return")
    ax.legend()
    name = _save(fig, folder, f"{prefix}-median.png")
    return name, f"Greedy return, median and spread over {len(runs)} runs that share a config."


def _policy_maps(run: Run, folder: Path, prefix: str) -> list[Figure]:
    from segctl.rl.policies.policy import load_policy

    policy = load_policy(run.artifact("policy.npz"))
    alphas = np.linspace(-np.pi, np.pi, 81)
    alpha_dots = np.linspace(-25, 25, 81)
    states = np.zeros((len(alpha_dots), len(alphas), 4))
    states[..., 0], states[..., 2] = np.meshgrid(alphas, alpha_dots)
    observations = policy.observations(states.reshape(-1, 4))  # with an input memory: at rest, h = 0
    critic = np.array([policy.value_for(o) for o in observations]).reshape(states.shape[:2])
    actor = np.array([policy.input_for(o) for o in observations]).reshape(states.shape[:2])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, values, title in ((axes[0], critic, "critic V(x)"), (axes[1], actor, "actor π(x)")):
        image = ax.pcolormesh(alphas, alpha_dots, values, shading="auto", cmap="viridis")
        fig.colorbar(image, ax=ax)
        ax.set_xlabel("α [rad]")
        ax.set_ylabel("α̇ [rad/s]")
        ax.set_title(title)
    slice_note = "" if set(policy.observed) <= {"alpha", "alpha_dot"} and not policy.encoder.enabled else " (β = β̇ = 0)"
    if len(policy.input_memory):
        slice_note += " (input memory h = 0)"
    figures = [(_save(fig, folder, f"{prefix}-maps.png"),
                f"Critic and actor over link angle and velocity{slice_note} (thesis Figure 3.3).")]
    grid = policy.grid
    fig, axes = plt.subplots(1, grid.dimensions, figsize=(4 * grid.dimensions, 3))
    for d, ax in enumerate(np.atleast_1d(axes)):
        xs = np.linspace(grid.lows[d], grid.highs[d], 400)
        centres = grid.centres(d)
        variance = grid.widths[d]
        raw = np.exp(-((xs[:, None] - centres[None, :]) ** 2) / (2 * variance))
        ax.plot(xs, raw / raw.sum(axis=1, keepdims=True), lw=0.8)
        seen = grid.dimensions - len(policy.input_memory)
        if d >= seen:
            name = f"input memory (ρ = {policy.input_memory[d - seen]:g})"
        elif policy.encoder.enabled:
            name = f"code {d + 1}"
        else:
            name = LABELS.get(policy.observed[d], policy.observed[d])
        ax.set_title(f"{name}: {len(centres)} centres, B = {variance:.3g}", fontsize=9)
    figures.append((_save(fig, folder, f"{prefix}-rbfs.png"),
                    "The normalised RBFs along each dimension of the grid (thesis Figures 3.2, 3.7, 5.1 to 5.3)."))
    return figures


def _final_trial(run: Run, folder: Path, prefix: str) -> list[Figure]:
    path = run.artifact("final_greedy.npz")
    if not path.exists():
        return []
    with np.load(path, allow_pickle=False) as data:
        states = data["states"]
    dt = json.loads((run.path / "config.json").read_text())["trial"]["sample_time"]
    t = np.arange(len(states)) * dt
    fig, axes = _state_axes(title="final greedy trial")
    for j, name in enumerate(STATE_NAMES):
        values = wrap_angle(states[:, j]) if name == "alpha" else states[:, j]
        axes[j].plot(t, values)
        axes[j].set_ylabel(f"{LABELS[name]}\n[{STATE_UNITS[j]}]")
    axes[-1].set_xlabel("time [s]")
    return [(_save(fig, folder, f"{prefix}-final-trial.png"),
             "Link and wheel angles and velocities in the final greedy trial (thesis Figures 3.5, 3.6, 3.9, 3.10, 5.5).")]


def _imagination(run: Run, folder: Path, prefix: str) -> list[Figure]:
    """A learner with a learned model (mbac): its one-step error on each new real trial, imagined against real returns."""
    records = [r for r in run.metrics() if r.get("imagined_return") is not None]
    if not records:
        return []
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    errors = [(r["trial"], r["model_error"]) for r in records if r.get("model_error") is not None]
    if errors:
        axes[0].plot(*zip(*errors), marker=".", lw=1.0)
    axes[0].set_yscale("log")
    axes[0].set_ylabel("one-step error (RMS)\non the new real trial")
    trials = [r["trial"] for r in records]
    axes[1].plot(trials, [max(-r["return"], 1e-3) for r in records], marker=".", lw=1.0, label="real trial (exploring)")
    axes[1].plot(trials, [max(-r["imagined_return"], 1e-3) for r in records], marker=".", lw=1.0,
                 label="imagined trials after it (mean)")
    greedy = [(r["trial"], max(-r["greedy_return"], 1e-3)) for r in records if "greedy_return" in r]
    if greedy:
        axes[1].plot(*zip(*greedy), marker="o", ls=":", lw=1.0, label="greedy evaluation (real)")
    axes[1].set_yscale("log")
    axes[1].set_ylabel("|sum of rewards|")
    axes[1].set_xlabel("real trial")
    axes[1].xaxis.set_major_locator(MaxNLocator(integer=True))  # trials are whole numbers
    axes[1].legend(fontsize=8)
    name = _save(fig, folder, f"{prefix}-imagination.png")
    return [(name, "The learned model: its one-step prediction error on each real trial before it was fitted on it, "
                   "and the returns of the imagined trials that followed against the real ones (imagined trials "
                   "are cut where the model leaves its data, so their sums cover fewer steps).")]


def train_ac_figures(run: Run, folder: Path, prefix: str) -> list[Figure]:
    figures = [learning_curve_figure([run], folder, prefix)] + _imagination(run, folder, prefix)
    if run.artifact("policy.npz").exists():
        figures += _policy_maps(run, folder, prefix)
    return figures + _final_trial(run, folder, prefix)


def _reconstruction(states: np.ndarray, reconstruction: np.ndarray, title: str, folder: Path, name: str) -> str:
    fig, axes = _state_axes(title=title)
    t = np.arange(len(states))
    for j, variable in enumerate(STATE_NAMES):
        axes[j].plot(t, states[:, j], label="data")
        axes[j].plot(t, reconstruction[:, j], "--", label="reconstruction")
        axes[j].set_ylabel(f"{LABELS[variable]}\n[{STATE_UNITS[j]}]")
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("sample")
    return _save(fig, folder, name)


def train_sae_figures(run: Run, folder: Path, prefix: str) -> list[Figure]:
    records = run.metrics()
    fig, ax = plt.subplots(figsize=(9, 3.5))
    offset = 0
    for phase in dict.fromkeys(r["phase"] for r in records):
        losses = [r["loss"] for r in records if r["phase"] == phase]
        ax.plot(range(offset + 1, offset + len(losses) + 1), losses, label=phase)
        offset += len(losses)
    ax.set_yscale("log")
    ax.set_xlabel("iteration (all phases in order)")
    ax.set_ylabel("cost (Eq. 2.2.30)")
    ax.legend(fontsize=8)
    figures = [(_save(fig, folder, f"{prefix}-loss.png"), "Loss per iteration and phase (thesis Figure 4.4).")]
    if not run.artifact("model.pt").exists():
        return figures
    from segctl.config import SaeConfig
    from segctl.data import training_states
    from segctl.sae.model import load_model

    model, description = load_model(run.path)
    path = description.get("training_data")
    if path and Path(path).is_file():
        all_states = training_states(Path(path), SaeConfig.model_validate(run.config()).max_samples)
        states = all_states[:20000]
        figures.append((_reconstruction(states, model.reconstruct(states), "training data", folder, f"{prefix}-train-reconstruction.png"),
                        "Training data against its reconstruction, per state variable (thesis Figures 4.5 to 4.8)."))
        codes = model.encode(states)
        fig, axes = _state_axes(codes.shape[1], "the code over the training data")
        for j in range(codes.shape[1]):
            axes[j].plot(codes[:, j])
            axes[j].set_ylabel(f"code {j + 1}")
        axes[-1].set_xlabel("sample")
        figures.append((_save(fig, folder, f"{prefix}-codes.png"), "The code (mapped variables) over time (thesis Figures 4.9 to 4.11)."))
        validation = description.get("validation_data")
        if validation and Path(validation).is_file():
            figures.append(_validation_alpha(model, all_states, training_states(Path(validation), None), folder, prefix))
    return figures


def _validation_alpha(model: Any, train_states: np.ndarray, states: np.ndarray, folder: Path, prefix: str) -> Figure:
    """The validation data's link angle (the chirp's, Section 4.2), reconstructed by the code and by PCA-3."""
    from segctl.sae.metrics import Pca

    pca = Pca.fit(train_states)
    ours, linear = model.reconstruct(states)[:, 0], pca.reconstruct(states)[:, 0]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    t = np.arange(len(states))
    top.plot(t, states[:, 0], color="black", lw=1.2, label="data")
    top.plot(t, ours, "--", color="tab:blue", label="the code")
    top.plot(t, linear, ":", color="tab:orange", label="PCA-3 (fitted on the training data)")
    top.set_ylabel(f"{LABELS['alpha']}\n[rad]")
    top.legend(fontsize=8)
    bottom.plot(t, ours - states[:, 0], color="tab:blue", label="the code")
    bottom.plot(t, linear - states[:, 0], color="tab:orange", label="PCA-3")
    bottom.set_ylabel("error [rad]")
    bottom.set_xlabel("sample")
    bottom.legend(fontsize=8)
    fig.suptitle("validation data: the link angle where it is small")
    return (_save(fig, folder, f"{prefix}-validation-alpha.png"),
            "The validation data's link angle against its reconstruction by the code and by PCA-3, and their errors "
            "(the small angles the thesis's code lost, Section 4.2).")


def same_config_groups(runs: list[Run]) -> list[list[Run]]:
    """train-ac runs whose configs differ only in the seed, in groups of two or more."""
    groups: dict[str, list[Run]] = {}
    for run in runs:
        config = dict(run.config())
        config.pop("seed", None)
        groups.setdefault(json.dumps(config, sort_keys=True), []).append(run)
    return [g for g in groups.values() if len(g) > 1]


def summary_statistic(values: list[Any]) -> str:
    numbers = [v for v in values if isinstance(v, (int, float))]
    return f"{statistics.median(numbers):.4g}" if numbers else "–"
