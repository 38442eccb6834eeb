"""A seeded fuzz of policy.npz and checkpoint.npz: every array of a real file mutated (length, dtype, sign,
zero, huge, NaN) is refused cleanly, or loads into something the kernels can run; the process never dies."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import CONFIGS, REPO, in_process, run_dirs

from segctl.errors import InputError
from segctl.rl.policies.policy import load_policy, rollout, env_for
from segctl.config import TrainAcConfig, load_config

MUTATIONS = ("shorter", "longer", "int8", "negated", "zero", "huge", "nan", "scalar")


def mutated(array: np.ndarray, how: str) -> np.ndarray:
    if how == "shorter":
        if array.ndim == 0:
            return np.zeros(0, dtype=array.dtype)
        return array[:-1] if array.shape[0] > 1 else array[:0]
    if how == "longer":
        return np.concatenate([array, array[:1]]) if array.ndim else np.array([array, array])
    if how == "int8":
        return array.astype(np.int8) if np.issubdtype(array.dtype, np.number) else array
    if how == "scalar":
        return np.array(array.flat[0]) if array.size else np.array(0.0)
    if not np.issubdtype(array.dtype, np.number):
        return array
    if how == "negated":
        return -array
    if how == "zero":
        return np.zeros_like(array)
    if how == "huge":
        return np.full_like(array, 1e300 if np.issubdtype(array.dtype, np.floating) else np.iinfo(array.dtype).max)
    return np.full(array.shape, np.nan)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    runs = tmp_path_factory.mktemp("runs")
    result = in_process(runs, "train-ac", "--config", CONFIGS / "ac-link.toml", "--set", "trials=3")
    assert result.returncode == 0, result.stderr
    return run_dirs(runs, "train-ac")[0]


def test_every_mutated_policy_array_is_refused_or_runs(trained: Path, tmp_path: Path) -> None:
    arrays = dict(np.load(trained / "policy.npz", allow_pickle=False))
    config = load_config(TrainAcConfig, CONFIGS / "ac-link.toml")
    env = env_for(config, horizon=0.2)
    refused = 0
    for name in ("actor", "critic", "lows", "highs", "counts", "widths", "active", "u_max", "input_memory"):
        for how in MUTATIONS:
            path = tmp_path / f"{name}-{how}.npz"
            np.savez(path, **{**arrays, name: mutated(arrays[name], how)})
            try:
                policy = load_policy(path)
            except InputError as error:
                assert str(path) in str(error)
                refused += 1
                continue
            states = rollout(policy, env, np.array(config.trial.start_state)).states  # what loads must run
            assert states.shape == (11, 4), (name, how)
    assert refused >= 40


def test_a_crafted_geometry_is_exit_2_naming_the_file_under_evaluate(trained: Path) -> None:
    policy = trained / "policy.npz"
    arrays = dict(np.load(policy, allow_pickle=False))
    for name, value in (("active", np.zeros(2, dtype=np.int64)), ("active", np.array([40, 40])),
                        ("lows", arrays["lows"][:1]), ("widths", np.zeros(2))):
        np.savez(policy, **{**arrays, name: value})
        # a subprocess: a kernel reading out of bounds would kill it, not the test
        done = subprocess.run([sys.executable, "-m", "segctl.cli", "evaluate", str(trained)], cwd=REPO,
                              capture_output=True, text=True, env={"SEGCTL_RUNS_DIR": str(trained.parents[1]),
                                                                   "PATH": "/usr/bin:/bin"})
        assert done.returncode == 2, (name, done.stderr)
        assert "policy.npz" in done.stderr and "not a usable policy" in done.stderr
    np.savez(policy, **arrays)


def test_a_checkpoint_array_of_another_dtype_is_refused_on_resume(trained: Path) -> None:
    checkpoint = trained / "checkpoint.npz"
    arrays = dict(np.load(checkpoint, allow_pickle=False))
    np.savez(checkpoint, **{**arrays, "critic": arrays["critic"].astype(np.float32)})
    result = in_process(trained.parents[1], "train-ac", "--resume", trained.name, "--set", "trials=4")
    assert result.returncode == 2
    np.savez(checkpoint, **arrays)
    info = json.loads((trained / "run.json").read_text())
    assert info["status"] == "completed"
