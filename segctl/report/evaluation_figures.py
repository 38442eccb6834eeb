"""Figures of an evaluate run: the rollouts, the thesis start's whole horizon (where a policy drifts),
and how it fared over starts and plant draws beside the LQR."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from segctl.report.figures import LABELS, Figure, _save, plt
from segctl.runs import Run
from segctl.segway.angles import wrap_angle
from segctl.segway.parameters import STATE_NAMES


def _trajectory(policy: np.ndarray, lqr: np.ndarray, sample_time: float, folder: Path, prefix: str) -> Figure:
    """Every state variable from the thesis start over the whole horizon, policy and LQR on one plant."""
    fig, axes = plt.subplots(4, 1, figsize=(9, 8), sharex=True)
    time = np.arange(policy.shape[0]) * sample_time
    for column, ax in enumerate(axes):
        for states, colour, label in ((policy, "tab:blue", "learned policy"), (lqr, "tab:orange", "LQR")):
            values = wrap_angle(states[:, 0]) if column == 0 else states[:, column]
            ax.plot(time, values, color=colour, lw=1.0, label=label)
        ax.set_ylabel(LABELS[STATE_NAMES[column]], fontsize=8)
        ax.axhline(0.0, color="k", lw=0.4)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time [s]")
    caption = (f"The thesis start over the whole {time[-1]:.0f} s, on the first plant drawn: a policy that rolls away "
               "shows a wheel velocity that never returns to zero, one that parks the wheel a wheel angle off zero.")
    return _save(fig, folder, f"{prefix}-horizon.png"), caption


def _robustness(summary: dict[str, Any], folder: Path, prefix: str) -> Figure:
    """Held and fell fractions of the policy and the LQR, and the return ratio of every rollout."""
    rows = summary["table"]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.4), gridspec_kw={"width_ratios": [1, 2]})
    names = ("policy", "lqr")
    for offset, outcome, colour in ((-0.2, "held", "tab:green"), (0.2, "fell", "tab:red")):
        values = [float(np.mean([r[f"{name}_{outcome}"] for r in rows])) for name in names]
        left.bar(np.arange(2) + offset, values, 0.4, color=colour, label=outcome)
    left.set_xticks(np.arange(2), ["learned policy", "LQR"])
    left.set_ylim(0, 1.05)
    left.set_ylabel("fraction of rollouts")
    left.legend(fontsize=8)
    ratios = np.array([r["return_ratio"] if r["return_ratio"] is not None else np.nan for r in rows])
    draws = np.array([r["draw"] for r in rows])
    starts = max(1, int(summary.get("starts") or 1))
    spread = (np.arange(len(rows)) % starts) / starts * 0.5 - 0.25  # the starts of a draw side by side
    right.scatter(draws + spread, ratios, s=10, color="tab:blue", label="learned policy, each start")
    right.axhline(1.0, color="tab:orange", lw=1.0, label="LQR")
    right.set_xlabel("plant draw")
    right.set_ylabel("return / LQR's return")
    right.set_yscale("log")
    right.legend(fontsize=8)
    caption = (f"Over {summary.get('starts')} starts and {summary.get('draws')} plant draws, {summary.get('horizon')} s "
               f"each: how often each controller held the link in the balance band (after the first seconds) or fell, "
               f"and the learned policy's return against the LQR's on the same plant and measurements (median "
               f"{summary.get('median_return_ratio') or float('nan'):.3g}, worst {summary.get('worst_return_ratio') or float('nan'):.3g}).")
    return _save(fig, folder, f"{prefix}-robustness.png"), caption


def evaluate_figures(run: Run, folder: Path, prefix: str) -> list[Figure]:
    rollouts = run.artifact("rollouts.h5")
    if rollouts.exists():
        import h5py

        with h5py.File(rollouts) as handle:
            policy = handle["policy/states"][()]
            lqr = handle["lqr/states"][()]
            sample_time = float(handle.attrs.get("sample_time", 0.02))
        fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for k in range(len(policy)):
            for ax, states, colour in ((axes[0], policy, "tab:blue"), (axes[1], lqr, "tab:orange")):
                alpha = wrap_angle(states[k, :, 0])
                ax.plot(np.arange(len(alpha)) * sample_time, alpha, color=colour, lw=1.5 if k == 0 else 0.6,
                        alpha=1 if k == 0 else 0.5)
        axes[0].set_ylabel("α, learned policy [rad]")
        axes[1].set_ylabel("α, saturated LQR [rad]")
        axes[1].set_xlabel("time [s] (thick: the thesis start state)")
        figures = [(_save(fig, folder, f"{prefix}-rollouts.png"), "Link angle from every evaluated start state: the learned policy against the saturated discrete LQR.")]
        figures.append(_trajectory(policy[0], lqr[0], sample_time, folder, prefix))
        summary = run.summary() or {}
        if summary.get("table"):
            figures.append(_robustness(summary, folder, prefix))
        return figures
    codes_path = run.artifact("reconstruction.npy")
    if codes_path.exists():
        summary = run.summary() or {}
        fig, ax = plt.subplots(figsize=(7, 3.2))
        names = list(STATE_NAMES)
        probe = summary.get("probe_r2", {})
        recon = summary.get("per_variable", {})
        x = np.arange(len(names))
        for offset, values, label in (
            (-0.2, [recon.get(n, {}).get("r2") or 0.0 for n in names], "reconstruction R²"),
            (0.2, [probe.get(n, 0.0) for n in names], "probe from code R²"),
        ):
            bars = ax.bar(x + offset, np.maximum(values, -1.0), 0.4, label=label)
            for bar, value in zip(bars, values):
                if value < -1.0:  # clipped: say the real value
                    ax.annotate(f"{value:.1f}", (bar.get_x() + bar.get_width() / 2, -1.0), ha="center", va="top", fontsize=7)
        ax.set_xticks(x, [LABELS[n] for n in names])
        ax.set_ylim(-1.15, 1.05)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.legend(fontsize=8)
        caption = ("What the code keeps: R² of the reconstruction and of a probe fitted on the code alone, relative to "
                   "the evaluated data's own variance, so a variable that barely moves in it scores low for small errors "
                   "(Section 4.2).")
        return [(_save(fig, folder, f"{prefix}-code-evidence.png"), caption)]
    return []
