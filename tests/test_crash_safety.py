"""SIGKILL mid-run: files stay readable, the run shows as stale, --resume finishes it
with the same numbers as an uninterrupted run (bitwise on the CPU)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import torch
from conftest import CONFIGS, REPO, run_dirs, setup_run

SAE = ["--config", CONFIGS / "sae.toml", "--set", "layers=[4, 96, 96, 3]", "--set", "pretrain.iterations=[3, 3, 3]",
       "--set", "finetune.iterations=40", "--set", "checkpoint_every=2", "--set", "max_samples=6000"]


def every_json_parses(run: Path) -> list[dict]:
    for name in ("run.json", "config.json"):
        json.loads((run / name).read_text())
    lines = (run / "metrics.jsonl").read_text().splitlines()
    parsed = []
    for i, line in enumerate(lines):
        try:
            parsed.append(json.loads(line))
        except json.JSONDecodeError:
            assert i == len(lines) - 1, "only the last metrics line may be torn"
    return parsed


def test_killed_train_sae_resumes_to_the_same_model(segctl, runs_dir: Path) -> None:
    data = setup_run(runs_dir, "collect", "--set", "duration=8").name
    env = {**os.environ, "SEGCTL_RUNS_DIR": str(runs_dir)}
    process = subprocess.Popen([sys.executable, "-m", "segctl.cli", "train-sae", "--data", data, *map(str, SAE)],
                               cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while time.time() < deadline:
        runs = run_dirs(runs_dir, "train-sae")
        if runs and (runs[0] / "checkpoint.pt").exists() and (runs[0] / "metrics.jsonl").exists() \
                and len((runs[0] / "metrics.jsonl").read_text().splitlines()) >= 12:
            break
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    (killed,) = run_dirs(runs_dir, "train-sae")
    records = every_json_parses(killed)
    assert len(records) < 49, "the run finished before it could be killed"
    torch.load(killed / "checkpoint.pt", weights_only=True)  # the old or the new one, never half
    assert "stale" in segctl("runs", "list").stdout
    segctl("train-sae", "--resume", killed.name, check=True)
    straight = setup_run(runs_dir, "train-sae", "--data", data, *SAE)  # the reference, in this interpreter
    strip = lambda rs: [{k: v for k, v in r.items() if k != "seconds"} for r in rs]  # noqa: E731
    assert strip(every_json_parses(killed)) == strip(every_json_parses(straight))
    a = torch.load(killed / "model.pt", weights_only=True)
    b = torch.load(straight / "model.pt", weights_only=True)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert json.loads((killed / "run.json").read_text())["status"] == "completed"


def test_sae_with_non_finite_loss_fails_and_keeps_its_checkpoint(segctl, runs_dir: Path) -> None:
    setup_run(runs_dir, "collect", "--set", "duration=2")
    result = segctl("train-sae", "--data", "latest", "--config", CONFIGS / "sae.toml", "--set", "pretrain.iterations=[2, 0, 0]",
                    "--set", "finetune.iterations=20", "--set", "finetune.optimiser=\"sgd\"",
                    "--set", "finetune.learning_rate=1e6", "--set", "checkpoint_every=1")
    assert result.returncode == 1, result.stderr
    assert "non-finite loss in finetune, iteration" in result.stderr and "Traceback" not in result.stderr
    (run,) = run_dirs(runs_dir, "train-sae")
    info = json.loads((run / "run.json").read_text())
    assert info["status"] == "failed" and "iteration" in info["error"]
    checkpoint = torch.load(run / "checkpoint.pt", weights_only=True)
    assert all(torch.isfinite(v).all() for v in checkpoint["model"].values())


HALF_BUILT = """
import gc, os, signal, sys
from segctl.runner import Interrupted, _signals_as_interrupt

class HalfBuilt:  # as llvmlite's PassBuilder when a signal lands in its constructor
    def __init__(self, signal_midway):
        if signal_midway:
            os.kill(os.getpid(), signal.SIGINT)
        self.handle = 1
    def __del__(self):
        del self.handle

signal_midway = sys.argv[1] == "signal"
received = []
try:
    with _signals_as_interrupt(received):
        HalfBuilt(signal_midway)
        if not signal_midway:  # a finaliser failing inside the run: reported in full
            broken = HalfBuilt(False)
            del broken.handle
            del broken
            assert not received
except Interrupted as error:
    print("run ended:", error, file=sys.stderr)
if not signal_midway:
    later = HalfBuilt(False)
    del later.handle
    del later
gc.collect()
"""


def test_a_finaliser_failing_after_ctrl_c_is_one_line_not_a_traceback() -> None:
    """Ctrl-C inside a constructor leaves a half-built object whose finaliser fails later, as the
    sweep's workers met when SIGINT landed in numba's compile: one note line, no traceback. Without a
    signal, a failing finaliser is reported in full, inside a run and after it."""
    interrupted = subprocess.run([sys.executable, "-c", HALF_BUILT, "signal"], cwd=REPO, capture_output=True, text=True)
    assert interrupted.returncode == 0, interrupted.stderr
    assert "run ended: interrupted by SIGINT" in interrupted.stderr
    assert ("note: ignored while stopping: AttributeError in HalfBuilt.__del__: 'HalfBuilt' object has no "
            "attribute 'handle'") in interrupted.stderr
    assert "Traceback" not in interrupted.stderr
    quiet = subprocess.run([sys.executable, "-c", HALF_BUILT, "none"], cwd=REPO, capture_output=True, text=True)
    assert quiet.returncode == 0, quiet.stderr
    assert quiet.stderr.count("Traceback") == 2, quiet.stderr
    assert quiet.stderr.count("AttributeError: 'HalfBuilt' object has no attribute 'handle'") == 2
    assert "note: ignored" not in quiet.stderr
