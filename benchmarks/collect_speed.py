"""Time `collect` (20 s at 1 ms, controller and observer in the loop). Target: < 2 s.

Reports the warm simulation time (compiled code cached) and the whole CLI command.
Usage: .venv/bin/python benchmarks/collect_speed.py
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from segctl.collection import collect
from segctl.config import CollectConfig, read_toml, validate_config

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    config = validate_config(CollectConfig, read_toml(REPO / "configs" / "collect.toml"))
    collect(config)  # compile / load the numba cache
    repeats = 5
    start = time.perf_counter()
    for _ in range(repeats):
        collect(config)
    simulation = (time.perf_counter() - start) / repeats
    with tempfile.TemporaryDirectory() as runs:
        env = {**os.environ, "SEGCTL_RUNS_DIR": runs}
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "segctl.cli", "collect", "--config", str(REPO / "configs/collect.toml")],
                       check=True, env=env, capture_output=True)
        command = time.perf_counter() - start
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "segctl.cli", "--help"], check=True, capture_output=True)
    help_time = time.perf_counter() - start
    print(f"collect simulation (20 s at 1 ms, warm): {simulation * 1000:.1f} ms   target < 2000 ms")
    print(f"segctl collect, whole command:          {command * 1000:.0f} ms")
    print(f"segctl --help:                           {help_time * 1000:.0f} ms   target < 500 ms")


if __name__ == "__main__":
    main()
