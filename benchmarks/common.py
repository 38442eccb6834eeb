"""Helpers the benchmark scripts share: run the real CLI in a store, find its newest run, and refuse
bad arguments the way segctl does (one line on stderr, exit 2) before any work starts."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

REPO = Path(__file__).resolve().parents[1]


def segctl(runs: Path, *args: str) -> None:
    """`segctl <args>` against the store `runs`, quietly; raises if it fails."""
    env = {**os.environ, "SEGCTL_RUNS_DIR": str(runs)}
    subprocess.run([sys.executable, "-m", "segctl.cli", *args], check=True, env=env, cwd=REPO,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def newest(runs: Path, command: str) -> Path:
    return sorted((runs / command).iterdir())[-1]


def refuse(message: str) -> NoReturn:
    """Stop a script as segctl stops a command on bad input: one line on stderr, exit 2."""
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def at_least(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer no smaller than `minimum` (argparse then exits 2 with the message)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value} is below {minimum}")
        return value

    return parse


def seed_range(text: str) -> list[int]:
    """An argparse type: 'A-B' (inclusive) or 'A', non-empty, seeds segctl accepts."""
    first, _, last = text.partition("-")
    try:
        seeds = list(range(int(first), int(last or first) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a seed range like 1000-1009") from None
    if not seeds or seeds[0] < 0 or seeds[-1] > 2**32 - 1:
        raise argparse.ArgumentTypeError(f"{text!r}: seeds must run from low to high within 0 to 2^32 - 1")
    return seeds


def check_train_ac(preset: str | Path, overrides: list[str], encoder: str | None = None, seed: int = 0) -> None:
    """Every check `segctl train-ac` makes before a run exists (a missing preset, a bad `--set`, a code
    preset without its encoder, the memory budget), or `refuse` with its message."""
    from segctl.errors import SegctlError
    from segctl.jobs.train_ac import prepare
    from segctl.memory import memory_budget
    from segctl.runner import Context
    from segctl.runs import runs_root

    try:
        prepare(Context(runs_root(), memory_budget()), Path(preset), list(overrides), seed, encoder=encoder)
    except SegctlError as error:
        refuse(f"{preset}: {error}")


def damaged(path: Path, line: int, problem: str) -> NoReturn:
    """A results file a script cannot read, named with where and what (exit 2)."""
    refuse(f"{path}, line {line}: {problem} (a damaged results file: repair or remove that line)")
