"""What a dead-zone inverse in front of the motor gives the control engineer's own controller on the realistic plant.

    .venv/bin/python benchmarks/research/dead_zone_inverse.py     # about two minutes

The observer LQR (`segctl evaluate`'s reference on an imperfect plant: a Kalman filter and the delayed design
on the exact nominal model) on configs/mbac-link-wheel-realistic.toml's task and plant, 60 s from the thesis
start on evaluate's 20 draws of seed 0, with the inverse of rl/kernel/input_compensation.py,
command = sat(u + band tanh(u / width)), for several bands and widths; and the same LQR on the plant without
its dead zone. The plant's 0.5 V dead zone is 0.1 in the input's units (0.5 V of the motor's 25 V at
u_max = 5). Ratios are to the plain observer LQR's return on the same draws. Results:
benchmarks/results/realistic/dead-zone-inverse.txt.
"""

from __future__ import annotations

import sys
from pathlib import Path

import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np

from segctl.config import EvaluateConfig, TrainAcConfig, load_config
from segctl.evaluation import evaluate_policy, evaluation_summary
from segctl.rl.kernel.input_compensation import compensated_input
from segctl.rl.policies.policy import ObserverLqrPolicy, Policy

REPO = Path(__file__).resolve().parents[2]
PRESET = REPO / "configs" / "mbac-link-wheel-realistic.toml"
INVERSES = [(0.0, 1.0), (0.05, 0.01), (0.1, 0.01), (0.1, 0.03), (0.1, 0.1), (0.1, 0.3), (0.2, 0.1), (0.5, 0.3)]


class Inverted:
    """A policy whose command goes through the dead-zone inverse (band, width)."""

    def __init__(self, inner: ObserverLqrPolicy, band: float, width: float, u_max: float):
        self.inner, self.compensation, self.u_max = inner, np.array([band, width]), u_max

    def reset(self) -> None:
        self.inner.reset()

    def input(self, state: np.ndarray) -> float:
        return float(compensated_input(self.inner.input(state), self.compensation, self.u_max))


def figures(config: TrainAcConfig, policy: Policy) -> str:
    check = EvaluateConfig(plant=config.plant, horizon=60.0, plant_draws=20, random_starts=0, seed=0)
    summary = evaluation_summary(evaluate_policy(check, config, policy).rows, 60.0)
    return (f"held {summary['policy_held_fraction']:.2f}, 60-s return / the plain observer LQR's (median over "
            f"draws) {summary['median_return_ratio']:.3f}, wheel rate at 60 s {summary['policy_drift_wheel_rate']:.3f} "
            "rad/s (median)")


def main() -> None:
    config = load_config(TrainAcConfig, PRESET, [])
    u_max = config.segway.max_input
    for band, width in INVERSES:
        policy = Inverted(ObserverLqrPolicy.design(config, config.plant), band, width, u_max)
        label = "no inverse" if band == 0 else f"inverse band {band}, width {width}"
        print(f"observer LQR, {label}: {figures(config, policy)}", flush=True)
    plain = config.model_copy(update={"plant": config.plant.model_copy(update={"dead_zone": 0.0})})
    print(f"observer LQR, the plant without its dead zone: {figures(plain, ObserverLqrPolicy.design(plain, plain.plant))}"
          " (ratio to the LQR on that plant)", flush=True)


if __name__ == "__main__":
    sys.exit(main())
