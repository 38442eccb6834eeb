"""The side-by-side benchmark's quick path on a tiny budget, and the committed results."""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

HAVE_SB3 = importlib.util.find_spec("stable_baselines3") is not None
EXPECTED_COLUMNS = ["task", "method", "seeds", "balanced_seeds", "trials_to_balance", "trials_to_balance_spread",
                    "steps_to_balance", "seconds_to_balance", "seconds_to_balance_spread", "final_greedy_return",
                    "return_ratio_to_lqr", "budget_trials", "wall_seconds", "ms_per_trial", "us_per_step", "peak_mb"]


def test_quick_path_on_a_tiny_budget(tmp_path: Path) -> None:
    methods = ["segctl", "segctl-mlac", "sb3-ppo"] if HAVE_SB3 else ["segctl", "segctl-mlac"]
    command = [sys.executable, "benchmarks/compare.py", "--quick", "--seeds", "1", "--tasks", "link", "--ac-trials", "10",
               "--ppo-steps", "2048", "--methods", *methods, "--out", str(tmp_path / "out"),
               "--export-runs", str(tmp_path / "runs")]
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    table = (tmp_path / "out" / "results.md").read_text()
    header = next(line for line in table.splitlines() if line.startswith("| task"))
    assert [c.strip() for c in header.strip("|").split("|")] == EXPECTED_COLUMNS
    results = json.loads((tmp_path / "out" / "results.json").read_text())
    methods_seen = {row["method"] for row in results["rows"]}
    assert {"segctl", "segctl-mlac", "lqr (reference)", "thesis (quoted)"} <= methods_seen
    assert all((tmp_path / "out" / name).read_bytes()[:4] == b"\x89PNG" for name in results["figures"])
    if not HAVE_SB3:
        pytest.skip("Stable-Baselines3 is not installed (pip install -e .[bench]): the SB3 part was skipped")
    assert "sb3-ppo" in methods_seen
    # the exported SB3 actor is evaluated by `segctl evaluate`, through the same rollout path
    exported = next((tmp_path / "runs" / "train-ac").iterdir())
    evaluation = subprocess.run([sys.executable, "-m", "segctl.cli", "--runs-dir", str(tmp_path / "runs"), "evaluate",
                                 exported.name, "--set", "random_starts=1"], cwd=REPO, capture_output=True, text=True)
    assert evaluation.returncode == 0, evaluation.stderr
    assert "lqr_return" in evaluation.stdout


def committed_results() -> list[Path]:
    return sorted((REPO / "benchmarks" / "results").glob("compare*/results.json"))


@pytest.mark.skipif(not committed_results(), reason="no committed comparison results yet")
def test_readme_quotes_the_committed_results() -> None:
    """README quotes segctl's wall-clock advantage over SAC per task, as in the committed results.

    When SAC did not balance within its budget, its whole training time is a lower bound
    and the README must say so with '>='.
    """
    readme = (REPO / "README.md").read_text()
    for path in committed_results():
        results = json.loads(path.read_text())
        rows = {(r["task"], r["method"]): r for r in results["rows"]}
        for task in {r["task"] for r in results["rows"]}:
            ours, sac = rows.get((task, "segctl")), rows.get((task, "sb3-sac"))
            if not ours or not sac or not ours.get("seconds_to_balance"):
                continue
            bound = sac.get("seconds_to_balance") is None
            sac_seconds = sac["wall_seconds"] if bound else sac["seconds_to_balance"]
            ratio = sac_seconds / ours["seconds_to_balance"]
            quoted = re.search(rf"<!-- {task}-wall-clock-ratio -->\s*(>=\s*)?([\d,.]+)x", readme)
            assert quoted, f"README does not quote the {task} wall-clock ratio"
            assert bool(quoted.group(1)) == bound
            assert float(quoted.group(2).replace(",", "")) == pytest.approx(ratio, rel=0.01)
