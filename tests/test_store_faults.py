"""Faults of the store as a whole: concurrent resumes, damaged runs, a disk that fills up."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import CONFIGS, REPO, run_dirs, setup_run
from test_bad_input_catalogue import plant_damaged_runs

QUICK_SAE = ["--config", CONFIGS / "sae.toml", "--set", "finetune.iterations=2", "--set", "pretrain.iterations=[1,1,1]"]


def cli(runs: Path, *args: object) -> subprocess.CompletedProcess:
    env = {**os.environ, "SEGCTL_RUNS_DIR": str(runs), "COLUMNS": "250"}
    return subprocess.run([sys.executable, "-m", "segctl.cli", *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=REPO, timeout=300)


def test_two_concurrent_resumes_one_runs_one_is_refused(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    run = setup_run(runs, "train-ac", "--set", "trials=10")
    env = {**os.environ, "SEGCTL_RUNS_DIR": str(runs)}
    command = [sys.executable, "-m", "segctl.cli", "train-ac", "--resume", run.name, "--set", "trials=3000"]
    processes = [subprocess.Popen(command, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True) for _ in range(2)]
    outcomes = sorted((p.wait(timeout=300), p.stderr.read()) for p in processes)
    assert [code for code, _ in outcomes] == [0, 2], outcomes
    assert "is being changed by" in outcomes[1][1] and "Traceback" not in outcomes[1][1]
    trials = [json.loads(line)["trial"] for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert trials == list(range(1, 3001))  # one writer: no trial twice, none lost
    assert json.loads((run / "run.json").read_text())["status"] == "completed"


def test_runs_list_and_latest_survive_every_kind_of_damaged_run(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    collect = setup_run(runs, "collect", "--set", "duration=1")
    learner = setup_run(runs, "train-ac", "--set", "trials=2")
    encoder = setup_run(runs, "train-sae", "--data", collect.name, *QUICK_SAE)
    damaged = plant_damaged_runs(runs, learner, encoder, collect)  # each newer than every good run
    listing = cli(runs, "runs", "list", "--limit", "0")
    assert listing.returncode == 0 and "Traceback" not in listing.stderr, listing.stderr
    broken_kinds = ["info_dir", "info_type", "info_pid", "info_list", "config_missing", "config_corrupt",
                    "config_list", "summary_corrupt", "summary_missing", "collect_info"]
    assert listing.stdout.count("broken") == len(broken_kinds), listing.stdout
    assert listing.stdout.count("completed") >= 3
    # the damaged runs are the newest of their commands: `latest` must skip them, and not fail on them
    # `latest` skips damaged store files and artifacts that are not the size they were written with
    # (policy_truncated stays); an artifact rewritten whole, or a config that parses but does not
    # validate, is refused by the command that reads it, naming the file (the catalogue checks those)
    for kind in ("policy_counts", "policy_nan", "config_invalid"):
        shutil.rmtree(runs / "train-ac" / damaged[kind])
    evaluated = cli(runs, "evaluate", "latest")
    assert evaluated.returncode == 0, evaluated.stderr
    parents = json.loads((max(run_dirs(runs, "evaluate")) / "run.json").read_text())["parents"]
    assert parents == [learner.name]
    trained = cli(runs, "train-sae", "--data", "latest", *QUICK_SAE)
    assert trained.returncode == 0, trained.stderr  # the newest collect run is damaged: skipped
    shown = cli(runs, "runs", "show", damaged["config_corrupt"])
    assert shown.returncode == 0 and "broken:" in shown.stdout and "Traceback" not in shown.stderr


@pytest.fixture
def tiny_disk(tmp_path: Path) -> Iterator[Path]:
    """A real file system of 4 MB (tmpfs), so a full disk is ENOSPC as users meet it."""
    mount_point = tmp_path / "disk"
    mount_point.mkdir()
    if os.geteuid() != 0:  # CI runs as root, so it runs these
        pytest.skip("mounting a tmpfs needs root")
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mount_point)], capture_output=True)
    if mounted.returncode != 0:
        reason = f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}"
        pytest.fail(reason) if os.environ.get("CI") else pytest.skip(reason)
    try:
        yield mount_point
    finally:
        subprocess.run(["umount", "-l", str(mount_point)], check=False)


def fill_up(disk: Path, leave: int) -> None:
    """Leave about `leave` bytes free on `disk`."""
    stats = os.statvfs(disk)
    free = stats.f_bavail * stats.f_frsize
    (disk / "filler").write_bytes(b"\0" * max(free - leave, 0))


def assert_disk_full_failure(result: subprocess.CompletedProcess, runs: Path, command: str) -> None:
    assert result.returncode == 1, (result.returncode, result.stderr)  # never a segfault (a negative code)
    assert "no space left on device" in result.stderr, result.stderr
    assert "Traceback" not in result.stderr and result.stderr.count("\n") <= 3, result.stderr
    (run,) = run_dirs(runs, command)
    assert json.loads((run / "run.json").read_text())["status"] == "failed"


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    runs = tmp_path_factory.mktemp("finished") / "runs"
    collect = setup_run(runs, "collect", "--set", "duration=2")
    setup_run(runs, "train-ac", "--set", "trials=2")
    setup_run(runs, "train-sae", "--data", collect.name, *QUICK_SAE)
    return runs


def on_disk(finished: Path, disk: Path, *commands: str) -> Path:
    runs = disk / "runs"
    for command in commands:
        shutil.copytree(finished / command, runs / command)
    return runs


def test_full_disk_during_evaluate(finished: Path, tiny_disk: Path) -> None:
    runs = on_disk(finished, tiny_disk, "train-ac")
    fill_up(tiny_disk, 48_000)  # run.json and metrics fit; rollouts.h5 does not
    assert_disk_full_failure(cli(runs, "evaluate", "latest"), runs, "evaluate")


def test_full_disk_during_train_sae(finished: Path, tiny_disk: Path) -> None:
    runs = on_disk(finished, tiny_disk, "collect")
    fill_up(tiny_disk, 48_000)
    result = cli(runs, "train-sae", "--data", "latest", *QUICK_SAE)
    assert_disk_full_failure(result, runs, "train-sae")


def test_full_disk_during_report(finished: Path, tiny_disk: Path) -> None:
    runs = on_disk(finished, tiny_disk, "train-ac", "collect")
    fill_up(tiny_disk, 48_000)
    result = cli(runs, "report", "latest", max(run_dirs(runs, "collect")).name)
    assert_disk_full_failure(result, runs, "report")
    (run,) = run_dirs(runs, "report")
    assert not (run / "index.html").exists()  # never a page without its figures


def test_full_disk_during_collect(tiny_disk: Path) -> None:
    runs = tiny_disk / "runs"
    fill_up(tiny_disk, 48_000)
    assert_disk_full_failure(cli(runs, "collect", "--set", "duration=5"), runs, "collect")


SWEEP = """
base = "configs/ac-link.toml"
set = ["trials=30", "eval_every=5"]
seeds = [0, 1]
holdout_seeds = []
trials = 4
seed = 3

[space]
"learning.actor_rate" = {low = 0.002, high = 0.02, log = true}
"""


def test_full_disk_during_a_sweep_then_the_same_command_continues(tiny_disk: Path, tmp_path: Path) -> None:
    """The sweep stops with one message (no worker tracebacks, no configuration counted as failed);
    once space is freed the same command continues it to every configuration."""
    import optuna
    from optuna.storages.journal import JournalFileBackend

    config = tmp_path / "sweep.toml"
    config.write_text(SWEEP)
    runs = tiny_disk / "runs"
    fill_up(tiny_disk, 150_000)  # about one configuration's runs fit
    result = cli(runs, "sweep", "--config", config)
    assert result.returncode == 1, result.stderr
    assert "no space left on device" in result.stderr and "free space and run the same command again" in result.stderr
    assert "Traceback" not in result.stderr, result.stderr
    (tiny_disk / "filler").unlink()
    again = cli(runs, "sweep", "--config", config)
    assert again.returncode == 0, again.stderr
    (sweep,) = run_dirs(runs, "sweep")
    storage = optuna.storages.JournalStorage(JournalFileBackend(str(sweep / "journal.log")))
    study = optuna.load_study(study_name=sweep.name, storage=storage)
    states = [t.state for t in study.trials]
    assert states.count(optuna.trial.TrialState.COMPLETE) == 4
    assert not any("error" in t.user_attrs for t in study.trials)  # the full disk failed no configuration
