"""A trained policy beside the LQR: rollouts from every start on every plant draw, judged on the true state.

From each start (the thesis start and `random_starts` seeded ones) on each plant draw (`plant`,
`plant_draws`; one ideal plant by default), over `horizon` seconds: the policy and the LQR on the
same plant, the same sensor noise and the same start. On an imperfect plant the LQR acts on what
the policy sees, through a steady-state Kalman filter (rl/policies/policy.py: ObserverLqrPolicy).
Each rollout is judged on the true state: its return (and over the training trial's length), held
(inside the balance band throughout after `hold_after` seconds, and never fallen), fell (|alpha| past pi/2) and the
drift at the end. `segctl evaluate` writes these rows; benchmarks/compare.py reads them in process.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from segctl.config import EvaluateConfig, TrainAcConfig
from segctl.rl.kernel.actor_critic import balanced
from segctl.rl.policies.policy import (
    ObserverLqrPolicy,
    Policy,
    Trajectory,
    env_for,
    lqr_baseline,
    rollout,
)
from segctl.segway.angles import wrap_angle
from segctl.segway.env import SegwayEnv


class Evaluation(NamedTuple):
    """Every rollout's row, the starts, and the first draw's trajectories (policy and LQR)."""

    rows: list[dict[str, Any]]
    starts: np.ndarray
    first_draw: dict[str, list[Trajectory]]
    horizon: float


def evaluation_starts(config: EvaluateConfig, thesis_start: list[float]) -> np.ndarray:
    """The thesis start state, then `random_starts` seeded ones with |alpha| <= max_start_angle."""
    rng = np.random.default_rng(config.seed)
    starts = [np.array(thesis_start)]
    for alpha in rng.uniform(-config.max_start_angle, config.max_start_angle, config.random_starts):
        starts.append(np.array([alpha, 0.0, 0.0, 0.0]))
    return np.array(starts)


def compare_policies(
    policies: dict[str, Policy], env: SegwayEnv, starts: np.ndarray, seed: int | None = None
) -> dict[str, list[Trajectory]]:
    """Every policy from every start, through the one rollout path (each start on the plant `seed` draws)."""
    return {name: [rollout(policy, env, start, seed) for start in starts] for name, policy in policies.items()}


def draw_seed(config: EvaluateConfig, draw: int) -> int | None:
    """The seed of plant draw `draw`: the same for every start and every policy, so all meet one plant."""
    if config.plant.ideal:
        return None
    return int(np.random.SeedSequence([config.seed, draw]).generate_state(1)[0])


def judge(trajectory: Trajectory, sample_time: float, threshold: float, hold_after: float, trial_steps: int
          ) -> dict[str, Any]:
    """A rollout on the true state: return (and over the training trial), held, fell, drift at the end."""
    alphas = np.abs(wrap_angle(trajectory.states[:, 0]))
    after = min(int(round(hold_after / sample_time)), len(alphas) - 1)
    last_second = max(1, int(round(1.0 / sample_time)))
    fell = bool(np.any(alphas > np.pi / 2))
    return {
        "return": trajectory.total_reward,
        "trial_return": float(np.sum(trajectory.rewards[:trial_steps])),
        # a link that went over and came round again is upright by its wrapped angle, but it fell
        "held": not fell and bool(np.all(alphas[after:] < threshold)),
        "fell": fell,
        "drift_wheel_rate": float(abs(np.mean(trajectory.states[-last_second:, 3]))),
        "drift_wheel_angle": float(abs(trajectory.states[-1, 1])),
    }


def evaluate_policy(config: EvaluateConfig, trained: TrainAcConfig, policy: Policy,
                    on_row: Callable[[dict[str, Any]], None] | None = None) -> Evaluation:
    """The policy of a training config and its LQR from every start on every draw; `on_row` sees each row."""
    sample_time = trained.trial.sample_time
    horizon = config.horizon if config.horizon is not None else trained.trial.duration
    env = env_for(trained, config.plant, horizon)
    lqr = lqr_baseline(trained, config.lqr_beta_weight) if config.plant.ideal else ObserverLqrPolicy.design(
        trained, config.plant, config.lqr_beta_weight)
    starts = evaluation_starts(config, trained.trial.start_state)
    trial_steps = int(round(trained.trial.duration / sample_time))
    window, threshold = trained.balance.window, trained.balance.threshold
    rows: list[dict[str, Any]] = []
    first_draw: dict[str, list[Trajectory]] = {"policy": [], "lqr": []}
    for draw in range(config.plant_draws):
        results = compare_policies({"policy": policy, "lqr": lqr}, env, starts, draw_seed(config, draw))
        for i, start in enumerate(starts):
            row: dict[str, Any] = {"draw": draw, "start_alpha": float(start[0]), "thesis_start": i == 0}
            for name, trajectories in results.items():
                trajectory = trajectories[i]
                for key, value in judge(trajectory, sample_time, threshold, config.hold_after, trial_steps).items():
                    row[f"{name}_{key}"] = value
                row[f"{name}_balanced"] = balanced(trajectory.states[:trial_steps + 1], sample_time, window, threshold)
            lqr_return = row["lqr_return"]
            row["return_ratio"] = row["policy_return"] / lqr_return if lqr_return else None
            rows.append(row)
            if on_row is not None:
                on_row(row)
        if draw == 0:
            first_draw = results
    return Evaluation(rows, starts, first_draw, horizon)


def evaluation_summary(rows: list[dict[str, Any]], horizon: float) -> dict[str, Any]:
    """summary.json: the thesis start's figures (first draw), then over every start and draw: held and fell
    fractions, the return ratio's median and worst, the drift; a sweep can optimise any of them."""
    first = rows[0]
    ratios = [r["return_ratio"] for r in rows if r["return_ratio"] is not None]
    summary: dict[str, Any] = {
        "horizon": horizon,
        "success_rate": float(np.mean([r["policy_balanced"] for r in rows])),
        "lqr_success_rate": float(np.mean([r["lqr_balanced"] for r in rows])),
        "policy_return": first["policy_return"],
        "lqr_return": first["lqr_return"],
        "return_ratio": first["return_ratio"],
        "trial_return_ratio": first["policy_trial_return"] / first["lqr_trial_return"] if first["lqr_trial_return"] else None,
        "starts": len({r["start_alpha"] for r in rows}),
        "draws": len({r["draw"] for r in rows}),
        "rollouts": len(rows),
        "median_return_ratio": float(np.median(ratios)) if ratios else None,
        "worst_return_ratio": float(np.max(ratios)) if ratios else None,
        "table": rows,
    }
    for name in ("policy", "lqr"):
        summary[f"{name}_held_fraction"] = float(np.mean([r[f"{name}_held"] for r in rows]))
        summary[f"{name}_fell_fraction"] = float(np.mean([r[f"{name}_fell"] for r in rows]))
        summary[f"{name}_drift_wheel_rate"] = float(np.median([r[f"{name}_drift_wheel_rate"] for r in rows]))
        summary[f"{name}_drift_wheel_angle"] = float(np.median([r[f"{name}_drift_wheel_angle"] for r in rows]))
    return summary
