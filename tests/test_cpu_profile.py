"""The CPU profile (segctl/cpu_profile.py): what each profile pins, what run.json records, and a refusal."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from conftest import REPO, in_process, run_dirs

from segctl.cpu_profile import runs_here, cpu_flags

SHOW = "import segctl, numpy, json; from segctl import cpu_profile; print(json.dumps(cpu_profile.current()))"


def current(profile: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE")}
    done = subprocess.run([sys.executable, "-c", SHOW], cwd=REPO, env={**env, "SEGCTL_CPU_PROFILE": profile},
                          capture_output=True, text=True, check=True)
    return json.loads(done.stdout)


@pytest.mark.skipif(not runs_here("x86-64-v3", cpu_flags()), reason="an x86-64 CPU with AVX2 and FMA")
def test_each_profile_pins_numpy_and_openblas() -> None:
    v3, v2 = current("x86-64-v3"), current("x86-64-v2")
    assert v3["profile"] == "x86-64-v3" and v3["numpy_simd"] == "X86_V3" and "Haswell" in v3["blas"][0]
    assert v2["numpy_simd"] == "baseline" and "Nehalem" in v2["blas"][0]


def test_an_unknown_profile_is_refused_before_any_command() -> None:
    env = {**os.environ, "SEGCTL_CPU_PROFILE": "pentium"}
    done = subprocess.run([sys.executable, "-m", "segctl.cli", "runs", "list"], cwd=REPO, env=env,
                          capture_output=True, text=True)
    assert done.returncode == 2 and "SEGCTL_CPU_PROFILE='pentium' is not a CPU profile" in done.stderr
    # and before compiling kernels for it (scripts/setup.sh's SEGCTL_WARM_PROFILES)
    warm = subprocess.run([sys.executable, "-m", "segctl.warm"], cwd=REPO, env=env, capture_output=True, text=True)
    assert warm.returncode == 2 and "SEGCTL_CPU_PROFILE='pentium' is not a CPU profile" in warm.stderr


def test_run_json_records_the_cpu_profile(runs_dir) -> None:
    result = in_process(runs_dir, "train-ac", "--config", REPO / "configs" / "ac-link.toml", "--set", "trials=1")
    assert result.returncode == 0, result.stderr
    (run,) = run_dirs(runs_dir, "train-ac")
    cpu = json.loads((run / "run.json").read_text())["cpu"]
    assert {"profile", "cpu", "numpy_simd", "blas", "numba_target"} <= cpu.keys()
