"""What keeps the realistic link + wheel preset's linear designs from 1.3x the observer LQR over 60 s: the
design's model, or how the design is scored? Each imperfection alone, in an otherwise exact simulator:

    .venv/bin/python benchmarks/research/realistic_design_diagnosis.py [exact exact+deadzone ...]   # minutes each

For each variant of configs/plant-realistic.toml (`exact`: only its 20 ms delay and differenced wheel rate;
`exact+deadzone`, `exact+spread`, `exact+counts`, `exact+noise`: one imperfection added back), the static
feedback u = sat(-k'y) of the measured y = (alpha, alpha_dot, beta_dot) is designed as mbac's linear start
designs it, by the return of a 30-s greedy trial from the thesis start (the mean over 3 draws where the
variant draws), by Nelder-Mead from two starts, on the simulator itself: a design in a perfect model of
that variant. Each design is then judged on 20 fresh realistic draws over 60 s, as `segctl evaluate
--horizon 60 --plant configs/plant-realistic.toml --plant-draws 20` does.
Results: benchmarks/results/realistic/design-diagnosis.txt.
"""

from __future__ import annotations

import sys
from pathlib import Path

import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np
from scipy.optimize import minimize

from segctl.config import EvaluateConfig, TrainAcConfig, load_config
from segctl.evaluation import evaluate_policy, evaluation_summary
from segctl.rl.policies.sysid import ObservedLqrPolicy
from segctl.segway.plant import PlantConfig
from segctl.segway.reward import observed_indices

REPO = Path(__file__).resolve().parents[2]
STARTS = ([-11.3, -1.0, -0.3], [-12.6, -1.58, -0.49])
"""A design of the preset's (tuning seed 0) and the best feedback searched on the realistic plant itself
(benchmarks/research/realistic_static_feedback.py)."""


def variants(realistic: PlantConfig) -> dict[str, PlantConfig]:
    exact = dict(noise_std=[0.0] * 4, gyro_bias=0.0, encoder_counts=[0, 0], dead_zone=0.0, parameter_spread=0.0)
    added = {"deadzone": {"dead_zone": realistic.dead_zone}, "spread": {"parameter_spread": realistic.parameter_spread},
             "counts": {"encoder_counts": realistic.encoder_counts},
             "noise": {"noise_std": realistic.noise_std, "gyro_bias": realistic.gyro_bias,
                       "encoder_counts": realistic.encoder_counts}}
    found = {"exact": realistic.model_copy(update=exact)}
    found.update({f"exact+{name}": realistic.model_copy(update={**exact, **extra}) for name, extra in added.items()})
    return found


def main() -> None:
    config = load_config(TrainAcConfig, REPO / "configs" / "mbac-link-wheel-realistic.toml")
    indices = observed_indices(config.observed)

    def policy(gains: np.ndarray) -> ObservedLqrPolicy:
        return ObservedLqrPolicy(np.asarray(gains, dtype=np.float64), indices, config.segway.max_input)

    check = EvaluateConfig(plant=config.plant, horizon=60.0, plant_draws=20, random_starts=0, seed=0)
    found = variants(config.plant)
    for name in sys.argv[1:] or list(found):
        drawn = found[name].parameter_spread > 0 or any(found[name].noise_std)
        design = EvaluateConfig(plant=found[name], horizon=30.0, plant_draws=3 if drawn else 1, random_starts=0,
                                seed=5)

        def cost(gains: np.ndarray) -> float:
            rows = evaluate_policy(design, config, policy(gains)).rows
            if not all(r["policy_held"] for r in rows):
                return 1e6
            return -float(np.mean([r["policy_return"] for r in rows]))

        best = min((minimize(cost, start, method="Nelder-Mead", options={"maxfev": 150, "xatol": 0.01, "fatol": 0.01})
                    for start in STARTS), key=lambda result: result.fun)
        summary = evaluation_summary(evaluate_policy(check, config, policy(best.x)).rows, 60.0)
        print(f"{name}: gains {np.round(best.x, 3)}; on 20 realistic draws over 60 s: median ratio "
              f"{summary['median_return_ratio']:.3f}, held {summary['policy_held_fraction']:.2f}, drift "
              f"{summary['policy_drift_wheel_rate']:.3f} rad/s", flush=True)


if __name__ == "__main__":
    main()
