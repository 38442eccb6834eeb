"""Shared fixtures: a temporary run store and a helper that runs the real CLI."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"


@pytest.fixture
def runs_dir(tmp_path: Path) -> Path:
    path = tmp_path / "runs"
    path.mkdir()
    return path


CliRunner = Callable[..., subprocess.CompletedProcess]


@pytest.fixture
def segctl(runs_dir: Path) -> CliRunner:
    """Run `segctl <args>` as a user would, against the temporary run store."""

    def run(*args: str, timeout: float = 300, check: bool = False) -> subprocess.CompletedProcess:
        env = {**os.environ, "SEGCTL_RUNS_DIR": str(runs_dir), "COLUMNS": "200"}
        result = subprocess.run(
            [sys.executable, "-m", "segctl.cli", *map(str, args)],
            capture_output=True, text=True, env=env, timeout=timeout, cwd=REPO,
        )
        if check and result.returncode != 0:
            raise AssertionError(f"segctl {' '.join(map(str, args))} failed:\n{result.stdout}\n{result.stderr}")
        return result

    return run


def run_dirs(runs_dir: Path, command: str) -> list[Path]:
    folder = runs_dir / command
    return sorted(p for p in folder.iterdir() if p.is_dir()) if folder.is_dir() else []


def assert_input_error(result: subprocess.CompletedProcess, message: str) -> None:
    """Exit code 2, `message` on stderr, and no traceback: how segctl refuses bad input."""
    assert result.returncode == 2, result.stderr
    assert message in result.stderr, result.stderr
    assert "Traceback" not in result.stderr, result.stderr
