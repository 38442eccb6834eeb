"""Concurrency of the run store and determinism of every command."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np
import torch
from conftest import CONFIGS, REPO, in_process, run_dirs


def environment(runs: Path) -> dict[str, str]:
    return {**os.environ, "SEGCTL_RUNS_DIR": str(runs), "COLUMNS": "200"}


def test_sixteen_parallel_collects_and_a_listing_loop(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    command = [sys.executable, "-m", "segctl.cli", "collect", "--set", "duration=0.5"]
    processes = [subprocess.Popen(command, cwd=REPO, env=environment(runs), stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True) for _ in range(16)]
    listings = 0
    while any(p.poll() is None for p in processes) or listings < 3:
        listing = subprocess.run([sys.executable, "-m", "segctl.cli", "runs", "list", "--limit", "0"], cwd=REPO,
                                 env=environment(runs), capture_output=True, text=True)
        assert listing.returncode == 0, listing.stderr
        assert "unreadable" not in listing.stdout and "Traceback" not in listing.stderr
        listings += 1
    assert all(p.wait() == 0 for p in processes), [p.stderr.read() for p in processes]
    made = run_dirs(runs, "collect")
    assert len({p.name for p in made}) == 16
    assert all(json.loads((p / "run.json").read_text())["status"] == "completed" for p in made)


def run(runs: Path, *args: object, here: bool = False) -> Path:
    """`segctl <args>` in its own process, or in this one (`here`); the run it made."""
    if here:
        result = in_process(runs, *args)
    else:
        result = subprocess.run([sys.executable, "-m", "segctl.cli", *map(str, args)], cwd=REPO,
                                env=environment(runs), capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    command = args[0]
    return run_dirs(runs, str(command))[-1]


def metrics(run_dir: Path) -> list[dict]:
    lines = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in line.items() if k != "seconds"} for line in lines]


def summary(run_dir: Path) -> dict:
    data = json.loads((run_dir / "summary.json").read_text())
    for key in ("seconds", "ms_per_trial", "learning_seconds", "evaluation_seconds", "page", "runs"):
        data.pop(key, None)
    return data


def pipeline(runs: Path, here: bool = False) -> tuple[Path, ...]:
    """Every command once, on small settings, each in its own process or all in this one (`here`): the runs."""
    collected = run(runs, "collect", "--config", CONFIGS / "collect-wide.toml", "--set", "episodes=4", "--set", "duration=1",
                    here=here)
    sae = run(runs, "train-sae", "--data", collected.name, "--config", CONFIGS / "sae-wide.toml",
              "--set", "finetune.iterations=2", "--set", "pretrain.iterations=[1,1,1]", here=here)
    learner = run(runs, "train-ac", "--config", CONFIGS / "drl.toml", "--encoder", sae.name, "--set", "trials=12",
                  here=here)
    evaluation = run(runs, "evaluate", learner.name, "--set", "random_starts=2", here=here)
    sae_evaluation = run(runs, "evaluate", sae.name, "--data", collected.name, here=here)
    report = run(runs, "report", learner.name, here=here)
    return collected, sae, learner, evaluation, sae_evaluation, report


@contextmanager
def busy_cpus() -> Iterator[None]:
    """Every core kept busy (thread counts chosen under load must not change a number): under pytest-xdist
    the other worker's tests keep one core busy, so one spinner fewer. The spinners run at the lowest
    priority: a core is as busy for the commands under test, and the other worker's tests lose no time."""
    cores = (os.cpu_count() or 1) - (1 if os.environ.get("PYTEST_XDIST_WORKER") else 0)
    spin = "import os; os.nice(19)\nwhile True: pass"
    spinners = [subprocess.Popen([sys.executable, "-c", spin]) for _ in range(max(cores, 1))]
    try:
        yield
    finally:
        for spinner in spinners:
            spinner.kill()
            spinner.wait()


def test_every_command_is_deterministic(tmp_path: Path) -> None:
    """Same config and seed, twice, in two stores: once all in this process, once each command in a fresh
    process with every core busy: identical metrics and artifacts (timings aside). Why the first here:
    one interpreter that has run other tests before, against fresh ones under load, is the wider gap,
    and it skips six interpreter starts."""
    outputs = [pipeline(tmp_path / "a", here=True)]
    with busy_cpus():
        outputs.append(pipeline(tmp_path / "b"))
    first, second = outputs
    for a, b in zip(first, second):
        assert summary(a) == summary(b), a.parent.name
        if (a / "metrics.jsonl").exists():
            assert metrics(a) == metrics(b), a.parent.name
    collected_a, collected_b = first[0], second[0]
    with h5py.File(collected_a / "data.h5") as x, h5py.File(collected_b / "data.h5") as y:
        for name in x:
            np.testing.assert_array_equal(x[name][()], y[name][()])
    model_a = torch.load(first[1] / "model.pt", weights_only=True)
    model_b = torch.load(second[1] / "model.pt", weights_only=True)
    assert all(torch.equal(model_a[k], model_b[k]) for k in model_a)
    with np.load(first[2] / "policy.npz") as x, np.load(second[2] / "policy.npz") as y:
        for name in ("actor", "critic", "lows", "widths"):
            np.testing.assert_array_equal(x[name], y[name])
    with h5py.File(first[3] / "rollouts.h5") as x, h5py.File(second[3] / "rollouts.h5") as y:
        np.testing.assert_array_equal(x["policy/states"][()], y["policy/states"][()])
    pngs_a = sorted(p.name for p in first[5].glob("*.png"))
    assert pngs_a == sorted(p.name for p in second[5].glob("*.png")) and pngs_a
