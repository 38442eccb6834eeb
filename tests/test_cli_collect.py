"""`segctl collect` through the real CLI: the data file, the run store, bad input, Ctrl-C."""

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
from conftest import CONFIGS, REPO, assert_input_error, run_dirs

from segctl.data import read_data


def test_collect_writes_a_complete_run(segctl, runs_dir: Path) -> None:
    result = segctl("collect", "--config", CONFIGS / "collect.toml", "--set", "duration=3", check=True)
    assert "completed collect run" in result.stdout
    (run,) = run_dirs(runs_dir, "collect")
    info = json.loads((run / "run.json").read_text())
    assert info["status"] == "completed" and info["format"] == 1 and info["seed"] == 0
    config = json.loads((run / "config.json").read_text())
    assert config["duration"] == 3 and config["segway"]["link_mass"] == 2.55  # defaults written out
    summary = json.loads((run / "summary.json").read_text())
    for key in ("tracking_rms", "estimation_error_ratio", "peak_abs_alpha", "peak_abs_u"):
        assert np.isfinite(summary[key])
    with h5py.File(run / "data.h5") as handle:
        assert set(handle) == {"time", "state", "state_estimate", "input", "reference", "episode"}
        assert list(handle["state"].attrs["columns"]) == ["alpha", "beta", "alpha_dot", "beta_dot"]
        assert handle["state"].shape == (3000, 4)
        assert json.loads(handle.attrs["config"]) == config
    data = read_data(run / "data.h5")
    assert summary["peak_abs_alpha"] == pytest.approx(np.max(np.abs(data.state[:, 0])))


def test_same_seed_same_data(segctl, runs_dir: Path) -> None:
    for _ in range(2):
        segctl("collect", "--set", "duration=1", "--set", "controller.excitation_std=0.5", "--seed", "7", check=True)
    first, second = (read_data(run / "data.h5") for run in run_dirs(runs_dir, "collect"))
    np.testing.assert_array_equal(first.state, second.state)
    np.testing.assert_array_equal(first.input, second.input)


BAD_INPUTS = [
    (["--set", "durration=3"], "durration: unknown key"),
    (["--set", "duration=abc"], "duration"),
    (["--set", "duration=-1"], "duration"),
    (["--set", "sample_time=5", "--set", "duration=1"], "sample_time"),
    (["--set", "segway.link_mass=0"], "segway.link_mass"),
    (["--set", "controller.bogus=1"], "controller.bogus: unknown key"),
    (["--set", "reference.kind=\"square\""], "reference"),
    (["--set", "novalue"], "key=value"),
    (["--config", "does/not/exist.toml"], "config file not found"),
]


@pytest.mark.parametrize(("arguments", "message"), BAD_INPUTS)
def test_bad_input_exits_2_without_a_run(refusing, runs_dir: Path, arguments: list[str], message: str) -> None:
    result = refusing("collect", *arguments)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert not run_dirs(runs_dir, "collect")


def test_unknown_key_in_preset_file(segctl, runs_dir: Path, tmp_path: Path) -> None:
    preset = tmp_path / "bad.toml"
    preset.write_text("duration = 2.0\n[controller]\ninput_wieght = 1.0\n")
    result = segctl("collect", "--config", preset)
    assert_input_error(result, "controller.input_wieght: unknown key")
    preset.write_text("duration = [\n")
    result = segctl("collect", "--config", preset)
    assert_input_error(result, "not valid TOML")
    assert not run_dirs(runs_dir, "collect")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_marks_run_interrupted(runs_dir: Path, sig: int) -> None:
    env = {**os.environ, "SEGCTL_RUNS_DIR": str(runs_dir)}
    process = subprocess.Popen(
        [sys.executable, "-m", "segctl.cli", "collect", "--set", "episodes=20000", "--set", "duration=0.5"],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    deadline = time.time() + 60
    while not run_dirs(runs_dir, "collect") and time.time() < deadline:
        time.sleep(0.1)
    time.sleep(1.5)
    process.send_signal(sig)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 1, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    (run,) = run_dirs(runs_dir, "collect")
    info = json.loads((run / "run.json").read_text())
    assert info["status"] == "interrupted"
    json.loads((run / "config.json").read_text())


@pytest.mark.parametrize("moment", ["claim", "end"])
def test_a_signal_while_a_run_records_its_status_never_leaves_it_running(
    runs_dir: Path, moment: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """SIGINT while the runner writes a run's status (its claim, its summary): the run ends `interrupted`
    (claim) or `completed` (end, the work was done), and the caller is still told it was interrupted."""
    from segctl import runner, runs
    from segctl.commands import collect
    from segctl.errors import RunInterrupted

    if moment == "claim":
        original = runs.claim_run

        def claim_then_signal(*args, **kwargs):
            claimed = original(*args, **kwargs)
            os.kill(os.getpid(), signal.SIGINT)
            return claimed

        monkeypatch.setattr(runner, "claim_run", claim_then_signal)
    else:
        original = runs.Run.write_summary

        def summary_then_signal(self, summary):
            os.kill(os.getpid(), signal.SIGINT)
            return original(self, summary)

        monkeypatch.setattr(runs.Run, "write_summary", summary_then_signal)
    plan = collect.prepare(runner.Context(runs_dir, 1e12), overrides=["episodes=1", "duration=0.5"])
    with pytest.raises(RunInterrupted, match="interrupted by SIGINT"):
        runner.execute(plan, runner.Context(runs_dir, 1e12))
    (run,) = run_dirs(runs_dir, "collect")
    info = json.loads((run / "run.json").read_text())
    assert info["status"] == ("interrupted" if moment == "claim" else "completed")
    assert (run / "data.h5").exists() == (moment == "end")
