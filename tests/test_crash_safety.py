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
from conftest import CONFIGS, REPO, run_dirs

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
    segctl("collect", "--set", "duration=8", check=True)
    data = run_dirs(runs_dir, "collect")[0].name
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
    segctl("train-sae", "--data", data, *SAE, check=True)
    straight = next(p for p in run_dirs(runs_dir, "train-sae") if p != killed)
    strip = lambda rs: [{k: v for k, v in r.items() if k != "seconds"} for r in rs]  # noqa: E731
    assert strip(every_json_parses(killed)) == strip(every_json_parses(straight))
    a = torch.load(killed / "model.pt", weights_only=True)
    b = torch.load(straight / "model.pt", weights_only=True)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert json.loads((killed / "run.json").read_text())["status"] == "completed"


def test_sae_with_non_finite_loss_fails_and_keeps_its_checkpoint(segctl, runs_dir: Path) -> None:
    segctl("collect", "--set", "duration=2", check=True)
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
