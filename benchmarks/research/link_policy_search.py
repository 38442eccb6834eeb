"""How good can a link-only policy be? CMA-ES over a nonlinear static feedback of (alpha, alpha_dot).

    .venv/bin/python benchmarks/research/link_policy_search.py --restarts 3 --generations 1500

The policy class: u = sat(sum_ij w_ij phi_ij(alpha, alpha_dot)), segctl's own normalised,
tapered RBF actor on a 9 x 9 grid over alpha in [-0.8, 0.8] rad and alpha_dot in [-4, 4] rad/s
(the state held in the grid outside it): 81 weights, a smooth nonlinear static feedback of the
two observed variables only. Each candidate is scored by one greedy trial of ac-link.toml's task
(thesis start, the link-only reward) in segctl's compiled kernel; CMA-ES (the `cmaes` package)
minimises |return| / |LQR return| of the trial's first 8 s. Several restarts with different
seeds, each from the zero policy; the best ratio of each is printed and, with --json, written
with its weights. The LQR reference feeds back beta_dot, which this class cannot see.

The trial runs `--hold` seconds (default 60) and a candidate must keep |alpha| below the
balance threshold from 8 s to the end, or it scores 1,000 + its ratio: the wheel's velocity,
which a link-only policy does not see, can drift while the link looks balanced, and a policy
tuned on 8 s alone can fall later (with --hold 8, the search of issue 23, the best such
policy, 1.17x, falls between 16 and 30 s). Each restart's best is also rolled out for 120 s.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np

from segctl.config import TrainAcConfig, load_config
from segctl.rl.kernel.actor_critic import ActorCritic
from segctl.rl.policies.policy import lqr_return
from segctl.rl.training import learner_settings
from segctl.segway.angles import wrap_angle

REPO = Path(__file__).resolve().parents[2]
GRID = ["features.counts=[9,9]", "features.ranges=[[-0.8,0.8],[-4.0,4.0]]", 'features.widths="auto"',
        "features.active=5"]


def main() -> None:
    from cmaes import CMA

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--restarts", type=int, default=3)
    parser.add_argument("--generations", type=int, default=1500)
    parser.add_argument("--sigma", type=float, default=1.0)
    parser.add_argument("--hold", type=float, default=60.0, help="seconds the policy must keep balancing")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    config = load_config(TrainAcConfig, REPO / "configs" / "ac-link.toml", GRID)
    steps = int(round(config.trial.duration / config.trial.sample_time))
    threshold = config.balance.threshold
    held = load_config(TrainAcConfig, REPO / "configs" / "ac-link.toml", GRID + [f"trial.duration={args.hold}"])
    learner = ActorCritic(learner_settings(held))
    start = np.array(config.trial.start_state)
    reference = lqr_return(config)

    def rollout_of(weights: np.ndarray, learner: ActorCritic = learner) -> tuple[float, float]:
        """(|return of the first 8 s| / |LQR|, the largest |alpha| after 8 s)."""
        learner.actor[:] = weights
        result = learner.greedy_trial(start)
        if result.failed_step:
            return float("inf"), float("inf")
        after = np.abs(wrap_angle(result.states[steps + 1:, 0]))
        return abs(result.rewards[:steps].sum()) / abs(reference), float(after.max()) if after.size else 0.0

    def ratio(weights: np.ndarray) -> float:
        first, worst = rollout_of(weights)
        return first if worst < threshold else 1000.0 + first

    long_run = ActorCritic(learner_settings(load_config(TrainAcConfig, REPO / "configs" / "ac-link.toml",
                                                        GRID + ["trial.duration=120.0"])))

    results = []
    for restart in range(args.restarts):
        started = time.perf_counter()
        optimiser = CMA(mean=np.zeros(learner.actor.size), sigma=args.sigma, seed=restart)
        best, best_weights = float("inf"), np.zeros(learner.actor.size)
        for _ in range(args.generations):
            scored = []
            for _ in range(optimiser.population_size):
                candidate = optimiser.ask()
                scored.append((candidate, ratio(candidate)))
            optimiser.tell(scored)
            generation_best = min(scored, key=lambda pair: pair[1])
            if generation_best[1] < best:
                best, best_weights = generation_best[1], generation_best[0].copy()
        _, worst_120 = rollout_of(best_weights, long_run)
        results.append({"restart": restart, "best_ratio": best, "seconds": time.perf_counter() - started,
                        "largest_alpha_8_to_120_s": worst_120, "weights": best_weights.tolist()})
        print(f"restart {restart}: best |return| / |LQR| {best:.3f}, largest |alpha| from 8 to 120 s "
              f"{worst_120:.3g} ({results[-1]['seconds']:.0f} s)", flush=True)
    ratios = sorted(r["best_ratio"] for r in results)
    print(f"LQR return {reference:.3f}; best of {len(ratios)} restarts {ratios[0]:.3f}, all {[round(float(r), 3) for r in ratios]}")
    if args.json:
        args.json.write_text(json.dumps({"grid": GRID, "generations": args.generations, "sigma": args.sigma,
                                         "hold_seconds": args.hold, "lqr_return": reference, "restarts": results},
                                        indent=1))


if __name__ == "__main__":
    main()
