"""The library settings every segctl process starts with (segctl/threads.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from conftest import REPO

from segctl.cpu_profile import PROFILES, chosen_profile

SHOW = "import json, os, segctl; print(json.dumps({k: os.environ.get(k) for k in ('MKL_CBWR', 'MKL_DYNAMIC', 'OMP_DYNAMIC')}))"


def settings(**environment: str) -> dict[str, str | None]:
    env = {k: v for k, v in os.environ.items() if k not in ("MKL_CBWR", "MKL_DYNAMIC", "OMP_DYNAMIC")}
    done = subprocess.run([sys.executable, "-c", SHOW], cwd=REPO, env={**env, **environment}, capture_output=True,
                          text=True, check=True)
    return json.loads(done.stdout)


def test_a_segctl_process_fixes_mkl_and_openmp_for_reproducible_sums() -> None:
    branch = PROFILES[chosen_profile()].get("MKL_CBWR", "AUTO")  # the CPU profile's branch, else AUTO
    assert settings() == {"MKL_CBWR": branch, "MKL_DYNAMIC": "FALSE", "OMP_DYNAMIC": "FALSE"}
    assert settings(SEGCTL_CPU_PROFILE="native")["MKL_CBWR"] == "AUTO"


def test_a_users_own_setting_is_kept() -> None:
    assert settings(MKL_CBWR="COMPATIBLE")["MKL_CBWR"] == "COMPATIBLE"
