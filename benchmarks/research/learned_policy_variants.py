"""Where the learned full state's drift on the realistic plant comes from: its final policies, changed only at
evaluation, over a minute on evaluate's 20 draws.

    .venv/bin/segctl train-ac --config configs/mbac-full-realistic-linear.toml --seeds 10-12   # tuning seeds
    .venv/bin/python benchmarks/research/learned_policy_variants.py runs/                      # about ten minutes

Two variants of each train-ac run's policy in the store:
- its measured wheel rate (an encoder difference, 0.15 rad/s a count per sample) low-pass filtered,
  x+ = x + dt / (tau + dt) (y - x), before the policy reads it: is the drift the rate's noise?
- its dead-zone inverse (rl/kernel/input_compensation.py) with the learned band scaled by k and another
  width: is the drift the dead zone's limit cycle, left by a band read a little short?
Results: benchmarks/results/realistic-full/learned-policy-variants.txt.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np

from segctl.config import EvaluateConfig, TrainAcConfig, validate_config
from segctl.evaluation import evaluate_policy, evaluation_summary
from segctl.rl.policies.policy import Policy, load_policy

FILTER_SECONDS = [0.0, 0.02, 0.05, 0.1]
INVERSE_SCALES = [(1.0, None), (1.5, None), (1.5, 0.05), (2.0, 0.1)]  # (k, width; None: the learned width)
WHEEL_RATE = 3  # its index in the state (alpha, beta, alpha_dot, beta_dot)


class FilteredWheelRate:
    """A policy that reads a first-order low-pass filter of the measured wheel rate (time constant tau)."""

    def __init__(self, inner: Policy, tau: float, sample_time: float):
        self.inner, self.gain = inner, sample_time / (tau + sample_time)
        self.reset()

    def reset(self) -> None:
        self.inner.reset()
        self.rate: float | None = None

    def input(self, state: np.ndarray) -> float:
        if self.gain == 1.0:  # no filter: the policy as it is, bit for bit
            return self.inner.input(state)
        measured = np.array(state, dtype=np.float64)
        self.rate = measured[WHEEL_RATE] if self.rate is None else self.rate + self.gain * (measured[WHEEL_RATE] - self.rate)
        measured[WHEEL_RATE] = self.rate
        return self.inner.input(measured)


def figures(config: TrainAcConfig, policy: object) -> str:
    check = EvaluateConfig(plant=config.plant, horizon=60.0, plant_draws=20, random_starts=0, seed=0)
    summary = evaluation_summary(evaluate_policy(check, config, policy).rows, 60.0)  # type: ignore[arg-type]
    return (f"held {summary['policy_held_fraction']:.2f}, {summary['median_return_ratio']:.3f}x, "
            f"wheel rate {summary['policy_drift_wheel_rate']:.3f}")


def main() -> None:
    store = Path(sys.argv[1])
    for run in sorted((store / "train-ac").iterdir()):
        config = validate_config(TrainAcConfig, json.loads((run / "config.json").read_text()))
        policy = load_policy(run / "policy.npz")
        learned = policy.input_compensation.copy()
        print(f"seed {config.seed}, learned inverse band {learned[0]:.3f}, width {learned[1]:.3f}", flush=True)
        for tau in FILTER_SECONDS:
            print(f"  wheel rate filtered, tau {tau} s: {figures(config, FilteredWheelRate(policy, tau, config.trial.sample_time))}",
                  flush=True)
        for scale, width in INVERSE_SCALES:
            policy.input_compensation = np.array([learned[0] * scale, learned[1] if width is None else width])
            print(f"  inverse band x{scale}, width {policy.input_compensation[1]:.2f}: {figures(config, policy)}", flush=True)
        policy.input_compensation = learned


if __name__ == "__main__":
    main()
