"""The sweep's storage and sampling, in-process: fresh draws whichever worker asks, a torn
journal mended, outages waited out, probes that write nothing."""

from __future__ import annotations

import errno
import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import optuna
import pytest
from conftest import CONFIGS, REPO, assert_input_error
from optuna.storages.journal import JournalFileBackend

from segctl.config import SweepConfig
from segctl.errors import InputError
from segctl.sweep.sampler import fresh_draw_sampler, repeated, suggest, trial_seed
from segctl.sweep.storage import (
    CONNECT_TIMEOUT_S,
    StorageOutage,
    patient,
    permanent,
    probe_storage,
    repair_journal,
    transient,
)
from segctl.sweep.supervision import (
    gone_from_this_host,
    gone_or_unclaimed,
    requeue_dead_trials,
)
from segctl.sweep.workers import next_trial, worker_id

SPACE = {"learning.actor_rate": {"low": 0.002, "high": 0.02, "log": True}, "learning.trace_decay": {"low": 0.5, "high": 0.9}}


def sweep_config(**extra: object) -> SweepConfig:
    return SweepConfig.model_validate({"space": SPACE, "seed": 3, "objectives": ["first_balanced_trial"], **extra})


def journal(path: Path) -> optuna.storages.JournalStorage:
    return optuna.storages.JournalStorage(JournalFileBackend(str(path)))


def draw(study: optuna.Study, config: SweepConfig) -> optuna.Trial:
    trial = study.ask()
    suggest(trial, config.space)
    return trial


def test_a_replacement_worker_and_a_resume_draw_new_configurations(tmp_path: Path) -> None:
    """Workers alternate, one is replaced, the study is reopened: every configuration differs."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    config = sweep_config()
    path = tmp_path / "journal.log"
    optuna.create_study(study_name="s", storage=journal(path))
    workers = [optuna.load_study(study_name="s", storage=journal(path), sampler=fresh_draw_sampler(config))
               for _ in range(2)]
    params = []
    for round_ in range(6):
        if round_ == 3:  # worker 0 died: its replacement starts with a sampler of its own
            workers[0] = optuna.load_study(study_name="s", storage=journal(path), sampler=fresh_draw_sampler(config))
        trial = draw(workers[round_ % 2], config)
        workers[round_ % 2].tell(trial, 1.0)
        params.append(tuple(trial.params.values()))
    resumed = optuna.load_study(study_name="s", storage=journal(path), sampler=fresh_draw_sampler(config))
    trial = draw(resumed, config)
    params.append(tuple(trial.params.values()))
    assert len(set(params)) == len(params) == 7
    assert trial_seed(config, 4) != trial_seed(config, 5)
    assert trial_seed(config, 4) == trial_seed(sweep_config(), 4)  # the sweep's seed and the trial, nothing else


def test_the_same_history_gives_the_same_draws(tmp_path: Path) -> None:
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    config = sweep_config()
    drawn = []
    for store in ("a", "b"):
        study = optuna.create_study(storage=journal(tmp_path / f"{store}.log"), sampler=fresh_draw_sampler(config))
        trials = [draw(study, config) for _ in range(3)]
        drawn.append([t.params for t in trials])
    assert drawn[0] == drawn[1]


def test_a_draw_that_repeats_a_configuration_is_recognised(tmp_path: Path) -> None:
    config = sweep_config(space={"learning.trace_decay": {"choices": [0.5, 0.7]}}, sampler="random")
    study = optuna.create_study(storage=journal(tmp_path / "j.log"), sampler=fresh_draw_sampler(config))
    first = draw(study, config)
    study.tell(first, 1.0)
    second = draw(study, config)
    while second.params != first.params:
        study.tell(second, 2.0)
        second = draw(study, config)
    assert repeated(study, second) == first.number
    study.enqueue_trial(first.params, user_attrs={"retry_of": first.number})
    retry = study.ask()
    assert repeated(study, retry) is None  # a retry runs its configuration again on purpose


def test_seed_cannot_be_searched_or_set() -> None:
    with pytest.raises(ValueError, match="`seed` cannot be searched or set in a sweep"):
        sweep_config(space={"seed": {"kind": "int", "low": 0, "high": 5}})
    with pytest.raises(ValueError, match="`seed` cannot be searched or set in a sweep"):
        sweep_config(set=["seed = 5"])
    with pytest.raises(ValueError, match="stale_seconds .* must exceed heartbeat_seconds"):
        sweep_config(heartbeat_seconds=30, stale_seconds=30)


def test_a_journal_torn_by_a_full_disk_is_mended(tmp_path: Path) -> None:
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    path = tmp_path / "journal.log"
    study = optuna.create_study(study_name="s", storage=journal(path))
    for value in (3.0, 1.0, 2.0):
        trial = study.ask()
        trial.suggest_float("x", 0, 1)
        study.tell(trial, value)
    lines = path.read_bytes().split(b"\n")[:-1]
    torn = lines[4][: len(lines[4]) // 2]  # a write cut off by ENOSPC, the next process's write glued after it
    lines[5] = torn + lines[5]
    path.write_bytes(b"\n".join(lines) + b"\n" + lines[-1][:20])  # and a torn last write
    with pytest.raises(json.JSONDecodeError):
        optuna.load_study(study_name="s", storage=journal(path))
    assert repair_journal(path) == 2
    mended = optuna.load_study(study_name="s", storage=journal(path))
    assert len(mended.trials) == 3  # lines[4] itself was lost with the disk; the rest is whole
    assert len(list(tmp_path.glob("journal.log.torn-*"))) == 1
    assert repair_journal(path) == 0


class Flaky:
    """A storage stand-in whose calls fail with an outage `failures` times."""

    def __init__(self, failures: int):
        self.failures = failures
        self.calls = 0

    def get_all_studies(self) -> list[str]:
        self.calls += 1
        if self.calls <= self.failures:
            raise OSError(errno.EIO, "input/output error")
        return ["ok"]

    def get_trial(self, number: int) -> int:
        raise KeyError(number)  # not an outage: raised at once


def test_an_outage_is_waited_out_then_named() -> None:
    storage = patient(lambda: Flaky(2), "journal.log", patience=10.0)
    assert storage.get_all_studies() == ["ok"] and storage.calls == 3
    with pytest.raises(KeyError):
        storage.get_trial(1)
    broken = patient(lambda: Flaky(1000), "postgresql://db", patience=0.6)
    with pytest.raises(StorageOutage, match=r"the storage postgresql://db has not answered for 0.6 s .*input/output"):
        broken.get_all_studies()


def test_probes_write_nothing(tmp_path: Path) -> None:
    database = tmp_path / "study.db"
    with pytest.raises(InputError, match="no study database at sqlite:///"):
        probe_storage(f"sqlite:///{database}", must_hold_studies=True)
    probe_storage(f"sqlite:///{database}")  # a new sweep may create it, later
    assert not database.exists()
    with pytest.raises(InputError, match="the folder .* does not exist"):
        probe_storage(f"sqlite:///{tmp_path / 'nowhere' / 'study.db'}")


def test_an_unreachable_database_is_named_within_the_connect_timeout() -> None:
    started = time.perf_counter()
    with pytest.raises(InputError, match="cannot use the storage postgresql://nobody@127.0.0.1:1/none"):
        probe_storage("postgresql://nobody@127.0.0.1:1/none")
    assert time.perf_counter() - started < CONNECT_TIMEOUT_S + 2


def test_a_dead_worker_is_judged_only_on_its_own_machine() -> None:
    assert not gone_from_this_host(worker_id())  # this process: alive
    assert gone_from_this_host(worker_id(2**22 + 12345))  # no such process here
    other = worker_id(2**22 + 12345).replace("/", "/other-machine-")
    assert not gone_from_this_host(other)  # same host name, another machine: not ours to judge


def test_a_resume_requeues_a_trial_killed_before_its_worker_claimed_it(tmp_path: Path) -> None:
    """A worker killed between asking for a trial and naming itself leaves a running trial of no one:
    a resume fails it and queues it again (it would be waited for forever), and leaves a live worker's."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(study_name="s", storage=journal(tmp_path / "journal.log"))
    unclaimed = draw(study, sweep_config())
    alive = draw(study, sweep_config())
    alive.set_user_attr("worker", worker_id())
    assert not gone_from_this_host("") and gone_or_unclaimed("") and not gone_or_unclaimed(worker_id())
    assert requeue_dead_trials(study, gone_or_unclaimed) == 1
    states = {t.number: t.state for t in study.get_trials()}
    assert states == {unclaimed.number: optuna.trial.TrialState.FAIL, alive.number: optuna.trial.TrialState.RUNNING,
                      2: optuna.trial.TrialState.WAITING}
    assert study.get_trials()[2].system_attrs["fixed_params"] == unclaimed.params  # queued: drawn again as it was


class LateView:
    """A study whose first look at its trials comes before another worker's ask (the race of two workers
    asking for the last configuration at once)."""

    def __init__(self, study: optuna.Study) -> None:
        self.study, self.looks = study, 0

    def get_trials(self, **kwargs: object) -> list[optuna.trial.FrozenTrial]:
        self.looks += 1
        return [] if self.looks == 1 else self.study.get_trials(**kwargs)

    def __getattr__(self, name: str) -> object:
        return getattr(self.study, name)


def test_a_worker_that_asked_one_too_many_waits_for_the_others() -> None:
    """The last configuration taken by another worker in between: this one's ask is pruned, and it ends
    only once that configuration completes (a sweep's summary must not be written while one runs)."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study()
    other = study.ask()  # another worker's, running
    ended: list[object] = []
    worker = threading.Thread(target=lambda: ended.append(next_trial(LateView(study), 1, poll_seconds=0.05)))
    worker.start()
    worker.join(timeout=1.0)
    assert worker.is_alive() and not ended
    assert [t.state for t in study.get_trials()] == [optuna.trial.TrialState.RUNNING, optuna.trial.TrialState.PRUNED]
    study.tell(other, 1.0)
    worker.join(timeout=5.0)
    assert ended == [None]


def test_a_server_that_accepts_and_never_answers_is_named_within_ten_seconds() -> None:
    with socket.create_server(("127.0.0.1", 0)) as silent:  # listens; the kernel accepts; nobody speaks
        port = silent.getsockname()[1]
        started = time.perf_counter()
        with pytest.raises(InputError, match=f"cannot use the storage postgresql://nobody@127.0.0.1:{port}/none"):
            probe_storage(f"postgresql://nobody@127.0.0.1:{port}/none")
        assert time.perf_counter() - started < 10


def test_a_read_only_database_ends_at_once_naming_the_storage(tmp_path: Path) -> None:
    """sqlite reports a read-only file as an OperationalError, like a busy one: it is not waited for."""
    database = tmp_path / "study.db"
    optuna.create_study(study_name="s", storage=f"sqlite:///{database}")
    read_only = f"sqlite:///file:{database}?mode=ro&uri=true"
    storage = patient(lambda: optuna.storages.RDBStorage(read_only), read_only, patience=60.0)
    started = time.perf_counter()
    with pytest.raises(StorageOutage, match=r"cannot use the storage sqlite:///file:.*readonly database"):
        storage.create_new_study([optuna.study.StudyDirection.MINIMIZE], "another")
    assert time.perf_counter() - started < 5
    assert storage.get_all_studies()[0].study_name == "s"  # reading it still works


def test_a_missing_database_file_or_a_read_only_folder_is_refused_by_the_probe(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no study database"):
        probe_storage(f"sqlite:///{tmp_path / 'none.db'}", must_hold_studies=True)
    assert permanent(OSError(errno.EROFS, "Read-only file system")) is not None and not transient(OSError(errno.EROFS, "x"))
    assert permanent(KeyError("Record does not exist.")) is None  # Optuna's own: a missing study, not a fault


@contextmanager
def read_only_folder(folder: Path) -> Iterator[None]:
    """`folder` as a read-only file system (a tmpfs mounted ro): root writes past file modes, not past that."""
    folder.mkdir()
    mounted = os.geteuid() == 0 and subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(folder)], capture_output=True).returncode == 0
    if not mounted:
        pytest.skip("needs root and mount (as CI has) for a read-only file system")
    try:
        yield
    finally:
        subprocess.run(["umount", str(folder)], check=True)


def test_a_sweep_on_a_read_only_file_system_is_refused_before_its_run_exists(tmp_path: Path) -> None:
    folder, runs = tmp_path / "ro", tmp_path / "runs"
    with read_only_folder(folder):
        url = f"sqlite:///{folder / 'study.db'}"
        with pytest.raises(InputError, match="is read-only"):
            probe_storage(url)
        result = subprocess.run([sys.executable, "-m", "segctl.cli", "sweep", "--config", str(CONFIGS / "sweep-link.toml"),
                                 "--storage", url], cwd=REPO, capture_output=True, text=True,
                                env={**os.environ, "SEGCTL_RUNS_DIR": str(runs)})
    assert_input_error(result, "is read-only")
    assert not (runs / "sweep").exists()
