"""Where the compiled kernels are kept: a folder per version of the code they are built from, so a
change to a function a kernel calls in another file never leaves that kernel stale."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from conftest import REPO

from segctl.cpu_profile import default_profile
from segctl.kernel_cache import KEPT_VERSIONS, sources_digest, version_folder


def package_copy(tmp_path: Path) -> Path:
    package = tmp_path / "segctl"
    shutil.copytree(REPO / "segctl", package, ignore=shutil.ignore_patterns("__pycache__"))
    return package


def test_the_folder_changes_with_a_callee_and_not_with_the_command_line(tmp_path: Path) -> None:
    package = package_copy(tmp_path)
    before = sources_digest(package)
    assert before == sources_digest(REPO / "segctl")  # contents and names, not where the tree lies
    (package / "cli.py").write_text((package / "cli.py").read_text() + "\n# a new help text\n")
    assert sources_digest(package) == before
    updates = package / "rl" / "kernel" / "updates.py"  # called by run_trial, which lives in another file
    updates.write_text(updates.read_text().replace("def td_error(", "def td_error(  ", 1))
    assert sources_digest(package) != before


def test_a_process_uses_its_version_folder_unless_the_user_named_one(tmp_path: Path) -> None:
    show = [sys.executable, "-c", "import os, segctl; print(os.environ['NUMBA_CACHE_DIR'])"]
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "SEGCTL_CPU_PROFILE")}
    version = sources_digest(REPO / "segctl")
    chosen = subprocess.run(show, cwd=REPO, capture_output=True, text=True, env={**env, "XDG_CACHE_HOME": str(tmp_path)})
    assert chosen.stdout.strip() == str(tmp_path / "segctl" / "kernels" / f"{version}-{default_profile()}")
    # another CPU profile, another folder: two profiles compiling at once never rewrite each other's index
    other = subprocess.run(show, cwd=REPO, capture_output=True, text=True,
                           env={**env, "XDG_CACHE_HOME": str(tmp_path), "SEGCTL_CPU_PROFILE": "native"})
    assert other.stdout.strip() == str(tmp_path / "segctl" / "kernels" / f"{version}-native")
    mine = subprocess.run(show, cwd=REPO, capture_output=True, text=True, env={**env, "NUMBA_CACHE_DIR": str(tmp_path / "x")})
    assert mine.stdout.strip() == str(tmp_path / "x")


def test_only_the_newest_versions_are_kept(tmp_path: Path, monkeypatch) -> None:
    root = tmp_path / "segctl" / "kernels"
    for age in range(KEPT_VERSIONS + 2):
        old = root / f"old{age}"
        old.mkdir(parents=True)
        os.utime(old, (1_000_000 + age, 1_000_000 + age))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    folder = version_folder("native")
    kept = sorted(p.name for p in root.iterdir())
    assert folder.name in kept and len(kept) == KEPT_VERSIONS
    assert "old0" not in kept and "old1" not in kept and "old2" not in kept  # the least recently used went
