"""What can a link-only policy reach that remembers its own input? The best linear feedback of (alpha, alpha_dot, h).

    .venv/bin/python benchmarks/research/link_memory_feedback.py --poles 0.8 --json benchmarks/results/link_memory_feedback.json

The policy class: u = sat(-(k_1 alpha + k_2 alpha_dot + sum_i k_{2+i} h_i)) with the input
memory h_{i,k+1} = rho_i h_{i,k} + (1 - rho_i) u_k, zero at the start: what a train-ac config's
`input_memory` lets the learner observe besides the link (rl/kernel/actor_critic.py). Only the link is
measured; the memory is the controller's own. The wheel's velocity, which the link-only
reward does not weigh, can drift while the link looks balanced, so a candidate must keep
|alpha| below the balance threshold from 8 s to `--hold` seconds (default 60), or it scores
1,000 + its ratio; it is scored by |return of the first 8 s| / |LQR return| on ac-link.toml's
task. Nelder-Mead (scipy) from `--starts` random gains per pole set, in a compiled rollout of
segctl's simulator; the best of each set is then rolled out through segctl's one rollout path
(rl/policies/policy.py, the gymnasium environment) for the figure reported, and for 120 s.
With no poles this is benchmarks/research/observed_feedback.py's static linear search, held.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path

import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np
from numba import njit
from scipy.optimize import minimize

from segctl.config import TrainAcConfig, load_config
from segctl.rl.kernel.learned_model import filter_input
from segctl.rl.policies.policy import env_for, lqr_return, rollout
from segctl.segway.angles import wrap_angle
from segctl.segway.dynamics import INTEGRATORS, integrate_into, integrator_steps
from segctl.segway.reward import observed_indices, quadratic_reward, weight_matrix

REPO = Path(__file__).resolve().parents[2]


@dataclass
class MemoryFeedback:
    """u = sat(-(k' (alpha, alpha_dot, h))), h the filtered inputs: a segctl `Policy` with a memory."""

    gains: np.ndarray
    poles: np.ndarray
    u_max: float
    memory: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.memory = np.zeros(len(self.poles))

    def input(self, state: np.ndarray) -> float:
        seen = np.concatenate([[wrap_angle(state[0]), state[2]], self.memory])
        u = float(np.clip(-self.gains @ seen, -self.u_max, self.u_max))
        filter_input(self.memory, self.poles, u)
        return u


@njit(cache=True)
def scored_rollout(gains: np.ndarray, poles: np.ndarray, start: np.ndarray, plant: tuple, steps: int,
                   hold_steps: int) -> tuple[float, float]:
    """(the return of the first `steps` steps, the largest |alpha| after them, up to `hold_steps`)."""
    segway, dt, substeps, integrator, observed, q, p, u_max = plant
    x, out, stages = start.copy(), np.empty(4), np.empty((13, 4))
    memory = np.zeros(poles.shape[0])
    total, worst = 0.0, 0.0
    for k in range(hold_steps):
        alpha = (x[0] + np.pi) % (2 * np.pi) - np.pi
        value = gains[0] * alpha + gains[1] * x[2]
        for i in range(poles.shape[0]):
            value += gains[2 + i] * memory[i]
        u = min(max(-value, -u_max), u_max)
        integrate_into(x, u, dt, substeps, integrator, segway, stages, out)
        x[:] = out
        filter_input(memory, poles, u)
        if k < steps:
            total += quadratic_reward(x, u, observed, q, p)
        else:
            worst = max(worst, abs((x[0] + np.pi) % (2 * np.pi) - np.pi))
    return total, worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--poles", action="append", default=[], help="comma-separated poles of one memory (repeat)")
    parser.add_argument("--starts", type=int, default=16)
    parser.add_argument("--hold", type=float, default=60.0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    config = load_config(TrainAcConfig, REPO / "configs" / "ac-link.toml")
    dt = config.trial.sample_time
    steps, hold_steps = int(round(config.trial.duration / dt)), int(round(args.hold / dt))
    plant = (config.segway.as_array(), dt, integrator_steps(dt, config.integrator, config.max_substep),
             INTEGRATORS.index(config.integrator), observed_indices(config.observed),
             weight_matrix(config.reward.state_weights, 2), config.reward.input_weight, config.segway.max_input)
    start = np.array(config.trial.start_state)
    reference = lqr_return(config)
    env = env_for(config)
    pole_sets = [[float(v) for v in text.split(",") if v] for text in (args.poles or ["", "0.8"])]
    results = []
    for poles_list in pole_sets:
        poles = np.array(poles_list, dtype=np.float64)

        def cost(gains: np.ndarray) -> float:
            total, worst = scored_rollout(gains, poles, start, plant, steps, hold_steps)
            ratio = abs(total) / abs(reference) if np.isfinite(total) else 1e9
            return ratio if worst < config.balance.threshold else 1000.0 + ratio

        rng = np.random.default_rng(0)
        best = None
        for _ in range(args.starts):
            first = np.concatenate([[-30.0, -3.0] + rng.normal(0, 1, 2) * [30.0, 3.0], rng.normal(0, 3, len(poles))])
            found = minimize(cost, first, method="Nelder-Mead",
                             options={"maxiter": 4000, "xatol": 1e-5, "fatol": 1e-7})
            if best is None or found.fun < best.fun:
                best = found
        policy = MemoryFeedback(best.x, poles, config.segway.max_input)
        trajectory = rollout(policy, env, start)  # segctl's rollout path: the figure reported
        _, worst_120 = scored_rollout(best.x, poles, start, plant, steps, int(round(120.0 / dt)))
        row = {"poles": poles_list, "gains": best.x.tolist(),
               "return_ratio": abs(trajectory.total_reward) / abs(reference),
               "search_ratio": float(best.fun), "largest_alpha_8_to_120_s": worst_120}
        results.append(row)
        print(f"poles {poles_list}: |return| / |LQR| {row['return_ratio']:.3f} through the rollout path "
              f"(search {row['search_ratio']:.3f}), largest |alpha| from 8 to 120 s {worst_120:.3g}, "
              f"gains {np.round(best.x, 3).tolist()}", flush=True)
    if args.json:
        args.json.write_text(json.dumps({"hold_seconds": args.hold, "starts": args.starts, "lqr_return": reference,
                                         "results": results}, indent=1))


if __name__ == "__main__":
    main()
