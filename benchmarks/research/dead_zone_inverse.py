"""What a dead-zone inverse and integral action on the wheel give the control engineer's own controller on the
realistic plant.

    .venv/bin/python benchmarks/research/dead_zone_inverse.py     # about three minutes
    .venv/bin/python benchmarks/research/dead_zone_inverse.py configs/mbac-full-realistic.toml   # the full state

The observer LQR (`segctl evaluate`'s reference on an imperfect plant: a Kalman filter and the delayed design
on the exact nominal model) on configs/mbac-link-wheel-realistic.toml's task and plant, 60 s from the thesis
start on evaluate's 20 draws of seed 0, with the inverse of rl/kernel/input_compensation.py,
command = sat(u + band tanh(u / width)), for several bands and widths; and the same LQR on the plant without
its dead zone. The plant's 0.5 V dead zone is 0.1 in the input's units (0.5 V of the motor's 25 V at
u_max = 5). Then the same LQR designed with integral action on the wheel (its state widened by s, the
measured wheel rates summed, weight q on the wheel's angle dt s: rl/kernel/wheel_integral.py's loop), with
and without the inverse, and on the plant without its dead zone. Ratios are to the plain observer LQR's
return on the same draws. Results: benchmarks/results/realistic/dead-zone-inverse.txt. With another preset
(its task and plant) as the argument, the same rows; on the full state (beta observed: the wheel's angle is
fed back already) without the integral's.
"""

from __future__ import annotations

import sys
from pathlib import Path

import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np

from segctl.config import EvaluateConfig, TrainAcConfig, load_config
from segctl.evaluation import evaluate_policy, evaluation_summary
from segctl.rl.kernel.input_compensation import compensated_input
from segctl.rl.policies.policy import ObserverLqrPolicy, Policy, with_wrapped_link_angle
from segctl.segway.control import delayed_lqr

REPO = Path(__file__).resolve().parents[2]
PRESET = REPO / "configs" / "mbac-link-wheel-realistic.toml"
INVERSES = [(0.0, 1.0), (0.05, 0.01), (0.1, 0.01), (0.1, 0.03), (0.1, 0.1), (0.1, 0.3), (0.2, 0.1), (0.5, 0.3)]
WHEEL_WEIGHTS = [0.001, 0.01, 0.1]  # q on the wheel's angle in the integral's design


class Inverted:
    """A policy whose command goes through the dead-zone inverse (band, width)."""

    def __init__(self, inner: ObserverLqrPolicy, band: float, width: float, u_max: float):
        self.inner, self.compensation, self.u_max = inner, np.array([band, width]), u_max

    def reset(self) -> None:
        self.inner.reset()

    def input(self, state: np.ndarray) -> float:
        return float(compensated_input(self.inner.input(state), self.compensation, self.u_max))


class IntegralLqr:
    """The observer LQR's filter, the LQR designed on [x, s, the inputs on their way] with s+ = s + beta_dot
    (the measured wheel rate; q on the wheel's angle dt s), then the inverse (band, width) if band > 0."""

    def __init__(self, config: TrainAcConfig, wheel_weight: float, band: float = 0.0, width: float = 0.01):
        self.observer = ObserverLqrPolicy.design(config, config.plant)
        n, kept = len(self.observer.kept), self.observer.kept
        self.sample_time = config.trial.sample_time
        a = np.zeros((n + 1, n + 1))
        a[:n, :n], a[n, n], a[n, int(np.where(kept == 3)[0][0])] = self.observer.ad, 1.0, 1.0
        q = np.zeros((n + 1, n + 1))
        q[:n, :n] = np.diag(config.reward.state_weights)  # kept is the observed variables here
        q[n, n] = wheel_weight * self.sample_time ** 2
        self.gain = delayed_lqr(a, np.concatenate([self.observer.bd, [0.0]]), q, config.reward.input_weight,
                                self.observer.delay)
        self.compensation, self.u_max = np.array([band, width]), config.segway.max_input
        self.reset()

    def reset(self) -> None:
        self.observer.reset()
        self.wheel_sum = 0.0

    def input(self, state: np.ndarray) -> float:
        o = self.observer  # its filter step, with the widened gain (ObserverLqrPolicy.input's order)
        y = with_wrapped_link_angle(state)[o.kept[o.measured]]
        if not o.started:
            prior = np.zeros(len(o.kept))
            prior[o.measured] = y
            o.started = True
        else:
            prior = o.estimate
        o.estimate = prior + o.filter_gain @ (y - prior[o.measured])
        u = float(np.clip(-self.gain @ np.concatenate([o.estimate, [self.wheel_sum], o.pending]), -o.u_max, o.u_max))
        self.wheel_sum += float(state[3])
        applied = u if o.delay == 0 else o.pending[-1]
        if o.delay:
            o.pending = np.concatenate([[u], o.pending[:-1]])
        o.estimate = o.ad @ o.estimate + o.bd * applied
        return float(compensated_input(u, self.compensation, self.u_max))


def figures(config: TrainAcConfig, policy: Policy) -> str:
    check = EvaluateConfig(plant=config.plant, horizon=60.0, plant_draws=20, random_starts=0, seed=0)
    summary = evaluation_summary(evaluate_policy(check, config, policy).rows, 60.0)
    return (f"held {summary['policy_held_fraction']:.2f}, 60-s return / the plain observer LQR's (median over "
            f"draws) {summary['median_return_ratio']:.3f}, wheel rate at 60 s {summary['policy_drift_wheel_rate']:.3f} "
            "rad/s (median)")


def main() -> None:
    config = load_config(TrainAcConfig, Path(sys.argv[1]) if len(sys.argv) > 1 else PRESET, [])
    u_max = config.segway.max_input
    for band, width in INVERSES:
        policy = Inverted(ObserverLqrPolicy.design(config, config.plant), band, width, u_max)
        label = "no inverse" if band == 0 else f"inverse band {band}, width {width}"
        print(f"observer LQR, {label}: {figures(config, policy)}", flush=True)
    plain = config.model_copy(update={"plant": config.plant.model_copy(update={"dead_zone": 0.0})})
    print(f"observer LQR, the plant without its dead zone: {figures(plain, ObserverLqrPolicy.design(plain, plain.plant))}"
          " (ratio to the LQR on that plant)", flush=True)
    for weight in WHEEL_WEIGHTS if "beta" not in config.observed else []:
        print(f"observer LQR with integral action (q = {weight}), no inverse: {figures(config, IntegralLqr(config, weight))}",
              flush=True)
        print(f"observer LQR with integral action (q = {weight}), inverse band 0.1, width 0.01: "
              f"{figures(config, IntegralLqr(config, weight, 0.1))}", flush=True)
        print(f"observer LQR with integral action (q = {weight}), the plant without its dead zone: "
              f"{figures(plain, IntegralLqr(plain, weight))} (ratio to the LQR on that plant)", flush=True)


if __name__ == "__main__":
    sys.exit(main())
