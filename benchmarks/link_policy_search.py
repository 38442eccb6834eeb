"""How good can a link-only policy be? CMA-ES over a nonlinear static feedback of (alpha, alpha_dot).

    .venv/bin/python benchmarks/link_policy_search.py --restarts 3 --generations 1500

The policy class: u = sat(sum_ij w_ij phi_ij(alpha, alpha_dot)), segctl's own normalised,
tapered RBF actor on a 9 x 9 grid over alpha in [-0.8, 0.8] rad and alpha_dot in [-4, 4] rad/s
(the state held in the grid outside it): 81 weights, a smooth nonlinear static feedback of the
two observed variables only. Each candidate is scored by one greedy trial of ac-link.toml's task
(thesis start, 8 s, the link-only reward) in segctl's compiled kernel; CMA-ES (the `cmaes`
package) minimises |return| / |LQR return|. Several restarts with different seeds, each from
the zero policy; the best ratio of each is printed and, with --json, written with its weights.
The LQR reference feeds back beta_dot, which this class cannot see: a ratio below 1.5 shows
that a link-only policy can come within 1.5x of it.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from segctl.config import TrainAcConfig, load_config
from segctl.rl.actor_critic import ActorCritic
from segctl.rl.policy import lqr_return
from segctl.rl.training import learner_settings

REPO = Path(__file__).resolve().parents[1]
GRID = ["features.counts=[9,9]", "features.ranges=[[-0.8,0.8],[-4.0,4.0]]", 'features.widths="auto"',
        "features.active=5"]


def main() -> None:
    from cmaes import CMA

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--restarts", type=int, default=3)
    parser.add_argument("--generations", type=int, default=1500)
    parser.add_argument("--sigma", type=float, default=1.0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    config = load_config(TrainAcConfig, REPO / "configs" / "ac-link.toml", GRID)
    learner = ActorCritic(learner_settings(config))
    start = np.array(config.trial.start_state)
    reference = lqr_return(config)

    def ratio(weights: np.ndarray) -> float:
        learner.actor[:] = weights
        result = learner.greedy_trial(start)
        return abs(result.total_reward) / abs(reference) if not result.failed_step else float("inf")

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
        results.append({"restart": restart, "best_ratio": best, "seconds": time.perf_counter() - started,
                        "weights": best_weights.tolist()})
        print(f"restart {restart}: best |return| / |LQR| {best:.3f} ({results[-1]['seconds']:.0f} s)", flush=True)
    ratios = sorted(r["best_ratio"] for r in results)
    print(f"LQR return {reference:.3f}; best of {len(ratios)} restarts {ratios[0]:.3f}, all {[round(r, 3) for r in ratios]}")
    if args.json:
        args.json.write_text(json.dumps({"grid": GRID, "generations": args.generations, "sigma": args.sigma,
                                         "lqr_return": reference, "restarts": results}, indent=1))


if __name__ == "__main__":
    main()
