"""ms per imagined 400-step trial (mbac) against a real learning trial, alternating in one process.

    .venv/bin/python benchmarks/imagined_speed.py                      # 2,880 RBFs (mlac-link-wheel's grid)
    .venv/bin/python benchmarks/imagined_speed.py --set features.counts=[30,30,30] --set features.widths=[0.035,2.5,2.5]

The model is fitted on one real trial; then rounds of `--repeats` imagined and `--repeats`
real learning trials alternate (the same learner, so both see the same weights' sizes),
and the median over rounds is reported, with the ratio. Imagined trials use a trust box
wide enough that none is cut, so each runs its 400 steps.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np

from segctl.config import TrainAcConfig, load_config
from segctl.rl.kernel.actor_critic import ActorCritic
from segctl.rl.kernel.learned_model import LearnedModel, accumulate, least_squares_weights, observed_variables, trial_rows
from segctl.rl.learners.mbac import model_grid
from segctl.rl.training import learner_settings

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", type=Path, default=REPO / "configs" / "mbac-link-wheel.toml")
    parser.add_argument("--set", action="append", default=[], dest="overrides")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    overrides = args.overrides or ["features.counts=[20,12,12]", 'features.widths="auto"']
    config = load_config(TrainAcConfig, args.config, overrides)
    settings = learner_settings(config)
    learner = ActorCritic(settings)
    rng = np.random.default_rng(0)
    start = np.array(config.trial.start_state)
    real = learner.trial(start, rng.normal(0, 1, settings.steps + 1), 0.5, True)
    grid = model_grid(config, settings.grid)
    observed = settings.observed_indices
    data = trial_rows(observed_variables(real.states, observed), real.inputs, observed == 0, grid, np.zeros(0))
    m2 = data.rows.shape[1]
    gram, cross = np.zeros((m2, m2)), np.zeros((m2, len(observed)))
    accumulate(gram, cross, data.rows, data.targets)
    model = LearnedModel(least_squares_weights(gram, cross, 1e-3), grid.record(), np.full(len(observed), -1e9),
                         np.full(len(observed), 1e9), np.zeros(0), np.zeros(0), np.zeros((0, len(observed))))
    learner.imagined_trial(model, start, np.zeros(settings.steps + 1))  # compile or load outside the timings

    imagined_ms, real_ms = [], []
    for _ in range(args.rounds):
        noises = [rng.normal(0, 0.3, settings.steps + 1) for _ in range(args.repeats)]
        started = time.perf_counter()
        for noise in noises:
            result = learner.imagined_trial(model, start, noise)
            assert result.cut_step == 0 and result.failed_step == 0
        imagined_ms.append(1000 * (time.perf_counter() - started) / args.repeats)
        started = time.perf_counter()
        for noise in noises:
            learner.trial(start, noise, None, True)
        real_ms.append(1000 * (time.perf_counter() - started) / args.repeats)
    figures = {"features": settings.grid.size, "model_columns": m2, "integrator": config.integrator,
               "imagined_ms_per_trial": statistics.median(imagined_ms), "real_ms_per_trial": statistics.median(real_ms),
               "steps": settings.steps}
    figures["real_over_imagined"] = figures["real_ms_per_trial"] / figures["imagined_ms_per_trial"]
    print(json.dumps(figures, indent=2))
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
