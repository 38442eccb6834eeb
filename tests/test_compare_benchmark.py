"""The side-by-side benchmark: its quick path on a tiny budget, resuming, and the committed results."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from conftest import REPO

sys.path.insert(0, str(REPO))

EXPECTED_COLUMNS = ["task", "method", "seeds", "balanced_seeds", "trials_to_balance", "trials_to_balance_spread",
                    "steps_to_balance", "seconds_to_balance", "seconds_to_balance_spread", "final_greedy_return",
                    "return_ratio_to_lqr", "best_return_ratio", "budget_trials", "wall_seconds", "cpu_seconds",
                    "ms_per_trial", "us_per_step", "peak_mb", "held_60s", "fell_60s", "return_ratio_60s", "drift_60s"]


def compare(out: Path, *args: str) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "benchmarks/compare.py", "--quick", "--seeds", "1", "--out", str(out), *args]
    return subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=600)


def test_quick_path_on_a_tiny_budget_then_resume(tmp_path: Path) -> None:
    out = tmp_path / "out"
    methods = ["segctl", "segctl-mlac", "sysid-lqr", "sb3-sac", "sb3-ppo"]  # PPO: its rollout spans trials
    result = compare(out, "--tasks", "link-wheel", "--ac-trials", "3", "--peer-trials", "2", "--methods", *methods,
                     "--export-runs", str(tmp_path / "runs"))
    assert result.returncode == 0, result.stderr
    assert "0 of 5 jobs already" in result.stdout
    table = (out / "results.md").read_text()
    header = next(line for line in table.splitlines() if line.startswith("| task"))
    assert [c.strip() for c in header.strip("|").split("|")] == EXPECTED_COLUMNS
    results = json.loads((out / "results.json").read_text())
    rows = {row["method"]: row for row in results["rows"]}
    assert set(methods) | {"lqr (reference)", "thesis (quoted)"} <= set(rows)
    # the control engineer's recipe balances link + wheel from its first identification trial on
    assert rows["sysid-lqr"]["trials_to_balance"] == 1
    assert rows["sysid-lqr"]["return_ratio_to_lqr"] < 1.2
    # the best greedy evaluation of a run is at least as good as the one where it stopped
    assert all(row["best_return_ratio"] <= row["return_ratio_to_lqr"] for name, row in rows.items() if name in methods)
    assert rows["sysid-lqr"]["best_return_ratio"] == pytest.approx(max(  # returns are negative
        e[2] for run in results["runs"] if run["method"] == "sysid-lqr" for e in run["evaluations"]) / rows[
        "lqr (reference)"]["final_greedy_return"])
    assert all((out / name).read_bytes()[:4] == b"\x89PNG" for name in results["figures"])
    # every method is evaluated after every trial: PPO's one rollout of 2,048 steps is 5 trials
    ppo = next(run for run in results["runs"] if run["method"] == "sb3-ppo")
    assert [e[0] for e in ppo["evaluations"]] == [1, 2, 3, 4, 5]
    # the exported SB3 actors are evaluated by `segctl evaluate`, through the same rollout path
    exported = sorted((tmp_path / "runs" / "train-ac").iterdir())
    assert len(exported) == 2
    evaluation = subprocess.run([sys.executable, "-m", "segctl.cli", "--runs-dir", str(tmp_path / "runs"), "evaluate",
                                 exported[0].name, "--set", "random_starts=1"], cwd=REPO, capture_output=True, text=True)
    assert evaluation.returncode == 0, evaluation.stderr
    assert "lqr_return" in evaluation.stdout
    # started again (as after a kill), the finished jobs are not rerun
    again = compare(out, "--tasks", "link-wheel", "--ac-trials", "3", "--peer-trials", "2", "--methods", *methods)
    assert again.returncode == 0, again.stderr
    assert "5 of 5 jobs already" in again.stdout and "running 0" in again.stdout
    assert json.loads((out / "results.json").read_text())["rows"] == results["rows"]


def test_a_killed_peer_run_continues_from_its_checkpoint(tmp_path: Path) -> None:
    """SAC saved after each trial, then continued for one more: the earlier evaluations are kept (the
    checkpoint is SB3's model and replay buffer, the same for every peer; SAC is the cheapest to run)."""
    from benchmarks.compare import make_peer_env, task_config
    from benchmarks.peers import Checkpoints, run_peer
    from segctl.rl.policies.policy import env_for

    config = task_config("link").model_copy(update={"seed": 0})
    folder = tmp_path / "checkpoints"
    first, _ = run_peer("sb3-sac", config, lambda: make_peer_env("link"), env_for(config), 0, 1, 0, folder,
                        checkpoint_seconds=0.0)
    saved = Checkpoints(folder).latest()
    assert saved is not None and saved[1]["timesteps"] == 400
    assert not first["resumed"] and len(first["evaluations"]) == 1
    second, model = run_peer("sb3-sac", config, lambda: make_peer_env("link"), env_for(config), 0, 2, 0, folder,
                             checkpoint_seconds=1e9)
    assert second["resumed"]
    assert model.num_timesteps == 800
    assert [e[0] for e in second["evaluations"]] == [1, 2]
    assert second["evaluations"][0] == pytest.approx(first["evaluations"][0])
    assert second["wall_seconds"] > first["wall_seconds"]


def committed_results() -> list[Path]:
    return sorted((REPO / "benchmarks" / "results").glob("compare*/results.json"))


@pytest.mark.skipif(not committed_results(), reason="no committed comparison results yet")
def test_the_peers_page_quotes_the_committed_results() -> None:
    """docs/peers.md quotes, per task, the methods with the fewest trials to balance and their figure, as committed."""
    readme = (REPO / "docs" / "peers.md").read_text()
    for path in committed_results():
        results = json.loads(path.read_text())
        for task in dict.fromkeys(r["task"] for r in results["rows"]):
            measured = [r for r in results["rows"] if r["task"] == task and r.get("trials_to_balance") is not None
                        and r.get("seeds")]
            if not measured:
                continue
            fewest = min(r["trials_to_balance"] for r in measured)
            quoted = re.search(rf"<!-- {task}-fewest-trials -->\s*((?:`[\w-]+`(?: and )?)+), median ([\d.]+) trials?",
                               readme)
            assert quoted, f"docs/peers.md does not say which method balances {task} in the fewest trials"
            named = set(re.findall(r"`([\w-]+)`", quoted.group(1)))  # every method tied for the fewest
            assert named == {r["method"] for r in measured if r["trials_to_balance"] == fewest}
            assert float(quoted.group(2)) == pytest.approx(fewest)


def test_a_preset_of_some_tasks_runs_only_on_those() -> None:
    """segctl-mbac-memory has a link-only preset: no job on the other tasks, every seed on link."""
    import argparse

    from benchmarks.compare import SCALES, plan_jobs

    args = argparse.Namespace(tasks=["link", "link-wheel", "full"], ac_trials=None, peer_trials=None, export_runs=None,
                              stop_after=10, out=Path("out"))
    jobs = plan_jobs(args, ["segctl-mbac-memory", "segctl-mbac"], SCALES["quick"], 2)
    memory = [(job.task, job.seed) for job in jobs if job.method == "segctl-mbac-memory"]
    assert memory == [("link", 0), ("link", 1)]
    assert sum(job.method == "segctl-mbac" for job in jobs) == 6
    preset = tomllib.loads((REPO / "configs" / "mbac-link-memory.toml").read_text())
    assert next(job for job in jobs if job.method == "segctl-mbac-memory").budget == preset["trials"]


def test_a_plateau_compares_the_best_return_early_and_late() -> None:
    from benchmarks.compare_plateaus import plateau

    assert plateau([-100.0, -40.0, -60.0, -50.0, -45.0, -42.0, -80.0, -35.0]) == (40.0, 35.0)  # still improving
    assert plateau([-100.0, -20.0, -90.0, -50.0]) == (20.0, 50.0)  # stopped: its last quarter is worse
    with pytest.raises(ValueError, match="at least 2 evaluations to split, got 1"):
        plateau([-5.0])


@pytest.mark.learning  # the LQR holding on these draws is a control outcome
def test_a_realistic_task_learns_on_its_plant_and_is_judged_over_a_minute(monkeypatch: pytest.MonkeyPatch) -> None:
    """A '-realistic' task is the thesis task on configs/plant-realistic.toml's plant, mbac's realistic preset
    where one was tuned; its final policy is judged on fresh draws (a shorter evaluation here), and the same
    job gives the same numbers: every trial's and evaluation's draw is seeded."""
    import benchmarks.compare as compare
    from segctl.segway.plant import PlantConfig

    realistic = compare.task_config("link-wheel-realistic", method="sysid-lqr")
    assert realistic.plant == PlantConfig.model_validate(tomllib.loads(
        (REPO / "configs" / "plant-realistic.toml").read_text())["plant"])
    assert realistic.observed == compare.task_config("link-wheel").observed
    assert compare.task_config("link-wheel-realistic", method="segctl-mbac").learner["model_delay"] == 1
    monkeypatch.setattr(compare, "EVALUATION", {"horizon": 10.0, "plant_draws": 2, "random_starts": 0})
    job = compare.Job("sysid-lqr", "link-wheel-realistic", 0, 2, 0, None, None)
    first, second = compare.run_job(job)[3], compare.run_job(job)[3]
    assert [e[:3] for e in first["evaluations"]] == [e[:3] for e in second["evaluations"]]
    assert first["minute"] == second["minute"] and set(first["minute"]) == set(compare.MINUTE_FIGURES)
    assert first["minute"]["lqr_held_fraction"] == 1.0  # the LQR with its Kalman filter holds on these draws
    assert 0.0 <= first["minute"]["policy_held_fraction"] <= 1.0
    ideal = compare.run_job(job._replace(task="link-wheel"))[3]
    assert "minute" not in ideal and ideal["evaluations"][0][2] != first["evaluations"][0][2]
