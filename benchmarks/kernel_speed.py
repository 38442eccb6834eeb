"""Per-trial cost of the learner's kernel: a baseline commit against the working tree, alternating.

    .venv/bin/python benchmarks/kernel_speed.py --baseline c9df25e
    .venv/bin/python benchmarks/kernel_speed.py --baseline c9df25e --json benchmarks/results/kernel_speed.json

The baseline is the code of `--baseline` (checked out with `git worktree` into a temporary
folder); the candidate is this working tree. Each measurement is a fresh process that runs
one preset's learning trials with its default integrator and prints ms per trial; baseline
and candidate alternate (`--repeats` times, medians), so both see the same machine. Also
times the simulator alone (one sample of the preset's integrator in a compiled loop, median of
`--repeats`), to give its share of a trial. Run it on a quiet machine: the ratio is the figure.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: benchmarks.* from a script
from benchmarks.common import REPO  # noqa: E402

PRESETS = {"900": "ac-link.toml", "27,000": "ac-link-wheel.toml"}

MEASURE = r"""
import json, sys, time
from pathlib import Path
import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np
from segctl.config import TrainAcConfig, load_config
from segctl.rl.training import Trainer, learner_settings
preset, trials = sys.argv[1], int(sys.argv[2])
config = load_config(TrainAcConfig, Path(preset), [f"trials={trials + 5}", "eval_every=100000"])
trainer = Trainer(config, learner_settings(config))
for _ in range(5):  # compile (or load) and warm up outside the timing
    trainer.next_trial()
before = trainer.learning_seconds
for _ in range(trials):
    trainer.next_trial()
print(json.dumps({"ms_per_trial": 1000.0 * (trainer.learning_seconds - before) / trials}))
"""

SIMULATOR = r"""
import json, sys, time
from pathlib import Path
import numpy as np
from numba import njit
from segctl.config import TrainAcConfig, load_config
from segctl.rl.training import learner_settings
from segctl.segway.dynamics import INTEGRATORS, integrate
config = load_config(TrainAcConfig, Path(sys.argv[1]))
s = learner_settings(config)

@njit
def many(x, count, substeps, integrator, p):
    for i in range(count):
        x = integrate(x, 0.5 * np.sin(0.01 * i), 0.02, substeps, integrator, p)
    return x[0]

code = INTEGRATORS.index(s.integrator)
many(np.array([-0.3, 0.0, 0.5, 1.0]), 10, s.substeps, code, s.segway)
started = time.perf_counter()
many(np.array([-0.3, 0.0, 0.5, 1.0]), 200_000, s.substeps, code, s.segway)
print(json.dumps({"us_per_step": 1e6 * (time.perf_counter() - started) / 200_000, "steps": s.steps}))
"""


def measure(tree: Path, script: str, *args: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", script, *args], env=env, cwd=tree, capture_output=True, text=True,
                          check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline", required=True, help="the commit whose kernel is the baseline")
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    results: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as folder:
        baseline = Path(folder) / "baseline"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(baseline), args.baseline],
                       check=True, capture_output=True)
        try:
            trees = {"baseline": baseline, "candidate": REPO}
            for size, preset in PRESETS.items():
                times: dict[str, list[float]] = {name: [] for name in trees}
                for _ in range(args.repeats):
                    for name, tree in trees.items():
                        times[name].append(measure(tree, MEASURE, f"configs/{preset}", str(args.trials))["ms_per_trial"])
                samples = [measure(REPO, SIMULATOR, f"configs/{preset}") for _ in range(args.repeats)]
                simulator = {"us_per_step": statistics.median(x["us_per_step"] for x in samples),
                             "steps": samples[0]["steps"]}
                old, new = statistics.median(times["baseline"]), statistics.median(times["candidate"])
                share = simulator["us_per_step"] * simulator["steps"] / 1000.0 / new
                results[size] = {"baseline_ms": old, "candidate_ms": new, "ratio": old / new,
                                 "simulator_ms": simulator["us_per_step"] * simulator["steps"] / 1000.0,
                                 "simulator_share": share}
                print(f"{size:>8} RBFs ({preset}): baseline {old:6.3f} ms/trial, candidate {new:6.3f} ms/trial: "
                      f"{old / new:.2f}x; the simulator alone {results[size]['simulator_ms']:.3f} ms "
                      f"({100 * share:.0f} % of the candidate's trial)", flush=True)
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(baseline)], check=False,
                           capture_output=True)
    if args.json:
        args.json.write_text(json.dumps({"baseline": args.baseline, "trials": args.trials, "repeats": args.repeats,
                                         "results": results}, indent=2) + "\n")


if __name__ == "__main__":
    main()
