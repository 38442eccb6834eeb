"""Helpers the benchmark scripts share: run the real CLI in a store, find its newest run."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def segctl(runs: Path, *args: str) -> None:
    """`segctl <args>` against the store `runs`, quietly; raises if it fails."""
    env = {**os.environ, "SEGCTL_RUNS_DIR": str(runs)}
    subprocess.run([sys.executable, "-m", "segctl.cli", *args], check=True, env=env, cwd=REPO,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def newest(runs: Path, command: str) -> Path:
    return sorted((runs / command).iterdir())[-1]
