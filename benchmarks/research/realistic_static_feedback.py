"""The best saturated static linear feedback u = sat(-k'y) of the measured y = (alpha, alpha_dot, beta_dot) on
the realistic plant, searched on the simulator itself: what mbac's linear start (the same class, designed in
its learned model) could reach there at best, against the 60-s target of 1.3x the observer LQR's return.

    .venv/bin/python benchmarks/research/realistic_static_feedback.py     # about 10 minutes

Nelder-Mead from three starts, each candidate scored by the median 60-s return ratio over 4 draws of
configs/plant-realistic.toml from the thesis start (a candidate that does not hold on every draw scores
1e3), the best then checked on 20 fresh draws as `segctl evaluate --horizon 60 --plant-draws 20` does.
Results: benchmarks/results/realistic/tuning-seeds-10-19.txt (the last lines).
"""

from __future__ import annotations

from pathlib import Path

import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np
from scipy.optimize import minimize

from segctl.config import EvaluateConfig, TrainAcConfig, load_config
from segctl.evaluation import evaluate_policy, evaluation_summary
from segctl.rl.policies.sysid import ObservedLqrPolicy
from segctl.segway.reward import observed_indices

REPO = Path(__file__).resolve().parents[2]
STARTS = ([-12.7, -1.6, -0.46], [-20.0, -2.5, -0.8], [-9.0, -1.2, -0.3])
"""Gains near the linear start's designs on the tuning seeds, and one stiffer and one softer."""


def minute_ratio(config: TrainAcConfig, gain: np.ndarray, evaluation: EvaluateConfig) -> tuple[float, dict]:
    policy = ObservedLqrPolicy(np.asarray(gain, dtype=np.float64), observed_indices(config.observed),
                               config.segway.max_input)
    summary = evaluation_summary(evaluate_policy(evaluation, config, policy).rows, 60.0)
    return (summary["median_return_ratio"] if summary["policy_held_fraction"] == 1.0 else 1e3), summary


def main() -> None:
    config = load_config(TrainAcConfig, REPO / "configs" / "mbac-link-wheel-realistic.toml")
    search = EvaluateConfig(plant=config.plant, horizon=60.0, plant_draws=4, random_starts=0, seed=7)
    check = EvaluateConfig(plant=config.plant, horizon=60.0, plant_draws=20, random_starts=0, seed=0)
    best = None
    for start in STARTS:
        result = minimize(lambda gain: minute_ratio(config, gain, search)[0], start, method="Nelder-Mead",
                          options={"maxfev": 60, "xatol": 0.05, "fatol": 0.002})
        print("start", start, "->", np.round(result.x, 3), round(result.fun, 4), flush=True)
        if best is None or result.fun < best.fun:
            best = result
    _, summary = minute_ratio(config, best.x, check)
    print("best gains", np.round(best.x, 3), "on 20 fresh draws: median ratio", round(summary["median_return_ratio"], 4),
          "held", summary["policy_held_fraction"], "drift", round(summary["policy_drift_wheel_rate"], 3))


if __name__ == "__main__":
    main()
