"""`segctl runs list` over 5,000 fabricated runs (issue 8 target: under 2 s).

    .venv/bin/python benchmarks/runs_list.py [--runs 5000]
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

from segctl.runs import RUN_FORMAT


def fabricate(root: Path, count: int) -> None:
    commands = ("collect", "train-sae", "train-ac", "evaluate")
    for i in range(count):
        command = commands[i % len(commands)]
        path = root / command / f"20261201T{i // 3600 % 24:02d}{i // 60 % 60:02d}{i % 60:02d}.{i % 1000:03d}-{i:06x}"
        path.mkdir(parents=True)
        status = "completed" if i % 10 else "failed"
        (path / "run.json").write_text(json.dumps({"format": RUN_FORMAT, "id": path.name, "command": command, "status": status,
                                                   "started": "2026-12-01T00:00:00.000Z", "host": "elsewhere", "pid": 1}))
        (path / "config.json").write_text("{}")
        (path / "summary.json").write_text(json.dumps({"tracking_rms": 0.1, "first_balanced_trial": 50,
                                                       "validation_mse": 0.01, "success_rate": 1.0}))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=5000)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        fabricate(root, args.runs)
        env = {**os.environ, "SEGCTL_RUNS_DIR": str(root)}
        timings = []
        for _ in range(3):
            started = time.perf_counter()
            subprocess.run([sys.executable, "-m", "segctl.cli", "runs", "list", "--limit", "0"], env=env, check=True,
                           stdout=subprocess.DEVNULL)
            timings.append(time.perf_counter() - started)
    print(f"segctl runs list over {args.runs} runs: best {min(timings):.2f} s, worst {max(timings):.2f} s (target < 2 s)")


if __name__ == "__main__":
    main()
