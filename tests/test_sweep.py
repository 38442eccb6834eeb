"""`segctl sweep`: a tiny search end to end on the journal file and on a real PostgreSQL server,
a worker killed mid-configuration, a killed sweep rerun, bad input, determinism."""

from __future__ import annotations

import glob
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import optuna
import pytest
from conftest import REPO, assert_input_error, run_dirs
from test_bad_input_catalogue import snapshot

from segctl.config import read_toml

TINY = """
base = "configs/ac-link.toml"
set = ["trials={trials}", "eval_every=5"]
seeds = [0, 1]
holdout_seeds = [1000, 1001, 1002]
objectives = ["first_balanced_trial", "return_ratio"]
trials = {configurations}
seed = 3

[space]
"learning.actor_rate" = {{low = 0.002, high = 0.02, log = true}}
"learning.trace_decay" = {{low = 0.5, high = 0.9}}
"""


def tiny_config(folder: Path, trials: int = 40, configurations: int = 4, name: str = "tiny.toml") -> Path:
    path = folder / name
    path.write_text(TINY.format(trials=trials, configurations=configurations))
    return path


def environment(runs: Path) -> dict[str, str]:
    return {**os.environ, "SEGCTL_RUNS_DIR": str(runs), "COLUMNS": "200"}


def cli(runs: Path, *args: object, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "segctl.cli", *map(str, args)], capture_output=True, text=True,
                          env=environment(runs), cwd=REPO, timeout=timeout)


def journal_study(run: Path) -> optuna.Study:
    from optuna.storages.journal import JournalFileBackend

    storage = optuna.storages.JournalStorage(JournalFileBackend(str(run / "journal.log")))
    return optuna.load_study(study_name=run.name, storage=storage)


def complete(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    return study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))


def test_tiny_sweep_with_two_workers_on_the_journal(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    result = cli(runs, "sweep", "--config", tiny_config(tmp_path), "--workers", "2")
    assert result.returncode == 0, result.stderr
    (sweep,) = run_dirs(runs, "sweep")
    summary = json.loads((sweep / "summary.json").read_text())
    study = journal_study(sweep)  # the results, from the storage alone
    trials = complete(study)
    assert summary["configurations"] == len(trials) == 4
    assert len({t.user_attrs["worker"] for t in trials}) == 2  # both workers took configurations
    rows = (sweep / "trials.csv").read_text().splitlines()
    assert rows[0].startswith("trial,state,learning.actor_rate,learning.trace_decay,first_balanced_trial")
    assert len(rows) == 1 + len(study.get_trials())
    learners = {p.name: json.loads((p / "run.json").read_text()) for p in run_dirs(runs, "train-ac")}
    tuning = [s for t in trials for s in t.user_attrs["seeds"]]
    assert {s["seed"] for s in tuning} == {0, 1}
    assert all(learners[s["run"]]["parents"] == [sweep.name] for s in tuning)
    assert all(learners[s["run"]]["host"] == socket.gethostname() for s in tuning)
    for member in summary["front"]:
        holdout = member["holdout"]
        assert holdout["seeds"] == [1000, 1001, 1002]  # hold-out seeds, never among the tuning seeds
        assert not set(holdout["seeds"]) & {0, 1}
        assert {learners[r]["seed"] for r in holdout["runs"]} == {1000, 1001, 1002}
        stats = holdout["first_balanced_trial"]
        assert stats["n"] == 3 and stats["iqm_ci95"][0] <= stats["iqm"] <= stats["iqm_ci95"][1]
        assert member["tuning"]["first_balanced_trial"]["median"] == member["objectives"]["first_balanced_trial"]
    page = Path(cli(runs, "report", sweep.name).stdout.strip().splitlines()[-1])
    for figure in ("run0-front.png", "run0-parameters.png", "run0-holdout.png"):
        assert (page.parent / figure).stat().st_size > 5000, figure  # Pareto front, parameters, hold-out band
    assert "the Pareto front" in page.read_text() and "Hold-out learning curves" in page.read_text()
    values = [tuple(t.values) for t in trials]
    front_values = [tuple(m["objectives"].values()) for m in summary["front"]]
    for point in front_values:  # nothing in the study dominates a front member
        assert not any(all(o <= p for o, p in zip(other, point)) and other != point for other in values)


def test_a_sequential_sweep_with_a_fixed_seed_repeats_its_configurations(tmp_path: Path) -> None:
    config = tiny_config(tmp_path, trials=20, configurations=3)
    chosen = []
    for store in ("a", "b"):
        runs = tmp_path / store
        result = cli(runs, "sweep", "--config", config, "--set", "holdout_seeds=[]")
        assert result.returncode == 0, result.stderr
        chosen.append([t.params for t in complete(journal_study(run_dirs(runs, "sweep")[0]))])
    assert chosen[0] == chosen[1] and len(chosen[0]) == 3


def children(pid: int) -> list[int]:
    """The sweep's worker processes (not multiprocessing's resource tracker)."""
    found = []
    for task in glob.glob(f"/proc/{pid}/task/*/children"):
        for child in Path(task).read_text().split():
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
            if b"spawn_main" in cmdline:
                found.append(int(child))
    return found


def test_a_worker_killed_mid_configuration_is_replaced_and_nothing_counts_twice(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    command = [sys.executable, "-m", "segctl.cli", "sweep", "--config", tiny_config(tmp_path, trials=200, configurations=6),
               "--workers", "2", "--set", "holdout_seeds=[]"]
    sweep = subprocess.Popen(command, cwd=REPO, env=environment(runs), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    deadline = time.time() + 120
    while time.time() < deadline and len([p for p in runs.glob("train-ac/*/run.json")]) < 2:
        time.sleep(0.2)
    workers = children(sweep.pid)
    assert len(workers) >= 2
    os.kill(workers[0], signal.SIGKILL)  # mid-configuration: its train-ac run is left running
    _, stderr = sweep.communicate(timeout=600)
    assert sweep.returncode == 0, stderr
    (run,) = run_dirs(runs, "sweep")
    study = journal_study(run)
    assert len(complete(study)) == 6  # every configuration once: the killed one ran again
    failed = study.get_trials(states=(optuna.trial.TrialState.FAIL,))
    assert len(failed) >= 1
    retried = [t for t in complete(study) if "retry_of" in t.user_attrs]
    assert retried  # the killed configuration ran again
    assert {t.user_attrs["retry_of"] for t in retried} <= {t.number for t in failed}
    assert all(t.params == study.trials[t.user_attrs["retry_of"]].params for t in retried)


def test_a_killed_sweep_continues_when_the_same_command_runs_again(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    config = tiny_config(tmp_path, trials=150, configurations=5)
    command = [sys.executable, "-m", "segctl.cli", "sweep", "--config", config, "--set", "holdout_seeds=[]"]
    sweep = subprocess.Popen(command, cwd=REPO, env=environment(runs), stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(runs.glob("train-ac/*/summary.json"))) < 3:
        time.sleep(0.2)
    os.killpg(sweep.pid, signal.SIGKILL)  # the sweep and its worker, at once
    sweep.wait()
    (run,) = run_dirs(runs, "sweep")
    done_before = len(complete(journal_study(run)))
    assert done_before < 5
    result = cli(runs, "sweep", "--config", config, "--set", "holdout_seeds=[]")
    assert result.returncode == 0, result.stderr
    assert run_dirs(runs, "sweep") == [run]  # the same sweep run, continued
    assert json.loads((run / "base.json").read_text()) == read_toml(REPO / "configs" / "ac-link.toml")  # resumes run on it
    assert len(complete(journal_study(run))) == 5
    assert json.loads((run / "run.json").read_text())["status"] == "completed"


def test_sigint_stops_the_workers_and_the_sweep_ends_interrupted(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    command = [sys.executable, "-m", "segctl.cli", "sweep", "--config", tiny_config(tmp_path, trials=400, configurations=50),
               "--workers", "2"]
    sweep = subprocess.Popen(command, cwd=REPO, env=environment(runs), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and not list(runs.glob("train-ac/*/run.json")):
        time.sleep(0.2)
    workers = children(sweep.pid)
    os.killpg(sweep.pid, signal.SIGINT)  # as Ctrl-C does: the whole process group
    _, stderr = sweep.communicate(timeout=120)
    assert sweep.returncode == 1 and "interrupted" in stderr and "Traceback" not in stderr, stderr
    (run,) = run_dirs(runs, "sweep")
    assert json.loads((run / "run.json").read_text())["status"] == "interrupted"
    assert not any(Path(f"/proc/{pid}").exists() for pid in workers)  # no worker left behind
    running = journal_study(run).get_trials(states=(optuna.trial.TrialState.RUNNING,))
    assert running == []  # their configurations were failed and queued again for a resume


def test_a_sweep_whose_every_configuration_fails_stops_with_the_error(tmp_path: Path) -> None:
    """Every critic rate here diverges: the sweep ends failed after a few, naming the learner's error."""
    runs = tmp_path / "runs"
    started = time.time()
    result = cli(runs, "sweep", "--config", tiny_config(tmp_path, trials=50, configurations=40),
                 "--set", 'space."learning.critic_rate"={low=100, high=200}', "--workers", "2", timeout=300)
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stderr
    assert "configurations failed and none completed; the last:" in result.stderr
    assert "non-finite values at trial" in result.stderr
    (run,) = run_dirs(runs, "sweep")
    assert json.loads((run / "run.json").read_text())["status"] == "failed"
    failed = journal_study(run).get_trials(states=(optuna.trial.TrialState.FAIL,))
    assert 5 <= len(failed) < 40  # it stopped; it did not ask for configurations forever
    assert time.time() - started < 240


def test_a_train_sae_sweep_minimises_the_reconstruction_error(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    assert cli(runs, "collect", "--set", "duration=2").returncode == 0
    (collect,) = run_dirs(runs, "collect")
    config = tmp_path / "sae.toml"
    config.write_text(f"""
command = "train-sae"
base = "configs/sae.toml"
data = "{collect.name}"
validation = "{collect.name}"
set = ["finetune.iterations=3", "pretrain.iterations=[1, 1, 1]"]
seeds = [0]
holdout_seeds = [1000, 1001]
objectives = ["validation_mse", "seconds"]
trials = 2

[space]
"finetune.learning_rate" = {{low = 1e-4, high = 1e-2, log = true}}
""")
    result = cli(runs, "sweep", "--config", config)
    assert result.returncode == 0, result.stderr
    (sweep,) = run_dirs(runs, "sweep")
    trials = complete(journal_study(sweep))
    assert len(trials) == 2
    for trial in trials:
        (seed,) = trial.user_attrs["seeds"]
        model = json.loads((runs / "train-sae" / seed["run"] / "summary.json").read_text())
        assert trial.values[0] == model["validation_mse"]  # the objective is the run's own figure
        assert json.loads((runs / "train-sae" / seed["run"] / "run.json").read_text())["parents"] == [collect.name, sweep.name]
    holdout = json.loads((sweep / "summary.json").read_text())["front"][0]["holdout"]
    assert holdout["seeds"] == [1000, 1001] and holdout["validation_mse"]["n"] == 2
    wrong = cli(runs, "sweep", "--config", config, "--set", 'objectives=["first_balanced_trial"]')
    assert_input_error(wrong, "train-sae does not produce the objective(s) ['first_balanced_trial']")


SWEEP_BAD_INPUT: list[tuple[list[str], str]] = [
    (["--set", "space.bogus={low=1, high=2}"], "space.bogus = 1.0 does not fit configs/ac-link.toml: bogus: unknown key"),
    (["--set", 'space."learning.actor_rate"={low=0.5, high=0.1}'], "low (0.5) exceeds high (0.1)"),
    (["--set", 'space."learning.actor_rate"={low=-1, high=0.1, log=true}'], "a log range must lie above zero"),
    (["--set", 'space."features.counts"={choices=[]}'], "List should have at least 1 item"),
    (["--set", "objectives=[\"bogus_metric\"]"], "objectives.0: Input should be 'first_balanced_trial'"),
    (["--set", "seeds=[0, 1000]"], "seeds and holdout_seeds overlap in [1000]"),
    (["--set", 'space."learning.trace_decay"={low=0.5, high=1.5}'], "learning.trace_decay: Input should be less than 1"),
    (["--set", "sampler=\"grid\""], "the grid sampler needs choices or int ranges"),
    (["--set", "base=\"configs/nope.toml\""], "config file not found"),
    (["--workers", "0"], "--workers must be 1 to 64"),
    (["--set", "objectives=[\"validation_mse\"]", "--set", "command=\"train-ac\""],
     "train-ac does not produce the objective(s) ['validation_mse']"),
    (["--set", "command=\"train-sae\"", "--set", "objectives=[\"train_mse\"]"], "a train-sae sweep needs `data`"),
    (["--join", "some-study"], "--join needs --storage URL"),
    (["--storage", "postgresql://nobody@127.0.0.1:1/none"], "cannot use the storage postgresql://nobody@127.0.0.1:1/none"),
    (["--storage", "notaurl"], "cannot use the storage"),
    (["--resume", "nothing-here"], "no run matches"),
    (["--set", 'base="configs/drl.toml"'], "configs/drl.toml with the sweep's `set` is refused by train-ac: "
     "features.ranges = 'auto' needs --encoder"),
]


@pytest.mark.parametrize(("arguments", "message"), SWEEP_BAD_INPUT, ids=lambda v: None)
def test_bad_sweep_input(tmp_path: Path, arguments: list[str], message: str) -> None:
    config = tiny_config(tmp_path)
    runs = tmp_path / "runs"
    runs.mkdir()
    before = snapshot(tmp_path)
    started = time.time()
    result = cli(runs, "sweep", "--config", config, *arguments, timeout=60)
    assert_input_error(result, message)
    assert time.time() - started < 10  # an unreachable storage is named within 10 s
    assert snapshot(tmp_path) == before


def postgres_bin() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    return Path(found[-1]).parent if found else None


@pytest.fixture(scope="module")
def postgres_url() -> Iterator[str]:
    """A real PostgreSQL server on 127.0.0.1, in a temporary data directory, run as the postgres user."""
    binaries = postgres_bin()
    if binaries is None or os.geteuid() != 0 or shutil.which("runuser") is None:
        reason = "needs Debian's postgresql and root (to run the server as the postgres user)"
        pytest.fail(reason) if os.environ.get("CI") else pytest.skip(reason)
    data = Path(tempfile.mkdtemp(prefix="segctl-pg-", dir="/tmp"))
    shutil.chown(data, "postgres", "postgres")
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]

    def as_postgres(*command: str) -> subprocess.CompletedProcess:
        return subprocess.run(["runuser", "-u", "postgres", "--", *command], capture_output=True, text=True, timeout=120)

    made = as_postgres(str(binaries / "initdb"), "-D", str(data / "db"), "-U", "postgres", "--auth=trust")
    assert made.returncode == 0, made.stderr
    started = as_postgres(str(binaries / "pg_ctl"), "-D", str(data / "db"), "-l", str(data / "log"), "-w",
                          "-o", f"-h 127.0.0.1 -p {port} -k {data}", "start")
    assert started.returncode == 0, started.stderr + (data / "log").read_text()
    try:
        yield f"postgresql://postgres@127.0.0.1:{port}/postgres"
    finally:
        as_postgres(str(binaries / "pg_ctl"), "-D", str(data / "db"), "-m", "immediate", "stop")
        shutil.rmtree(data, ignore_errors=True)


def test_tiny_sweep_on_postgresql_joined_by_a_second_machine(tmp_path: Path, postgres_url: str) -> None:
    config = tiny_config(tmp_path, trials=100, configurations=6)
    first, second = tmp_path / "machine-a", tmp_path / "machine-b"
    sweep = subprocess.Popen([sys.executable, "-m", "segctl.cli", "sweep", "--config", config, "--storage", postgres_url,
                              "--set", "holdout_seeds=[1000, 1001]"], cwd=REPO, env=environment(first),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    storage = optuna.storages.RDBStorage(postgres_url)
    deadline = time.time() + 120
    while time.time() < deadline and not optuna.get_all_study_summaries(storage):
        time.sleep(0.2)
    (study_summary,) = optuna.get_all_study_summaries(storage)
    joined = cli(second, "sweep", "--join", study_summary.study_name, "--storage", postgres_url)
    _, stderr = sweep.communicate(timeout=600)
    assert sweep.returncode == 0, stderr
    assert joined.returncode == 0, joined.stderr
    study = optuna.load_study(study_name=study_summary.study_name, storage=storage)
    assert len(complete(study)) == 6
    (sweep_run,) = run_dirs(first, "sweep")
    assert sweep_run.name == study_summary.study_name
    summary = json.loads((sweep_run / "summary.json").read_text())
    assert summary["configurations"] == 6 and summary["front"][0]["holdout"]["seeds"] == [1000, 1001]
    assert "postgresql://postgres@127.0.0.1" in summary["storage"]
    helpers = run_dirs(second, "train-ac")  # the second machine ran configurations of the same study
    assert all(json.loads((p / "run.json").read_text())["parents"] == [sweep_run.name] for p in helpers)
    missing = cli(second, "sweep", "--join", "no-such-study", "--storage", postgres_url)
    assert_input_error(missing, "no study 'no-such-study'")
