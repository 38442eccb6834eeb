"""The benchmark scripts refuse bad arguments as segctl's commands do: one line, exit 2, before any work."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO

CASES = [
    (["learning.py", "configs/no-such.toml"], "config file not found"),
    (["learning.py", "configs/ac-link.toml", "--seeds", "0"], "argument --seeds: 0 is below 1"),
    (["learning.py", "configs/ac-link.toml", "--jobs", "0"], "argument --jobs: 0 is below 1"),
    (["learning.py", "configs/ac-link.toml", "--set", "bogus=1"], "bogus: unknown key"),
    (["learning.py", "configs/drl-mbac.toml"], "needs --encoder <train-sae run>"),
    (["robustness.py", "--horizon", "-1", "--out", "{tmp}"], "--horizon -1.0: seconds in (0, 3600]"),
    (["sweep.py", "{tmp}"], "sweep summary"),
    (["summarise_runs.py", "{tmp}"], "holds no completed train-ac runs"),
]


@pytest.mark.parametrize(("arguments", "message"), CASES, ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_a_bad_argument_is_one_line_and_exit_2(arguments: list[str], message: str, tmp_path: Path) -> None:
    script, *rest = arguments
    result = subprocess.run([sys.executable, str(REPO / "benchmarks" / script), *[a.format(tmp=tmp_path) for a in rest]],
                            cwd=REPO, capture_output=True, text=True, timeout=120,
                            env={"PATH": "/usr/bin:/bin", "SEGCTL_RUNS_DIR": str(tmp_path / "runs")})
    assert result.returncode == 2, result.stderr[-2000:]
    assert "Traceback" not in result.stderr, result.stderr[-2000:]
    errors = [line for line in result.stderr.splitlines() if "error: " in line]
    assert len(errors) == 1 and message in result.stderr, result.stderr[-2000:]  # argparse prints its usage above
    assert not (tmp_path / "runs").exists()  # nothing trained, nothing written
