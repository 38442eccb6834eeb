"""How good can a policy of the observed variables be? The best saturated linear feedback on them.

    .venv/bin/python benchmarks/research/observed_feedback.py configs/ac-link.toml

The LQR reference of `segctl evaluate` (and of every "return ratio") is designed on the
reward's own weights but feeds back every state the dynamics need: for the link-only
task it uses beta_dot, which the link-only learner never sees. This script searches the
gains of u = sat(-k' x_observed) (Nelder-Mead from several starts, through segctl's one
rollout path) and prints the best return and its ratio to the LQR's, a bound on what a
*linear* policy of the learner's own inputs can reach from the preset's start state.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np
from scipy.optimize import minimize

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from segctl.config import TrainAcConfig, read_toml, validate_config  # noqa: E402
from segctl.rl.policies.policy import LqrPolicy, env_for, lqr_baseline, rollout  # noqa: E402  # noqa: E402
from segctl.segway.reward import observed_indices  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("preset", type=Path)
    args = parser.parse_args()
    config = validate_config(TrainAcConfig, read_toml(args.preset))
    env = env_for(config)
    start = np.array(config.trial.start_state)
    lqr = lqr_baseline(config)
    reference = rollout(lqr, env, start).total_reward
    columns = observed_indices(config.observed)

    def cost(gains: np.ndarray) -> float:
        full = np.zeros(4)
        full[columns] = gains
        return -rollout(LqrPolicy(full, config.segway.max_input), env, start).total_reward

    starts = [lqr.gain[columns]] + [lqr.gain[columns] * scale for scale in (2.0, 5.0, 15.0)]
    best = min((minimize(cost, x0, method="Nelder-Mead", options={"maxiter": 600, "xatol": 1e-3, "fatol": 1e-4})
                for x0 in starts), key=lambda result: result.fun)
    print(f"{args.preset}: observed {config.observed}")
    print(f"  LQR (feeds back {[n for n, g in zip(['alpha', 'beta', 'alpha_dot', 'beta_dot'], lqr.gain) if g]}): "
          f"return {reference:.2f}, gains {np.round(lqr.gain, 3).tolist()}")
    print(f"  the LQR's gains on the observed variables only: return {-cost(lqr.gain[columns]):.2f}")
    print(f"  best saturated linear feedback on the observed variables: return {-best.fun:.2f} "
          f"= {best.fun / -reference:.2f} x the LQR's, gains {np.round(best.x, 3).tolist()}")


if __name__ == "__main__":
    main()
