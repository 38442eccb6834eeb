"""The seconds a user waits before a preset's first trial: from an empty numba cache, and from a warm one.

    .venv/bin/python benchmarks/startup.py [--presets mbac-link-wheel.toml ...] [--json benchmarks/results/startup.json]

For each preset, in fresh processes: `segctl train-ac --config <preset> --set trials=1` with an empty
NUMBA_CACHE_DIR (what a fresh clone without `python -m segctl.warm` waits: every kernel compiled), then
the same command again on that cache (what every later command waits). Reported: the whole command's
wall seconds, and the seconds from the command's start to the first trial (the process's own clock,
read when the trainer is built; every kernel the first trial needs is compiled by then). Also the
warm-up itself (`python -m segctl.warm`, which scripts/setup.sh runs) from an empty cache.
Targets (issue 35): at most 20 s of compilation before the first trial, at most 3 s with a warm cache.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: benchmarks.* from a script
from benchmarks.common import REPO  # noqa: E402

PRESETS = ("ac-link.toml", "mlac-link-wheel.toml", "mbac-link-wheel.toml", "mbac-full.toml", "mbac-link-memory.toml")

TO_FIRST_TRIAL = r"""
import time, sys
started = time.perf_counter()
import segctl
from pathlib import Path
from segctl.config import TrainAcConfig, load_config
from segctl.rl.training import Trainer, learner_settings
config = load_config(TrainAcConfig, Path(sys.argv[1]), ["trials=1"])
trainer = Trainer(config, learner_settings(config))
built = time.perf_counter()
trainer.next_trial()  # mbac's work between trials compiles its own kernels here
print(built - started, time.perf_counter() - started)
"""


def timed(command: list[str], cache: Path, runs: Path) -> tuple[float, str]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "SEGCTL_RUNS_DIR": str(runs)}
    started = time.perf_counter()
    result = subprocess.run(command, env=env, cwd=REPO, capture_output=True, text=True, check=True)
    return time.perf_counter() - started, result.stdout


def measure(preset: str, root: Path) -> dict[str, float]:
    cache, runs = root / f"cache-{preset}", root / "runs"
    row: dict[str, float] = {}
    for label in ("empty", "warm"):  # the first call fills the cache the second loads
        _, out = timed([sys.executable, "-c", TO_FIRST_TRIAL, str(REPO / "configs" / preset)], cache, runs)
        to_built, to_after_trial = (float(v) for v in out.split())
        row[f"{label}_to_first_trial"] = to_built
        row[f"{label}_through_first_trial"] = to_after_trial
    wall, _ = timed([sys.executable, "-m", "segctl.cli", "train-ac", "--config", str(REPO / "configs" / preset),
                     "--set", "trials=1"], cache, runs)
    row["warm_command"] = wall
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=list(PRESETS))
    parser.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "startup.json")
    args = parser.parse_args()
    missing = [p for p in args.presets if not (REPO / "configs" / p).is_file()]
    if missing:
        parser.error(f"no preset {', '.join(missing)} in configs/")
    results: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(scratch)
        wall, _ = timed([sys.executable, "-m", "segctl.warm"], root / "cache-warm-up", root / "runs")
        results["warm_up_from_empty"] = wall
        for preset in args.presets:
            results[preset] = measure(preset, root)
            print(preset, json.dumps(results[preset]), flush=True)
    results["cpu"] = subprocess.run([sys.executable, "-c", "import segctl, numpy, numba, json; "
                                     "from segctl import cpu_profile; print(json.dumps(cpu_profile.current()))"],
                                    capture_output=True, text=True, cwd=REPO).stdout.strip()
    args.json.write_text(json.dumps(results, indent=2) + "\n")
    print(f"warm-up from an empty cache: {results['warm_up_from_empty']:.1f} s; written {args.json}")


if __name__ == "__main__":
    main()
