"""What a link-only linear feedback with an input memory holds on the realistic plant, and the best of that class.

    .venv/bin/python benchmarks/research/realistic_link_memory_feedback.py                  # gains of interest
    .venv/bin/python benchmarks/research/realistic_link_memory_feedback.py --search 150     # and Nelder-Mead

The class is mbac-link-memory-realistic.toml's linear designs: u = sat(-k'(alpha, alpha_dot, h)), h the input
memory (link_memory_feedback.py's MemoryFeedback, its poles the preset's `input_memory`). Each gain is rolled out
as `segctl evaluate --horizon 60 --plant configs/plant-realistic.toml --plant-draws 20 --set random_starts=0`
would (the same draws, through segctl's evaluation): the held and fallen fractions, the median 60-s return
against the observer LQR's, the draws not held. Why: the preset's designs lost the same two draws on most
hold-out seeds, so the question is whether the class or the designs' place in it is what loses them.
`--search N` runs Nelder-Mead from the first gain, N evaluations, scored by the median ratio plus 10 per draw
not held, and checks the best on a second set of 20 draws (seed 1). `--memory 0.9 0.98` widens the class to
more memories (the gains above, and a start given fewer gains, get a zero for each added one; Nelder-Mead's
first simplex barely moves a zero, so give the search a start with every gain). `--plant 'noise_std=[0, 0, 0, 0]'`
takes one imperfection away (the LQR's returns too), to see which one the class pays for; `--link-filter c`
has the feedback read the link angle through the complementary filter of `link_angle_filter`; `--gains JSON`
rolls out those gains in place of the built-in ones. Results:
benchmarks/results/realistic/link-memory-class-probe.txt.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np
from scipy.optimize import minimize

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))  # the repository root: benchmarks.* from a script
from benchmarks.research.link_memory_feedback import MemoryFeedback  # noqa: E402
from segctl.config import EvaluateConfig, TrainAcConfig, load_config  # noqa: E402
from segctl.evaluation import draw_seed, evaluate_policy, judge  # noqa: E402
from segctl.rl.kernel.link_filter import filtered_link_angle  # noqa: E402
from segctl.rl.policies.policy import ObserverLqrPolicy, env_for, rollout  # noqa: E402
from segctl.segway.angles import wrap_angle  # noqa: E402
GAINS = ([-7.09, -0.38, -0.97], [-7.56, -0.26, -0.95], [-11.34, -0.71, -1.31],
         [-9.0, -0.4, -0.97], [-9.0, -0.4, -1.05], [-7.0, -0.4, -1.05])
"""Hold-out seeds 9102's, 9103's and 9100's designs (benchmarks/results/realistic/link-memory-holdout-9100.txt),
then a stiffer link gain with each memory gain, and the softer one with the stiffer memory gain."""


@dataclass
class FilteredMemoryFeedback(MemoryFeedback):
    """MemoryFeedback reading the link angle through the complementary filter of `link_angle_filter`
    (rl/kernel/link_filter.py, a_0 = alpha_0), as an RbfPolicy with that setting does."""

    weight: float = 0.9  # c
    sample_time: float = 0.02
    link_angle: float | None = field(init=False, default=None)  # a, None before the first measurement

    def reset(self) -> None:
        super().reset()
        self.link_angle = None

    def input(self, state: np.ndarray) -> float:
        measured = wrap_angle(state[0])
        self.link_angle = measured if self.link_angle is None else filtered_link_angle(
            self.link_angle, measured, state[2], self.weight, self.sample_time)
        return super().input(np.array([self.link_angle, state[1], state[2], state[3]]))


def draws(config: TrainAcConfig, draws_seed: int) -> EvaluateConfig:
    """`segctl evaluate --horizon 60 --plant-draws 20 --set random_starts=0`'s evaluation, on draws `draws_seed`."""
    return EvaluateConfig(plant=config.plant, horizon=60.0, plant_draws=20, random_starts=0, seed=draws_seed)


def lqr_returns(config: TrainAcConfig, draws_seed: int) -> np.ndarray:
    """The observer LQR's 60-s return on each draw: the same for every gain, so rolled out once per set of draws."""
    rows = evaluate_policy(draws(config, draws_seed), config, ObserverLqrPolicy.design(config, config.plant)).rows
    return np.array([r["lqr_return"] for r in rows])


def minute(config: TrainAcConfig, gain: np.ndarray, draws_seed: int, reference: np.ndarray
           ) -> dict[str, float | list[int]]:
    """The 60-s figures of one gain on 20 draws from the thesis start, judged as `segctl evaluate` judges;
    `reference` the LQR's returns on the same draws."""
    evaluation = draws(config, draws_seed)
    policy = (FilteredMemoryFeedback(np.asarray(gain, dtype=np.float64), np.asarray(config.input_memory),
                                     config.segway.max_input, weight=config.link_angle_filter,
                                     sample_time=config.trial.sample_time)
              if config.link_angle_filter else
              MemoryFeedback(np.asarray(gain, dtype=np.float64), np.asarray(config.input_memory), config.segway.max_input))
    env, start = env_for(config, config.plant, evaluation.horizon), np.array(config.trial.start_state)
    trial_steps = int(round(config.trial.duration / config.trial.sample_time))
    rows = [judge(rollout(policy, env, start, draw_seed(evaluation, draw)), config.trial.sample_time,
                  config.balance.threshold, evaluation.hold_after, trial_steps) for draw in range(evaluation.plant_draws)]
    ratios = np.array([r["return"] for r in rows]) / reference
    return {"held": float(np.mean([r["held"] for r in rows])),
            "fell": float(np.mean([r["fell"] for r in rows])),
            "ratio": float(np.median(ratios)),
            "wheel_rate": float(np.median([r["drift_wheel_rate"] for r in rows])),
            "not_held": [draw for draw, r in enumerate(rows) if not r["held"]]}


def show(label: str, figures: dict[str, float | list[int]]) -> None:
    print(f"{label}: held {figures['held']:.2f}, fell {figures['fell']:.2f}, median ratio {figures['ratio']:.3f}, "
          f"wheel {figures['wheel_rate']:.2f} rad/s, draws not held {figures['not_held']}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--search", type=int, default=0, help="Nelder-Mead evaluations from the first gain (0: none)")
    parser.add_argument("--start", type=float, nargs="+", default=[-9.0, -0.4, -1.0],
                        help="the search's first gains (zeros added for memories it leaves out)")
    parser.add_argument("--memory", type=float, nargs="+", help="the memories' poles (default the preset's)")
    parser.add_argument("--plant", action="append", default=[], metavar="KEY=JSON",
                        help="one of the plant's imperfections changed, e.g. 'noise_std=[0, 0, 0, 0]' (repeatable)")
    parser.add_argument("--gains", type=json.loads, action="append", metavar="JSON",
                        help="a gain to roll out in place of the built-in ones, e.g. '[-16.8, -0.75, -1.89]' (repeatable)")
    parser.add_argument("--link-filter", type=float, default=0.0,
                        help="c of the complementary filter the feedback reads the link angle through (0: none)")
    args = parser.parse_args()
    config = load_config(TrainAcConfig, REPO / "configs" / "mbac-link-memory-realistic.toml")
    if args.memory:
        config = config.model_copy(update={"input_memory": args.memory})
    for setting in args.plant:
        key, _, value = setting.partition("=")
        plant = type(config.plant).model_validate({**config.plant.model_dump(), key: json.loads(value)})  # checked
        config = config.model_copy(update={"plant": plant})
    if args.link_filter:
        config = config.model_copy(update={"link_angle_filter": args.link_filter})
    added = len(config.input_memory) - 1
    searched_on = lqr_returns(config, 0)
    for gain in args.gains or GAINS:
        show(f"gains {gain}", minute(config, np.array(gain + [0.0] * added), 0, searched_on))
    if args.search:
        def score(gain: np.ndarray) -> float:
            figures = minute(config, gain, 0, searched_on)
            return figures["ratio"] + 10.0 * len(figures["not_held"])

        start = args.start + [0.0] * (2 + len(config.input_memory) - len(args.start))
        best = minimize(score, np.array(start), method="Nelder-Mead",
                        options={"maxfev": args.search, "xatol": 1e-3, "fatol": 1e-3})
        show(f"searched {np.round(best.x, 3).tolist()}, the draws searched on", minute(config, best.x, 0, searched_on))
        show("  the same on 20 other draws (seed 1)", minute(config, best.x, 1, lqr_returns(config, 1)))


if __name__ == "__main__":
    main()
