"""`segctl train-ac` and `segctl evaluate` through the real CLI."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import CONFIGS, REPO, assert_input_error, in_process, run_dirs, setup_run

from segctl.errors import InputError
from segctl.rl.policies.policy import load_policy

QUICK = ["--config", CONFIGS / "ac-link.toml", "--set", "trials=20", "--set", "eval_every=5"]


def records(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def test_train_ac_then_evaluate(segctl, runs_dir: Path) -> None:
    result = segctl("train-ac", *QUICK, "--seed", "3", check=True)
    assert "first_balanced_trial" in result.stdout
    (run,) = run_dirs(runs_dir, "train-ac")
    summary = json.loads((run / "summary.json").read_text())
    assert summary["trials"] == 20 and summary["features"] == 900 and summary["ms_per_trial"] > 0
    lines = records(run)
    assert [r["trial"] for r in lines] == list(range(1, 21))
    assert {"return", "mean_abs_td", "final_td", "final_state", "balanced", "seconds"} <= lines[0].keys()
    assert [r["trial"] for r in lines if "greedy_return" in r] == [5, 10, 15, 20]
    assert summary["final_greedy_return"] == lines[-1]["greedy_return"]
    policy = load_policy(run / "policy.npz")
    assert policy.observed == ("alpha", "alpha_dot") and policy.actor.shape == (900,)

    segctl("evaluate", run.name, "--set", "random_starts=4", check=True)
    (evaluation,) = run_dirs(runs_dir, "evaluate")
    summary = json.loads((evaluation / "summary.json").read_text())
    assert summary["starts"] == 5 and len(summary["table"]) == 5
    assert -10.5 < summary["lqr_return"] < -9.0  # segway-model.md: about -9.8
    assert summary["lqr_success_rate"] == 1.0
    with h5py.File(evaluation / "rollouts.h5") as handle:
        assert handle["policy/states"].shape == (5, 401, 4)
        assert handle["lqr/rewards"].shape == (5, 400)
        np.testing.assert_allclose(handle["lqr/rewards"][0].sum(), summary["lqr_return"])
    info = json.loads((evaluation / "run.json").read_text())
    assert info["parents"] == [run.name]


def test_resume_after_kill_equals_uninterrupted_run(segctl, runs_dir: Path) -> None:
    arguments = ["--config", CONFIGS / "ac-link-wheel.toml", "--set", "trials=300", "--set", "checkpoint_every=20"]
    env = {**os.environ, "SEGCTL_RUNS_DIR": str(runs_dir)}
    process = subprocess.Popen([sys.executable, "-m", "segctl.cli", "train-ac", *map(str, arguments)],
                               cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline:
        runs = run_dirs(runs_dir, "train-ac")
        if runs and (runs[0] / "checkpoint.npz").exists() and len((runs[0] / "metrics.jsonl").read_text().splitlines()) > 45:
            break
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    (killed,) = run_dirs(runs_dir, "train-ac")
    assert json.loads((killed / "run.json").read_text())["status"] == "running"
    assert "stale" in segctl("runs", "list").stdout
    assert len(records(killed)) < 300, "the run finished before it could be killed"
    segctl("train-ac", "--resume", killed.name, check=True)
    segctl("train-ac", *arguments, check=True)
    straight = next(p for p in run_dirs(runs_dir, "train-ac") if p != killed)
    strip = lambda rs: [{k: v for k, v in r.items() if k != "seconds"} for r in rs]
    assert strip(records(killed)) == strip(records(straight))
    a, b = (np.load(p / "policy.npz", allow_pickle=False) for p in (killed, straight))
    np.testing.assert_array_equal(a["actor"], b["actor"])
    np.testing.assert_array_equal(a["critic"], b["critic"])
    assert json.loads((killed / "run.json").read_text())["status"] == "completed"


BAD = [
    (["--set", "features.widths=[0.035]"], "widths has 1 entries but counts has 2"),
    (["--set", "observed=[\"alpha\", \"gamma\"]"], "do not exist"),
    (["--set", "features.counts=[30, 0]"], "features.counts.1"),
    (["--set", "features.ranges=[[1.0, -1.0], [0.0, 1.0]]"], "is empty"),
    (["--set", "reward.state_weights=[1.0]"], "reward.state_weights"),
    (["--set", "learning.discount=1.5"], "learning.discount"),
    (["--set", "learning.exploration_every=0"], "learning.exploration_every"),
    (["--set", "features.bogus=1"], "features.bogus: unknown key"),
]


@pytest.mark.parametrize(("arguments", "message"), BAD)
def test_bad_train_ac_config_exits_2(refusing, runs_dir: Path, arguments: list[str], message: str) -> None:
    result = refusing("train-ac", *arguments)
    assert_input_error(result, message)
    assert not run_dirs(runs_dir, "train-ac")


def test_resume_refusals(segctl, runs_dir: Path) -> None:
    collect_run = setup_run(runs_dir, "collect", "--set", "duration=1")
    result = in_process(runs_dir, "train-ac", "--resume", collect_run.name)  # refusals need no process
    assert_input_error(result, "is a collect run; expected train-ac")
    run = setup_run(runs_dir, "train-ac", *QUICK)
    before = (run / "metrics.jsonl").read_text()
    result = in_process(runs_dir, "train-ac", "--resume", run.name, "--set", "trials=25", "--set",
                        "learning.actor_rate=0.5", "--config", CONFIGS / "ac-link.toml")
    assert_input_error(result, "config differs")
    assert (run / "metrics.jsonl").read_text() == before
    assert in_process(runs_dir, "train-ac", "--resume", "nonexistent").returncode == 2


def test_a_larger_trials_extends_a_completed_run_as_if_it_had_run_on(segctl, runs_dir: Path) -> None:
    run = setup_run(runs_dir, "train-ac", *QUICK)
    kept = (run / "metrics.jsonl").read_text()
    segctl("train-ac", "--resume", run.name, *QUICK[:2], "--set", "trials=30", check=True)
    extended = (run / "metrics.jsonl").read_text()
    assert extended.startswith(kept) and len(extended.splitlines()) == 30  # appended, nothing rewritten
    assert json.loads((run / "config.json").read_text())["trials"] == 30
    straight = setup_run(runs_dir, "train-ac", *QUICK[:2], "--set", "trials=30", "--set", "eval_every=5")
    without_time = [{k: v for k, v in json.loads(line).items() if k != "seconds"} for line in extended.splitlines()]
    assert without_time == [{k: v for k, v in json.loads(line).items() if k != "seconds"}
                            for line in (straight / "metrics.jsonl").read_text().splitlines()]


def test_diverging_learner_fails_and_keeps_last_good_checkpoint(segctl, runs_dir: Path) -> None:
    result = segctl("train-ac", "--set", "learning.critic_rate=100", "--set", "checkpoint_every=1",
                    "--set", "trials=50")
    assert result.returncode == 1, result.stderr
    assert "non-finite values at trial" in result.stderr and "Traceback" not in result.stderr
    (run,) = run_dirs(runs_dir, "train-ac")
    info = json.loads((run / "run.json").read_text())
    assert info["status"] == "failed" and "trial" in info["error"]
    failed_trial = int(info["error"].split("trial ")[1].split(",")[0])
    with np.load(run / "checkpoint.npz", allow_pickle=False) as checkpoint:
        assert json.loads(str(checkpoint["meta"]))["trials_done"] == failed_trial - 1
        assert np.all(np.isfinite(checkpoint["critic"]))


def test_pickled_policy_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "policy.npz"
    np.savez(path, actor=np.array([object()], dtype=object))
    with pytest.raises(InputError, match="refused to unpickle"):
        load_policy(path)


def test_evaluate_refuses_wrong_runs(segctl, runs_dir: Path) -> None:
    collect_run = setup_run(runs_dir, "collect", "--set", "duration=1")
    result = in_process(runs_dir, "evaluate", "latest")  # refusals need no process
    assert_input_error(result, "no completed train-ac run")
    result = in_process(runs_dir, "evaluate", collect_run.name)
    assert_input_error(result, "expected train-ac")
    assert not run_dirs(runs_dir, "evaluate")


@pytest.mark.parametrize("preset", ["er-ac-link.toml", "mlac-link.toml"])
def test_every_algorithm_trains_extends_evaluates_and_reports(segctl, runs_dir: Path, preset: str) -> None:
    """A run extended from its checkpoint (model and replay buffer included) equals a straight run."""
    arguments = ["--config", CONFIGS / preset, "--set", "checkpoint_every=3", "--set", "eval_every=3"]
    train = lambda *more: in_process(runs_dir, "train-ac", *arguments, *more)  # the runs in this process (faster)
    assert train("--set", "trials=6").returncode == 0
    (extended,) = run_dirs(runs_dir, "train-ac")
    checkpoint = np.load(extended / "checkpoint.npz", allow_pickle=False)
    assert "replay_observations" in checkpoint and int(checkpoint["replay_counters"][0]) == 6 * 400
    assert ("model" in checkpoint) == (preset.startswith("mlac"))
    assert train("--resume", extended.name, "--set", "trials=12").returncode == 0
    assert train("--set", "trials=12").returncode == 0
    straight = next(p for p in run_dirs(runs_dir, "train-ac") if p != extended)
    strip = lambda rs: [{k: v for k, v in r.items() if k != "seconds"} for r in rs]
    assert strip(records(extended)) == strip(records(straight))
    a, b = (np.load(p / "policy.npz", allow_pickle=False) for p in (extended, straight))
    np.testing.assert_array_equal(a["actor"], b["actor"])
    assert bool(a["taper"])
    segctl("evaluate", straight.name, "--set", "random_starts=2", check=True)
    plain = setup_run(runs_dir, "train-ac", "--config", CONFIGS / "ac-link.toml", "--set", "trials=6")
    segctl("report", straight.name, plain.name, check=True)
    page = next(runs_dir.glob("report/*/index.html")).read_text()
    assert "compare-algorithms.png" in page and preset.removesuffix("-link.toml") in page


def test_several_seeds_in_one_command_are_the_single_seed_runs(segctl, runs_dir: Path) -> None:
    """--seeds 0-2 on two processes: three ordinary runs, each bit for bit `--seed N`'s (seconds aside)."""
    arguments = ["--config", CONFIGS / "mlac-link.toml", "--set", "trials=12", "--set", "eval_every=4"]
    result = segctl("train-ac", *arguments, "--seeds", "0-2", "--jobs", "2", check=True)
    batch = {json.loads((run / "run.json").read_text())["seed"]: run for run in run_dirs(runs_dir, "train-ac")}
    assert sorted(batch) == [0, 1, 2] and all(f"seed {s}: " in result.stdout for s in batch)
    assert in_process(runs_dir, "train-ac", *arguments, "--seed", "2").returncode == 0  # in this process: faster
    single = next(p for p in run_dirs(runs_dir, "train-ac") if p not in batch.values())
    strip = lambda rs: [{k: v for k, v in r.items() if k != "seconds"} for r in rs]
    assert strip(records(batch[2])) == strip(records(single))
    a, b = (np.load(p / "policy.npz", allow_pickle=False) for p in (batch[2], single))
    np.testing.assert_array_equal(a["actor"], b["actor"])
    assert strip(records(batch[0])) != strip(records(batch[2]))
    # a batch run extends like any other, from its own config and seed: only `trials` is given
    assert in_process(runs_dir, "train-ac", "--resume", batch[1].name, "--set", "trials=16").returncode == 0
    assert [r["trial"] for r in records(batch[1])] == list(range(1, 17))
    assert json.loads((batch[1] / "run.json").read_text())["seed"] == 1


@pytest.mark.parametrize(("arguments", "message"), [
    (["--seeds", "3-1"], "the range 3-1 is empty"),
    (["--seeds", "a-b"], "give seeds as 0-9"),
    (["--seeds", "0-1", "--seed", "2"], "drop --seed and --resume"),
    (["--seeds", "0-1", "--jobs", "0"], "--jobs must be 1 to 256"),
    (["--jobs", "2"], "--jobs goes with --seeds"),
    (["--seeds", "0-1", "--set", "learning.discount=2"], "learning.discount"),
])
def test_bad_seeds_exit_2_with_nothing_written(refusing, runs_dir: Path, arguments: list[str], message: str) -> None:
    assert_input_error(refusing("train-ac", *QUICK, *arguments), message)
    assert run_dirs(runs_dir, "train-ac") == []



def start_seeds_mid_run(runs_dir: Path) -> tuple[subprocess.Popen, list[Path], list[int]]:
    """`train-ac --seeds 0-3 --jobs 2` (in a session of its own), once its two workers' runs are training: the
    command, those runs and their workers' pids."""
    arguments = ["--config", CONFIGS / "ac-link-wheel.toml", "--set", "trials=100000", "--seeds", "0-3", "--jobs", "2"]
    env = {**os.environ, "SEGCTL_RUNS_DIR": str(runs_dir)}
    command = subprocess.Popen([sys.executable, "-m", "segctl.cli", "train-ac", *map(str, arguments)], cwd=REPO,
                               env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline:
        runs = run_dirs(runs_dir, "train-ac")
        if len(runs) == 2 and all((run / "metrics.jsonl").exists() for run in runs):
            break
        time.sleep(0.05)
    workers = [json.loads((run / "run.json").read_text())["pid"] for run in runs]
    assert len(set(workers)) == 2 and command.pid not in workers
    return command, runs, workers


def wait_until_gone(pids: list[int], seconds: float = 30) -> None:
    from segctl.runs import process_alive

    deadline = time.time() + seconds
    while any(process_alive(pid) for pid in pids) and time.time() < deadline:
        time.sleep(0.1)
    assert not any(process_alive(pid) for pid in pids), "a worker outlived its command"


def test_a_stopped_seeds_command_leaves_no_run_or_worker_running(runs_dir: Path) -> None:
    """--seeds 0-3 on two workers, SIGTERM to the command mid-run: it is passed on to each worker once, the two
    runs in progress end `interrupted`, no further seed starts, and no worker outlives the command by more than
    a few seconds. (Ctrl-C to the process group and SIGKILL to the command: tests/test_worker_pool.py, on the
    same pool with toy work.)"""
    command, runs, workers = start_seeds_mid_run(runs_dir)
    command.send_signal(signal.SIGTERM)
    _, stderr = command.communicate(timeout=60)
    wait_until_gone(workers)
    assert len(run_dirs(runs_dir, "train-ac")) == 2, "a further seed started"
    for run in runs:
        info = json.loads((run / "run.json").read_text())
        assert info["status"] == "interrupted" and info["error"] == "interrupted by SIGTERM"
    assert command.returncode == 1 and "interrupted by SIGTERM: the seeds that were running end" in stderr


def test_a_worker_killed_outright_fails_the_seeds_command_in_one_line(runs_dir: Path, segctl) -> None:
    """One worker SIGKILLed mid-run (as the OOM killer does): the command fails with exit 1 and a message, no
    traceback; the killed worker's run is left stale (resumable), the other's ends interrupted."""
    command, runs, workers = start_seeds_mid_run(runs_dir)
    os.kill(workers[0], signal.SIGKILL)
    _, stderr = command.communicate(timeout=60)
    wait_until_gone(workers)
    assert command.returncode == 1, stderr
    assert "a worker process died abruptly (killed, or out of memory)" in stderr and "Traceback" not in stderr
    killed, other = (json.loads((run / "run.json").read_text()) for run in runs)
    assert killed["status"] == "running" and other["status"] == "interrupted", (killed, other)
    assert other["error"] == "interrupted by SIGTERM"  # the pool stops the others so
    assert "stale" in segctl("runs", "list").stdout
    assert len(run_dirs(runs_dir, "train-ac")) == 2, "a further seed started"
