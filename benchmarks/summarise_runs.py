"""Learning figures of train-ac runs already in a store, for example those of `train-ac --seeds`.

    segctl train-ac --config configs/mlac-full.toml --seeds 1000-1009 --jobs 2
    .venv/bin/python benchmarks/summarise_runs.py runs --json benchmarks/results/mlac-full.json

Groups the completed runs by config (all but the seed) and prints, per group, the same figures
as benchmarks/learning.py: median, IQM and 95 % bootstrap CI of the first balanced trial (a
seed that never balanced counts as twice the budget) and of |return| / |LQR return|. Each
run's figures come from its own summary.json, so a long batch can be summarised while it runs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from segctl.config import TrainAcConfig, validate_config  # noqa: E402
from segctl.rl.policies.policy import (  # noqa: E402
    env_for,
    lqr_baseline,
    rollout,  # noqa: E402
)
from segctl.errors import SegctlError  # noqa: E402
from segctl.runs import Run, iter_run_dirs, load_run_info  # noqa: E402
from segctl.stats import describe  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("store", type=Path)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    groups: dict[str, list[Run]] = {}
    for path in iter_run_dirs(args.store, "train-ac"):
        try:
            if load_run_info(path)["status"] != "completed":
                continue
            run = Run(path)
            config = dict(run.config())
        except SegctlError as error:  # a damaged run is named and left out, as `segctl runs list` does
            print(f"{path.name}: left out ({error})", file=sys.stderr)
            continue
        config.pop("seed", None)
        groups.setdefault(json.dumps(config, sort_keys=True), []).append(run)
    if not groups:
        parser.error(f"{args.store} holds no completed train-ac runs")
    output = []
    for key, runs in groups.items():
        config = validate_config(TrainAcConfig, json.loads(key))
        lqr = rollout(lqr_baseline(config), env_for(config), np.array(config.trial.start_state)).total_reward
        results = []
        for run in runs:
            summary = run.summary() or {}
            results.append({"seed": run.info()["seed"], "run": run.id, **{k: summary.get(k) for k in (
                "first_balanced_trial", "final_greedy_return", "ms_per_trial", "trials", "learning_seconds")}})
        firsts = [r["first_balanced_trial"] for r in results]
        penalised = [f if f is not None else 2 * config.trials for f in firsts]
        ratios = [abs(r["final_greedy_return"]) / abs(lqr) for r in results]
        print(f"{len(runs)} runs, seeds {sorted(r['seed'] for r in results)}, {config.learning.algorithm}, "
              f"features {config.features.counts}")
        print(f"  balanced: {sum(f is not None for f in firsts)}/{len(firsts)}; first balanced trials {sorted(penalised)}")
        figures = {}
        for name, values in (("first balanced trial", penalised), ("|return| / |LQR return|", ratios)):
            figures[name] = describe(values, seed=0)
            f = figures[name]
            print(f"  {name}: median {f['median']:.4g}, IQM {f['iqm']:.4g}, 95 % CI of the IQM {f['iqm_ci95']}")
        output.append({"config": json.loads(key), "lqr_return": lqr, "results": results, "figures": figures})
    if args.json:
        args.json.write_text(json.dumps(output, indent=2))


if __name__ == "__main__":
    main()
