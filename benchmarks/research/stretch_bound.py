"""How much of the stretch plant can any fixed controller hold? Issue 39's stretch target (held >= 90 % with
a 40 ms delay, +-30 % parameters and 5 % noise together) against what the control engineer's best answers do:

    .venv/bin/python benchmarks/research/stretch_bound.py [--search GENERATIONS]   # a minute; the search ~10 min

1. Which imperfection costs the observer LQR (segctl evaluate's reference: a Kalman filter and the delayed
   design, on the exact nominal model) its held fraction: the stretch plant, and with each part taken back.
2. An oracle: on each of the 20 draws, the observer LQR designed on that draw's own parameters (what no
   fixed policy can know), on a plant of those parameters with the stretch's delay and sensors.
3. With --search: CMA-ES over the observer LQR's design weights (log Q on alpha, alpha_dot, beta_dot and
   log P), scored by the held fraction on evaluate's draws of seed 0 (a small return term breaks ties),
   the best confirmed on the draws of seeds 1 and 2 (needs `pip install -e .[bench]`, for cmaes).
Every figure: configs/mbac-link-wheel-realistic.toml's task, 60 s from the thesis start, 20 draws.
Results: benchmarks/results/realistic/stretch-bound.txt.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np

from segctl.config import EvaluateConfig, TrainAcConfig, load_config
from segctl.evaluation import draw_seed, evaluate_policy, evaluation_summary
from segctl.rl.policies.policy import ObserverLqrPolicy, env_for
from segctl.segway.parameters import PARAMETER_ORDER, SegwayParameters

REPO = Path(__file__).resolve().parents[2]
PRESET = REPO / "configs" / "mbac-link-wheel-realistic.toml"
STRETCH = {"plant.input_delay": "0.04", "plant.parameter_spread": "0.3", "plant.noise_std": "[0.05,0.05,0.05,0.05]"}
TAKEN_BACK = {"stretch": {}, "nominal parameters": {"plant.parameter_spread": "0.0"},
              "realistic noise": {"plant.noise_std": "[0.01,0.01,0.01,0.01]"},
              "realistic delay": {"plant.input_delay": "0.02"},
              "spread alone": {"plant.input_delay": "0.02", "plant.noise_std": "[0.01,0.01,0.01,0.01]"}}


def task(changes: dict[str, str]) -> TrainAcConfig:
    settings = {**STRETCH, **changes}
    return load_config(TrainAcConfig, PRESET, [f"{name}={value}" for name, value in settings.items()])


def check(config: TrainAcConfig, seed: int = 0, draws: int = 20) -> EvaluateConfig:
    return EvaluateConfig(plant=config.plant, horizon=60.0, plant_draws=draws, random_starts=0, seed=seed)


def observer_lqr_held(config: TrainAcConfig, policy: ObserverLqrPolicy, seed: int = 0) -> tuple[float, float, float]:
    """The policy's held and fell fractions and median 60-s ratio to the nominal observer LQR."""
    summary = evaluation_summary(evaluate_policy(check(config, seed), config, policy).rows, 60.0)
    return summary["policy_held_fraction"], summary["policy_fell_fraction"], summary["median_return_ratio"]


def taken_back() -> None:
    for name, changes in TAKEN_BACK.items():
        config = task(changes)
        held, fell, _ = observer_lqr_held(config, ObserverLqrPolicy.design(config, config.plant))
        print(f"observer LQR, {name}: held {held:.2f}, fell {fell:.2f}", flush=True)


def oracle() -> None:
    config = task({})
    env = env_for(config, config.plant, 60.0)
    held = []
    for draw in range(20):
        env.reset(seed=draw_seed(check(config), draw))
        values = env.draw.segway
        known = config.model_copy(update={"segway": SegwayParameters(**{
            name: float(values[i]) for i, name in enumerate(PARAMETER_ORDER)})})
        plant = config.plant.model_copy(update={"parameter_spread": 0.0})
        one = EvaluateConfig(plant=plant, horizon=60.0, plant_draws=1, random_starts=0, seed=100 + draw)
        held.append(evaluate_policy(one, known, ObserverLqrPolicy.design(known, plant)).rows[0]["lqr_held"])
    print(f"oracle (the observer LQR of each draw's own parameters): held {np.mean(held):.2f}, "
          f"not held on draws {[d for d, h in enumerate(held) if not h]}", flush=True)


def search(generations: int) -> None:
    from cmaes import CMA

    config = task({})

    def design(log_weights: np.ndarray) -> ObserverLqrPolicy:
        weights = np.exp(log_weights)
        reward = config.reward.model_copy(update={"state_weights": list(weights[:3]), "input_weight": float(weights[3])})
        return ObserverLqrPolicy.design(config.model_copy(update={"reward": reward}), config.plant)

    optimiser = CMA(mean=np.log([3.0, 0.1, 0.1, 0.01]), sigma=1.0, seed=0, population_size=8)
    best = (-1.0, None)
    for generation in range(generations):
        scored = []
        for _ in range(optimiser.population_size):
            log_weights = optimiser.ask()
            held, _, ratio = observer_lqr_held(config, design(log_weights))
            score = held - 0.02 * min(math.log(max(ratio, 1e-3)), 5.0)
            scored.append((log_weights, -score))
            if score > best[0]:
                best = (score, log_weights)
        optimiser.tell(scored)
        print(f"generation {generation}: best held score {best[0]:.3f}", flush=True)
    confirmed = [observer_lqr_held(config, design(best[1]), seed)[0] for seed in (0, 1, 2)]
    nominal = [observer_lqr_held(config, ObserverLqrPolicy.design(config, config.plant), seed)[0] for seed in (0, 1, 2)]
    print(f"searched observer LQR (weights {np.round(np.exp(best[1]), 4).tolist()}): held {confirmed} on the draws "
          f"of seeds 0 (searched), 1, 2; the nominal observer LQR {nominal}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--search", type=int, default=0, metavar="GENERATIONS")
    args = parser.parse_args()
    taken_back()
    oracle()
    if args.search:
        search(args.search)


if __name__ == "__main__":
    sys.exit(main())
