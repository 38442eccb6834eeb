"""What the realistic plant costs a learning trial: ms per trial on the ideal and the realistic plant.

    .venv/bin/python benchmarks/plant_speed.py [--preset ac-link.toml] [--trials 200] [--repeats 5]

One process, the kernels compiled first; blocks of `trials` learning trials alternate between the
ideal plant and configs/plant-realistic.toml (drawn per trial, as the trainer draws it; the draw's
seconds are counted), `repeats` blocks each; the medians and their ratio are printed and written to
benchmarks/results/plant_speed.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: benchmarks.* from a script
from benchmarks.common import REPO  # noqa: E402

import segctl  # noqa: F401,E402  (the CPU profile before numpy's kernels are chosen)
import numpy as np  # noqa: E402
from segctl.config import TrainAcConfig, load_config, plant_file_overrides  # noqa: E402
from segctl.rl.kernel.actor_critic import ActorCritic  # noqa: E402
from segctl.rl.training import learner_settings, trial_plant  # noqa: E402


def block(learner: ActorCritic, config: TrainAcConfig, trials: int, rng: np.random.Generator) -> float:
    """ms per learning trial over `trials` trials, each on its own draw of config.plant."""
    start, steps = np.array(config.trial.start_state), learner.settings.steps
    started = time.perf_counter()
    for trial in range(trials):
        draw = trial_plant(config, "trial", trial + 1, steps)
        learner.trial(start, rng.normal(0.0, 0.7, steps + 1), float(rng.uniform(-5, 5)), True, plant_draw=draw)
    return 1000.0 * (time.perf_counter() - started) / trials


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="ac-link.toml")
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    if not (REPO / "configs" / args.preset).is_file() or args.trials < 1 or args.repeats < 1:
        parser.error(f"no preset {args.preset} in configs/, or --trials / --repeats below 1")
    configs = {"ideal": load_config(TrainAcConfig, REPO / "configs" / args.preset),
               "realistic": load_config(TrainAcConfig, REPO / "configs" / args.preset,
                                        plant_file_overrides(REPO / "configs" / "plant-realistic.toml"))}
    learners = {name: ActorCritic(learner_settings(config)) for name, config in configs.items()}
    rng = np.random.default_rng(0)
    for name in configs:  # compile, and fill the caches, outside the timings
        block(learners[name], configs[name], 2, rng)
    times: dict[str, list[float]] = {name: [] for name in configs}
    for _ in range(args.repeats):
        for name in configs:
            times[name].append(block(learners[name], configs[name], args.trials, rng))
    medians = {name: statistics.median(values) for name, values in times.items()}
    result = {"preset": args.preset, "ms_per_trial": medians, "blocks": times,
              "realistic_over_ideal": medians["realistic"] / medians["ideal"]}
    path = REPO / "benchmarks" / "results" / "plant_speed.json"
    kept = json.loads(path.read_text()) if path.exists() else {}
    kept[args.preset] = result  # one entry per preset measured
    path.write_text(json.dumps(kept, indent=2) + "\n")
    print(f"{args.preset}: ideal {medians['ideal']:.3f} ms, realistic {medians['realistic']:.3f} ms a trial "
          f"({result['realistic_over_ideal']:.2f}x)")


if __name__ == "__main__":
    main()
