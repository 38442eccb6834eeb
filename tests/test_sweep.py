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
from conftest import CONFIGS, REPO, assert_input_error, in_process, run_dirs, setup_run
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


def test_a_sweep_optimises_what_the_evaluation_of_each_final_policy_reports(tmp_path: Path) -> None:
    """objectives from an [evaluation] table (here a noisy plant's draws): each seed's figures are those
    `segctl evaluate` reports for the same run, horizon, plant, draws and starts."""
    plant = tmp_path / "plant.toml"
    plant.write_text("[plant]\nnoise_std = [0.01, 0.01, 0.01, 0.01]\n")
    config = tmp_path / "evaluated.toml"
    config.write_text(TINY.format(trials=20, configurations=1).replace(
        'objectives = ["first_balanced_trial", "return_ratio"]',
        'objectives = ["evaluation_unheld", "evaluation_return_ratio"]\nseeds = [0]').replace("seeds = [0, 1]\n", "")
        + "\n[evaluation]\nhorizon = 3.0\nrandom_starts = 1\nplant_draws = 2\nhold_after = 1.0\n"
        + "plant = {noise_std = [0.01, 0.01, 0.01, 0.01]}\n")
    runs = tmp_path / "runs"
    result = cli(runs, "sweep", "--config", config, "--set", "holdout_seeds=[]")
    assert result.returncode == 0, result.stderr
    (trial,) = complete(journal_study(run_dirs(runs, "sweep")[0]))
    (seed,) = trial.user_attrs["seeds"]
    evaluation = cli(runs, "evaluate", seed["run"], "--horizon", "3", "--plant", plant, "--plant-draws", "2",
                     "--set", "random_starts=1", "--set", "hold_after=1.0")
    assert evaluation.returncode == 0, evaluation.stderr
    reported = json.loads((run_dirs(runs, "evaluate")[0] / "summary.json").read_text())
    assert reported["rollouts"] == 4
    assert seed["evaluation_unheld"] == pytest.approx(1.0 - reported["policy_held_fraction"])
    assert seed["evaluation_return_ratio"] == pytest.approx(reported["median_return_ratio"])
    assert list(trial.values) == [seed["evaluation_unheld"], seed["evaluation_return_ratio"]]


def test_a_grid_sweep_runs_every_point_of_its_grid(tmp_path: Path) -> None:
    """Optuna's GridSampler stops its study after the last point, which in a worker's ask-and-tell
    raised before the last configuration was stored."""
    config = tmp_path / "grid.toml"
    config.write_text(TINY.format(trials=10, configurations=2).replace(
        '"learning.actor_rate" = {low = 0.002, high = 0.02, log = true}\n"learning.trace_decay" = {low = 0.5, high = 0.9}',
        '"learning.actor_rate" = {choices = [0.005, 0.01]}').replace("[space]", 'sampler = "grid"\n\n[space]'))
    assert read_toml(config)["space"] == {"learning.actor_rate": {"choices": [0.005, 0.01]}}
    runs = tmp_path / "runs"
    result = cli(runs, "sweep", "--config", config, "--set", "holdout_seeds=[]", "--workers", "2", timeout=300)
    assert result.returncode == 0, result.stderr
    assert "RuntimeError" not in result.stderr
    study = journal_study(run_dirs(runs, "sweep")[0])
    assert sorted(float(t.params["learning.actor_rate"]) for t in complete(study)) == [0.005, 0.01]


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
    command = [sys.executable, "-m", "segctl.cli", "sweep", "--config", tiny_config(tmp_path, trials=120, configurations=6),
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
    assert_each_configuration_once(study, 6)  # the killed one ran again; the replacement drew new ones
    failed = study.get_trials(states=(optuna.trial.TrialState.FAIL,))
    assert len(failed) >= 1
    retried = [t for t in complete(study) if "retry_of" in t.user_attrs]
    assert retried  # the killed configuration ran again
    assert {t.user_attrs["retry_of"] for t in retried} <= {t.number for t in failed}
    assert all(t.params == study.trials[t.user_attrs["retry_of"]].params for t in retried)


def test_a_killed_sweep_continues_when_the_same_command_runs_again(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    config = tiny_config(tmp_path, trials=100, configurations=4)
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
    assert done_before < 4
    # as a full disk leaves it: a write torn in the middle, another process's write glued after it
    lines = (run / "journal.log").read_bytes().split(b"\n")[:-1]
    lines[3] = lines[2][:25] + lines[3]
    (run / "journal.log").write_bytes(b"\n".join(lines) + b"\n")
    result = cli(runs, "sweep", "--config", config, "--set", "holdout_seeds=[]")
    assert result.returncode == 0, result.stderr
    assert run_dirs(runs, "sweep") == [run]  # the same sweep run, continued
    assert json.loads((run / "base.json").read_text()) == read_toml(REPO / "configs" / "ac-link.toml")  # resumes run on it
    assert_each_configuration_once(journal_study(run), 4)
    assert list(run.glob("journal.log.torn-*"))
    assert json.loads((run / "run.json").read_text())["status"] == "completed"


def test_workers_end_with_their_sweep(tmp_path: Path) -> None:
    """SIGKILL of the sweep alone: its workers notice and stop, ending their runs interrupted."""
    runs = tmp_path / "runs"
    sweep = start_sweep(runs, "--config", tiny_config(tmp_path, trials=400, configurations=50), "--workers", "2")
    deadline = time.time() + 120
    while time.time() < deadline and len(children(sweep.pid)) < 2:
        time.sleep(0.1)
    workers = children(sweep.pid)
    while time.time() < deadline and not list(runs.glob("train-ac/*/run.json")):
        time.sleep(0.1)
    os.kill(sweep.pid, signal.SIGKILL)
    sweep.communicate()
    deadline = time.time() + 30
    while time.time() < deadline and any(Path(f"/proc/{pid}").exists() for pid in workers):
        time.sleep(0.2)
    assert not any(Path(f"/proc/{pid}").exists() for pid in workers)
    # (a run claimed at the moment of the kill may be an empty folder: `runs list` skips those)
    statuses = [json.loads((p / "run.json").read_text())["status"] for p in run_dirs(runs, "train-ac")
                if (p / "run.json").exists()]
    assert "interrupted" in statuses and "running" not in statuses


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


def test_sigterm_during_the_hold_out_interrupts_its_runs_at_once(tmp_path: Path) -> None:
    """The hold-out's pool stops with the sweep: its runs in progress end interrupted (they used to run to
    their end, and every other hold-out seed after them), no worker is left, and the sweep ends interrupted."""
    runs = tmp_path / "runs"
    config = tiny_config(tmp_path, trials=600, configurations=1)
    sweep = start_sweep(runs, "--config", config, "--set", "seeds=[0]", "--set", "holdout_seeds=[1000, 1001, 1002]",
                        "--workers", "2")

    def holdout_runs() -> list[Path]:
        return [run for run in run_dirs(runs, "train-ac") if (run / "metrics.jsonl").exists()
                and json.loads((run / "run.json").read_text())["seed"] >= 1000]

    deadline = time.time() + 120
    while time.time() < deadline and len(holdout_runs()) < 2:
        time.sleep(0.05)
    workers = children(sweep.pid)
    sweep.send_signal(signal.SIGTERM)
    _, stderr = sweep.communicate(timeout=60)
    assert sweep.returncode == 1 and "interrupted by SIGTERM: the hold-out runs in progress end" in stderr, stderr
    assert len(workers) == 2 and not any(Path(f"/proc/{pid}").exists() for pid in workers)
    statuses = {json.loads((run / "run.json").read_text())["seed"]: json.loads((run / "run.json").read_text())["status"]
                for run in run_dirs(runs, "train-ac")}
    assert statuses == {0: "completed", 1000: "interrupted", 1001: "interrupted"}  # 1002 never started
    (sweep_run,) = run_dirs(runs, "sweep")
    info = json.loads((sweep_run / "run.json").read_text())
    assert info["status"] == "interrupted" and info["error"] == "interrupted by SIGTERM"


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
    collect = setup_run(runs, "collect", "--set", "duration=2")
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
    (["--set", "objectives=[\"evaluation_unheld\"]"], "the objective(s) ['evaluation_unheld'] need an [evaluation] table"),
    (["--join", "some-study"], "--join needs --storage URL"),
    (["--storage", "postgresql://nobody@127.0.0.1:1/none"], "cannot use the storage postgresql://nobody@127.0.0.1:1/none"),
    (["--storage", "notaurl"], "cannot use the storage"),
    (["--resume", "nothing-here"], "no run matches"),
    (["--set", 'base="configs/drl.toml"'], "configs/drl.toml with the sweep's `set` is refused by train-ac: "
     "features.ranges = 'auto' needs --encoder"),
    (["--set", 'space.seed={kind="int", low=0, high=5}'], "`seed` cannot be searched or set in a sweep"),
    (["--set", 'set=["trials=40", "seed=5"]'], "`seed` cannot be searched or set in a sweep"),
    (["--set", 'base="configs/sweep-link.toml"'], "base configs/sweep-link.toml is itself a sweep config"),
    (["--set", 'base="configs/ac-link.toml"', "--set", 'set=["trials=-1"]'],
     "base configs/ac-link.toml (with the sweep's `set`): invalid config"),
]


REAL_CLI_EVERY = 4
"""Refusals run in this interpreter through the same Typer app (no process of their own to start); every
REAL_CLI_EVERY-th through the real command line."""


@pytest.mark.parametrize(("index", "arguments", "message"), [(i, *entry) for i, entry in enumerate(SWEEP_BAD_INPUT)],
                         ids=lambda v: None)
def test_bad_sweep_input(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, index: int, arguments: list[str],
                         message: str) -> None:
    config = tiny_config(tmp_path)
    runs = tmp_path / "runs"
    runs.mkdir()
    before = snapshot(tmp_path)
    if index % REAL_CLI_EVERY:
        monkeypatch.chdir(REPO)  # relative config paths resolve as from the repository, as cli()'s do
        result = in_process(runs, "sweep", "--config", config, *arguments)
    else:
        result = cli(runs, "sweep", "--config", config, *arguments, timeout=60)  # never waits on a storage
    assert_input_error(result, message)
    assert snapshot(tmp_path) == before


def postgres_bin() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    return Path(found[-1]).parent if found else None


class Postgres:
    """A real PostgreSQL server on 127.0.0.1, in a temporary data directory, run as the postgres user."""

    def __init__(self, binaries: Path, data: Path, port: int):
        self.binaries, self.data, self.port = binaries, data, port
        self.url = f"postgresql://postgres@127.0.0.1:{port}/postgres"

    def as_postgres(self, *command: str) -> subprocess.CompletedProcess:
        return subprocess.run(["runuser", "-u", "postgres", "--", *command], capture_output=True, text=True, timeout=120)

    def start(self) -> None:
        started = self.as_postgres(str(self.binaries / "pg_ctl"), "-D", str(self.data / "db"), "-l",
                                   str(self.data / "log"), "-w", "-o", f"-h 127.0.0.1 -p {self.port} -k {self.data}",
                                   "start")
        assert started.returncode == 0, started.stderr + (self.data / "log").read_text()

    def stop(self) -> None:
        self.as_postgres(str(self.binaries / "pg_ctl"), "-D", str(self.data / "db"), "-m", "immediate", "stop")

    def database(self, name: str) -> str:
        """A new, empty database; its URL."""
        made = self.as_postgres(str(self.binaries / "createdb"), "-h", "127.0.0.1", "-p", str(self.port), "-U",
                                "postgres", name)
        assert made.returncode == 0, made.stderr
        return f"postgresql://postgres@127.0.0.1:{self.port}/{name}"


@pytest.fixture(scope="module")
def postgres() -> Iterator[Postgres]:
    binaries = postgres_bin()
    if binaries is None or os.geteuid() != 0 or shutil.which("runuser") is None:
        reason = "needs Debian's postgresql and root (to run the server as the postgres user)"
        pytest.fail(reason) if os.environ.get("CI") else pytest.skip(reason)
    data = Path(tempfile.mkdtemp(prefix="segctl-pg-", dir="/tmp"))
    shutil.chown(data, "postgres", "postgres")
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    server = Postgres(binaries, data, port)
    made = server.as_postgres(str(binaries / "initdb"), "-D", str(data / "db"), "-U", "postgres", "--auth=trust")
    assert made.returncode == 0, made.stderr
    server.start()
    try:
        yield server
    finally:
        server.stop()
        shutil.rmtree(data, ignore_errors=True)


def start_sweep(store: Path, *args: object) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "segctl.cli", "sweep", *map(str, args)], cwd=REPO,
                            env=environment(store), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def wait_for_study(url: str, sweep: subprocess.Popen) -> str:
    """The name of the study the sweep makes in `url` (the sweep's own words if it ends first)."""
    import sqlalchemy

    def has_study(engine: sqlalchemy.Engine) -> bool:
        if not sqlalchemy.inspect(engine).has_table("studies"):
            return False
        with engine.connect() as connection:
            return connection.execute(sqlalchemy.text("SELECT count(*) FROM studies")).scalar() > 0

    # a look only, until the sweep's study exists: RDBStorage creates the tables the sweep is creating,
    # and the two collide (PostgreSQL's catalogue); a study exists only once the sweep's tables all do
    engine = sqlalchemy.create_engine(url)
    deadline = time.time() + 120
    try:
        while time.time() < deadline and not has_study(engine):
            assert sweep.poll() is None, f"the sweep ended (exit {sweep.returncode}) with no study: {sweep.communicate()}"
            time.sleep(0.2)
    finally:
        engine.dispose()
    summaries = optuna.get_all_study_summaries(optuna.storages.RDBStorage(url))
    assert summaries, f"no study in {url} after 120 s"
    (study_summary,) = summaries
    return study_summary.study_name


def assert_each_configuration_once(study: optuna.Study, configurations: int) -> None:
    """`configurations` complete, each with its own parameters; a retry only of a failed one."""
    done = complete(study)
    assert len(done) == configurations
    assert len({tuple(sorted(t.params.items())) for t in done}) == configurations
    failed = {t.number for t in study.get_trials(states=(optuna.trial.TrialState.FAIL,))}
    for trial in done:
        retry_of = trial.user_attrs.get("retry_of", trial.system_attrs.get("failed_trial"))
        assert retry_of is None or retry_of in failed


def test_tiny_sweep_on_postgresql_joined_by_a_second_machine(tmp_path: Path, postgres: Postgres) -> None:
    url = postgres.database("joined")
    config = tiny_config(tmp_path, trials=60, configurations=6)
    first, second = tmp_path / "machine-a", tmp_path / "machine-b"
    sweep = start_sweep(first, "--config", config, "--storage", url, "--set", "holdout_seeds=[1000, 1001]")
    name = wait_for_study(url, sweep)
    joined = cli(second, "sweep", "--join", name, "--storage", url)
    _, stderr = sweep.communicate(timeout=600)
    assert sweep.returncode == 0, stderr
    assert joined.returncode == 0, joined.stderr
    assert "Heartbeat of storage is supposed to be used with Study.optimize" not in stderr + joined.stderr
    study = optuna.load_study(study_name=name, storage=optuna.storages.RDBStorage(url))
    assert_each_configuration_once(study, 6)
    (sweep_run,) = run_dirs(first, "sweep")
    assert sweep_run.name == name
    summary = json.loads((sweep_run / "summary.json").read_text())
    assert summary["configurations"] == 6 and summary["front"][0]["holdout"]["seeds"] == [1000, 1001]
    assert "postgresql://postgres@127.0.0.1" in summary["storage"]
    (join_run,) = run_dirs(second, "sweep")
    accounted = json.loads((join_run / "summary.json").read_text())
    helpers = run_dirs(second, "train-ac")  # the second machine ran configurations of the same study
    assert sorted(accounted["runs"]) == sorted(p.name for p in helpers)
    assert accounted["configurations"] == len(accounted["trials"]) == len(helpers) // 2  # two tuning seeds each
    assert all(json.loads((p / "run.json").read_text())["parents"] == [join_run.name] for p in helpers)
    missing = cli(second, "sweep", "--join", "no-such-study", "--storage", url)
    assert_input_error(missing, "no study 'no-such-study'")


def test_a_whole_machine_killed_mid_configuration_is_retried_elsewhere(tmp_path: Path, postgres: Postgres) -> None:
    """SIGKILL of a joined machine (its sweep and its worker): its silent configuration is failed
    by heartbeat and run again by the other machine, and every configuration completes once."""
    url = postgres.database("killed")
    config = tiny_config(tmp_path, trials=100, configurations=4)
    first, second = tmp_path / "machine-a", tmp_path / "machine-b"
    sweep = start_sweep(first, "--config", config, "--storage", url, "--set", "holdout_seeds=[]",
                        "--set", "heartbeat_seconds=1", "--set", "stale_seconds=4")
    name = wait_for_study(url, sweep)
    join = start_sweep(second, "--join", name, "--storage", url)
    deadline = time.time() + 120
    while time.time() < deadline and not list(second.glob("train-ac/*/run.json")):
        time.sleep(0.1)
    os.killpg(join.pid, signal.SIGKILL)  # the whole second machine, mid-configuration
    join.communicate()
    _, stderr = sweep.communicate(timeout=600)
    assert sweep.returncode == 0, stderr
    study = optuna.load_study(study_name=name, storage=optuna.storages.RDBStorage(url))
    assert_each_configuration_once(study, 4)
    assert study.get_trials(states=(optuna.trial.TrialState.RUNNING,)) == []
    assert study.get_trials(states=(optuna.trial.TrialState.FAIL,))  # the dead machine's, failed as stale


def test_machines_opening_an_empty_database_at_once_all_get_the_storage(postgres: Postgres) -> None:
    """Four processes open Optuna's storage on one empty PostgreSQL database at the same moment: their
    table creations collide in PostgreSQL's catalogue, and segctl retries the loser (sweep/storage.py)."""
    url = postgres.database("race")
    opener = ("import sys, time; from segctl.sweep.storage import open_storage, storage_spec\n"
              "time.sleep(max(0.0, float(sys.argv[2]) - time.time()))\n"
              "open_storage(storage_spec(sys.argv[1], None, patience_seconds=30)); print('opened')")
    at = str(time.time() + 4.0)  # after every interpreter has started: the creations overlap
    openers = [subprocess.Popen([sys.executable, "-c", opener, url, at], cwd=REPO, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True) for _ in range(4)]
    results = [p.communicate(timeout=120) for p in openers]
    assert all(p.returncode == 0 and out.strip() == "opened" for p, (out, _) in zip(openers, results)), results
    assert optuna.get_all_study_summaries(optuna.storages.RDBStorage(url)) == []  # one schema, usable


def test_a_storage_outage_is_waited_out(tmp_path: Path, postgres: Postgres) -> None:
    """PostgreSQL down for 6 s mid-sweep (longer than any poll): the sweep completes every configuration."""
    url = postgres.database("outage")
    config = tiny_config(tmp_path, trials=40, configurations=3)
    runs = tmp_path / "runs"
    sweep = start_sweep(runs, "--config", config, "--storage", url, "--set", "holdout_seeds=[]", "--workers", "2")
    deadline = time.time() + 120
    while time.time() < deadline and not list(runs.glob("train-ac/*/summary.json")):
        time.sleep(0.1)
    postgres.stop()
    time.sleep(6)
    postgres.start()
    _, stderr = sweep.communicate(timeout=600)
    assert sweep.returncode == 0, stderr
    assert "Traceback" not in stderr
    study = optuna.load_study(study_name=run_dirs(runs, "sweep")[0].name, storage=optuna.storages.RDBStorage(url))
    assert_each_configuration_once(study, 3)


def test_refusals_write_nothing_to_a_storage(tmp_path: Path, postgres: Postgres) -> None:
    import sqlalchemy

    empty = postgres.database("empty")
    runs = tmp_path / "runs"
    assert_input_error(cli(runs, "sweep", "--join", "no-such-study", "--storage", empty), "holds no Optuna study")
    database = tmp_path / "study.db"
    # the other refusals in this interpreter (no process of their own to start), as test_bad_sweep_input's
    assert_input_error(in_process(runs, "sweep", "--join", "no-such-study", "--storage", f"sqlite:///{database}"),
                       "no study database at sqlite:///")
    assert not database.exists()
    engine = sqlalchemy.create_engine(empty)
    assert sqlalchemy.inspect(engine).get_table_names() == []
    engine.dispose()
    # a journal sweep resumed on a database would start from zero there: refused
    result = cli(runs, "sweep", "--config", tiny_config(tmp_path, configurations=1), "--set", "holdout_seeds=[]")
    assert result.returncode == 0, result.stderr
    (sweep,) = run_dirs(runs, "sweep")
    info = json.loads((sweep / "run.json").read_text())
    info["status"] = "failed"
    (sweep / "run.json").write_text(json.dumps(info))
    assert_input_error(in_process(runs, "sweep", "--resume", sweep.name, "--storage", empty),
                       f"sweep {sweep.name} lives in its own journal.log; resume it without --storage")
    engine = sqlalchemy.create_engine(empty)
    assert sqlalchemy.inspect(engine).get_table_names() == []
    engine.dispose()


def test_a_sweep_whose_base_exceeds_the_memory_budget_is_refused_before_a_run_exists(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    result = in_process(runs, "--memory-budget", "0.000001", "sweep", "--config", CONFIGS / "sweep-link.toml")
    assert result.returncode == 2, result.stderr
    assert "refused by train-ac" in result.stderr and "of memory" in result.stderr
    assert not (runs / "sweep").exists() or not any((runs / "sweep").iterdir())
