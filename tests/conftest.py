"""Shared fixtures: a temporary run store and a helper that runs the real CLI."""

from __future__ import annotations

import segctl  # noqa: F401  (first: its CPU profile must be set before numpy loads; segctl/cpu_profile.py)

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


def in_process(runs: Path, *args: object, extra_env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """`segctl <args>` in this interpreter, as `segctl.cli.main` runs it; its exit code and output."""
    import traceback

    from typer.testing import CliRunner

    from segctl.cli import app
    from segctl.errors import SegctlError

    env = {"SEGCTL_RUNS_DIR": str(runs), "COLUMNS": "200", **(extra_env or {})}
    argv = sys.argv
    sys.argv = ["segctl", *map(str, args)]  # what a run records as its command line (run.json's argv)
    try:
        result = CliRunner().invoke(app, [str(a) for a in args], env=env)
    finally:
        sys.argv = argv
    stderr, code = result.stderr, result.exit_code
    if isinstance(result.exception, SegctlError):  # main() turns these into a message and an exit code
        stderr, code = stderr + f"error: {result.exception}\n", result.exception.exit_code
    elif result.exception is not None and not isinstance(result.exception, SystemExit):
        stderr += "Traceback (in process)\n" + "".join(traceback.format_exception(result.exception))
    return subprocess.CompletedProcess(list(args), code, result.stdout, stderr)


def setup_run(runs: Path, *args: object) -> Path:
    """A run a test starts from, made by `segctl <args>` in this interpreter: a setup step needs no process
    of its own (each would spend one to three seconds importing numba, scipy or torch); it must succeed.
    The newest run of its command."""
    runs.mkdir(parents=True, exist_ok=True)
    result = in_process(runs, *args)
    assert result.returncode == 0, f"segctl {' '.join(map(str, args))} failed:\n{result.stdout}\n{result.stderr}"
    return max(run_dirs(runs, str(args[0])), key=lambda path: path.name)


@pytest.fixture
def segctl_in_process(runs_dir: Path) -> CliRunner:
    """`segctl <args>` in this interpreter (for refusals, which need no process of their own)."""

    def run(*args: str) -> subprocess.CompletedProcess:
        return in_process(runs_dir, *args)

    return run


@pytest.fixture
def refusing(request: pytest.FixtureRequest, segctl: CliRunner, runs_dir: Path) -> CliRunner:
    """`segctl <args>` for a refusal: through the real command line in a test's first parametrisation, in
    this interpreter in the others (a refusal needs no process of its own; the catalogue does the same)."""
    indices = getattr(getattr(request.node, "callspec", None), "indices", {})
    if all(index == 0 for index in indices.values()):
        return segctl
    return lambda *args, **_: in_process(runs_dir, *args)


def run_dirs(runs_dir: Path, command: str) -> list[Path]:
    folder = runs_dir / command
    return sorted(p for p in folder.iterdir() if p.is_dir()) if folder.is_dir() else []


def assert_input_error(result: subprocess.CompletedProcess, message: str) -> None:
    """Exit code 2, `message` on stderr, and no traceback: how segctl refuses bad input."""
    assert result.returncode == 2, result.stderr
    assert message in result.stderr, result.stderr
    assert "Traceback" not in result.stderr, result.stderr
