"""The bad-input catalogue: every subcommand against bad input, through the real CLI.

Each entry must exit with its code (2: usage or input, 1: runtime), name the problem
on stderr without a traceback, and leave no run marked `running`.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import CONFIGS, REPO, assert_input_error, run_dirs


def cli(runs: Path, *args: object, limit_file_size: int | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "SEGCTL_RUNS_DIR": str(runs), "COLUMNS": "200"}

    def limit() -> None:  # a full disk, as root can still write to read-only folders
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_file_size, limit_file_size))

    return subprocess.run([sys.executable, "-m", "segctl.cli", *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=REPO, timeout=300, preexec_fn=limit if limit_file_size else None)


def write_h5(path: Path, **datasets: np.ndarray) -> str:
    with h5py.File(path, "w") as handle:
        for name, values in datasets.items():
            handle.create_dataset(name, data=values)
    return str(path)


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("catalogue")
    runs = root / "runs"
    for args in (["collect", "--set", "duration=2"],
                 ["collect", "--set", "duration=2"],
                 ["train-ac", "--set", "trials=2"],
                 ["train-sae", "--data", "latest", "--config", CONFIGS / "sae.toml", "--set", "finetune.iterations=1",
                  "--set", "pretrain.iterations=[1,1,1]"]):
        assert cli(runs, *args).returncode == 0
    collect_a, collect_b = (p.name for p in run_dirs(runs, "collect"))
    learner = run_dirs(runs, "train-ac")[0]
    encoder = run_dirs(runs, "train-sae")[0]
    # a train-sae run with a corrupt model.pt, and a train-ac run whose policy.npz holds pickles
    corrupt = runs / "train-sae" / (encoder.name[:-6] + "c0c0c0")
    shutil.copytree(encoder, corrupt)
    (corrupt / "model.pt").write_bytes(b"PK\x03\x04 broken zip")
    info = json.loads((corrupt / "run.json").read_text())
    info["id"] = corrupt.name
    (corrupt / "run.json").write_text(json.dumps(info))
    pickled = runs / "train-ac" / (learner.name[:-6] + "bad0bad"[:6])
    shutil.copytree(learner, pickled)
    np.savez(pickled / "policy.npz", actor=np.array([{"evil": 1}], dtype=object))
    running = runs / "train-ac" / (learner.name[:-6] + "a11ve0")
    shutil.copytree(learner, running)
    info = json.loads((running / "run.json").read_text())
    info.update(status="running", pid=os.getpid())
    (running / "run.json").write_text(json.dumps(info))

    data = root / "data"
    data.mkdir()
    t = np.arange(10) * 0.001
    bad_state = np.zeros((10, 4))
    bad_state[2, 1] = np.nan
    truncated = Path(write_h5(data / "truncated.h5", time=t, state=np.zeros((10, 4))))
    truncated.write_bytes(truncated.read_bytes()[:200])
    (data / "text.h5").write_text("plain text")
    (data / "empty.h5").write_bytes(b"")
    (data / "bad.toml").write_text("[controller\n")
    (data / "unknown.toml").write_text("speed = 3\n")
    (data / "a-file").write_text("not a folder")
    return {
        "runs": str(runs), "collect": collect_a, "collect_b": collect_b, "learner": learner.name,
        "encoder": encoder.name, "corrupt_model": corrupt.name, "pickled_policy": pickled.name,
        "running": running.name,
        "missing": str(data / "missing.h5"), "truncated": str(truncated), "text": str(data / "text.h5"),
        "empty": str(data / "empty.h5"),
        "nostate": write_h5(data / "nostate.h5", time=t),
        "columns": write_h5(data / "columns.h5", time=t, state=np.zeros((10, 5))),
        "nan": write_h5(data / "nan.h5", time=t, state=bad_state),
        "inf": write_h5(data / "inf.h5", time=t, state=np.full((10, 4), -np.inf)),
        "short": write_h5(data / "short.h5", time=t[:1], state=np.zeros((1, 4))),
        "bad_toml": str(data / "bad.toml"), "unknown_toml": str(data / "unknown.toml"),
        "a_file": str(data / "a-file"),
    }


SAE_FAST = ["--config", CONFIGS / "sae.toml", "--set", "finetune.iterations=1", "--set", "pretrain.iterations=[1,1,1]"]

# (arguments with {placeholders}, exit code, what stderr must say)
CATALOGUE: list[tuple[list[str], int, str]] = [
    # collect: config
    (["collect", "--set", "bogus=1"], 2, "bogus: unknown key"),
    (["collect", "--set", "duration=\"long\""], 2, "duration"),
    (["collect", "--set", "duration=0"], 2, "duration"),
    (["collect", "--set", "duration=-5"], 2, "duration"),
    (["collect", "--set", "sample_time=2", "--set", "duration=1"], 2, "must be smaller than duration"),
    (["collect", "--set", "episodes=0"], 2, "episodes"),
    (["collect", "--set", "segway.wheel_mass=-1"], 2, "segway.wheel_mass"),
    (["collect", "--set", "segway.gravity=nan"], 2, "segway.gravity"),
    (["collect", "--set", "initial_state=[0, 0]"], 2, "initial_state"),
    (["collect", "--set", "reference.kind=\"zigzag\""], 2, "reference"),
    (["collect", "--set", "controller.state_weights=[1, 1, 1]"], 2, "controller.state_weights"),
    (["collect", "--set", "=3"], 2, "key=value"),
    (["collect", "--config", "{missing}"], 2, "config file not found"),
    (["collect", "--config", "{bad_toml}"], 2, "not valid TOML"),
    (["collect", "--config", "{unknown_toml}"], 2, "speed: unknown key"),
    (["--runs-dir", "{a_file}", "collect", "--set", "duration=1"], 2, "cannot create the runs directory"),
    # train-ac
    (["train-ac", "--set", "features.counts=[30, 30, 30]"], 2, "ranges has 2 entries but counts has 3"),
    (["train-ac", "--set", "features.counts=[0, 30]"], 2, "features.counts.0"),
    (["train-ac", "--set", "features.widths=[-1, 2.5]"], 2, "features.widths"),
    (["train-ac", "--set", "observed=[\"theta\", \"alpha_dot\"]"], 2, "do not exist"),
    (["train-ac", "--set", "observed=[\"alpha\", \"alpha\"]"], 2, "repeat"),
    (["train-ac", "--set", "trials=0"], 2, "trials"),
    (["train-ac", "--set", "learning.trace_decay=1.0"], 2, "learning.trace_decay"),
    (["train-ac", "--set", "learning.trace_tolerance=0"], 2, "learning.trace_tolerance"),
    (["train-ac", "--set", "trial.sample_time=9"], 2, "must be smaller than duration"),
    (["train-ac", "--set", "features.ranges=\"auto\""], 2, "needs --encoder"),
    (["train-ac", "--resume", "{collect}"], 2, "expected train-ac"),
    (["train-ac", "--resume", "no-such-run"], 2, "no run matches"),
    (["train-ac", "--resume", "2"], 2, "ambiguous"),
    (["train-ac", "--resume", "{running}"], 2, "still running"),
    (["train-ac", "--resume", "{learner}", "--set", "trials=3"], 2, "config differs"),
    (["train-ac", "--encoder", "{collect}", "--config", CONFIGS / "drl.toml"], 2, "expected train-sae"),
    (["train-ac", "--encoder", "{corrupt_model}", "--config", CONFIGS / "drl.toml"], 2, "corrupt or not a plain state_dict"),
    (["train-ac", "--encoder", "{encoder}", "--config", CONFIGS / "ac-link.toml"], 2, "3-D code but features.counts has 2"),
    # train-sae
    (["train-sae", *SAE_FAST], 2, "needs --data"),
    (["train-sae", "--data", "{missing}", *SAE_FAST], 2, "data file not found"),
    (["train-sae", "--data", "{text}", *SAE_FAST], 2, "not a readable HDF5"),
    (["train-sae", "--data", "{empty}", *SAE_FAST], 2, "not a readable HDF5"),
    (["train-sae", "--data", "{truncated}", *SAE_FAST], 2, "not a readable HDF5"),
    (["train-sae", "--data", "{nostate}", *SAE_FAST], 2, "no 'state' dataset"),
    (["train-sae", "--data", "{columns}", *SAE_FAST], 2, "must have 4 columns"),
    (["train-sae", "--data", "{nan}", *SAE_FAST], 2, "non-finite"),
    (["train-sae", "--data", "{inf}", *SAE_FAST], 2, "non-finite"),
    (["train-sae", "--data", "{short}", *SAE_FAST], 2, "at least 2 are needed"),
    (["train-sae", "--data", "{learner}", *SAE_FAST], 2, "is a train-ac run; expected collect"),
    (["train-sae", "--data", "{collect}", *SAE_FAST, "--set", "layers=[4, 8, 5]"], 2, "larger than the input"),
    (["train-sae", "--data", "{collect}", *SAE_FAST, "--set", "layers=[2, 8, 1]"], 2, "must start with the state dimension"),
    (["train-sae", "--data", "{collect}", *SAE_FAST, "--set", "activation=\"swish\""], 2, "activation"),
    (["train-sae", "--data", "{collect}", "--validation", "{nan}", *SAE_FAST], 2, "non-finite"),
    # evaluate
    (["evaluate", "{collect}"], 2, "expected train-ac or train-sae"),
    (["evaluate", "{pickled_policy}"], 2, "refused to unpickle"),
    (["evaluate", "{encoder}"], 2, "needs --data"),
    (["evaluate", "{encoder}", "--data", "{columns}"], 2, "must have 4 columns"),
    (["evaluate", "{corrupt_model}", "--data", "{collect}"], 2, "corrupt or not a plain state_dict"),
    (["evaluate", "{learner}", "--set", "random_starts=-1"], 2, "random_starts"),
    (["evaluate", "{learner}", "--set", "max_start_angle=4"], 2, "max_start_angle"),
    (["evaluate", "{running}"], 2, "not completed"),
    # report and runs
    (["report", "no-such-run"], 2, "no-such-run"),
    (["report", "{collect}", "zzzz"], 2, "zzzz"),
    (["runs", "show", "nope"], 2, "no run matches 'nope'"),
    (["collect", "--sett", "x=1"], 2, "No such option"),
]


def fill(arguments: list[object], store: dict[str, str]) -> list[str]:
    return [str(a).format(**store) if isinstance(a, str) else str(a) for a in arguments]


def statuses(runs: Path) -> dict[str, str]:
    found = {}
    for run_json in runs.glob("*/*/run.json"):
        found[run_json.parent.name] = json.loads(run_json.read_text())["status"]
    return found


def test_catalogue_has_at_least_forty_entries() -> None:
    assert len(CATALOGUE) >= 40
    assert {entry[0][0] for entry in CATALOGUE} >= {"collect", "train-ac", "train-sae", "evaluate", "report", "runs"}


@pytest.mark.parametrize(("arguments", "code", "message"), CATALOGUE, ids=lambda v: None)
def test_bad_input(store: dict[str, str], arguments: list[object], code: int, message: str) -> None:
    runs = Path(store["runs"])
    before = statuses(runs)
    result = cli(runs, *fill(arguments, store))
    assert result.returncode == code, result.stderr
    assert message.format(**store) in result.stderr, result.stderr
    assert "Traceback" not in result.stderr
    after = statuses(runs)
    assert after == before  # no new run, no run changed (the planted `running` one stays as it was)


def test_full_disk_fails_cleanly(store: dict[str, str], tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    result = cli(runs, "collect", "--set", "duration=1", limit_file_size=512)
    assert result.returncode == 1 and "cannot write a run" in result.stderr, result.stderr
    assert "Traceback" not in result.stderr
    assert not run_dirs(runs, "collect")  # nothing half-made is left


def test_full_disk_during_a_run_marks_it_failed(store: dict[str, str], tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    result = cli(runs, "collect", "--set", "duration=2", limit_file_size=20_000)  # data.h5 does not fit
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stderr
    (run,) = run_dirs(runs, "collect")
    assert json.loads((run / "run.json").read_text())["status"] == "failed"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders; the full-disk tests cover this")
def test_read_only_runs_directory(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    (runs / "collect").mkdir(parents=True)
    os.chmod(runs / "collect", 0o555)
    try:
        result = cli(runs, "collect", "--set", "duration=1")
        assert_input_error(result, "cannot create a run")
    finally:
        os.chmod(runs / "collect", 0o755)
