"""The run store: claiming, references, stale runs, format versions, `runs list/show`."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from segctl.errors import InputError
from segctl.files import write_json_atomic
from segctl.runs import RunLock, claim_run, display_status, resolve_run


def make_run(root: Path, command: str = "collect", status: str = "completed") -> Path:
    run, lock = claim_run(root, command, {"seed": 0}, ["test"], 0)
    if status != "running":
        run.write_summary({"seconds": 0.0})
        run.finish(status)
    lock.release()  # as when the claiming process ends
    return run.path


def test_claims_are_distinct_and_complete(runs_dir: Path) -> None:
    paths = {make_run(runs_dir) for _ in range(20)}
    assert len(paths) == 20
    for path in paths:
        assert json.loads((path / "run.json").read_text())["status"] == "completed"


def test_references_by_path_id_prefix_and_latest(runs_dir: Path) -> None:
    first = make_run(runs_dir)
    second = make_run(runs_dir)
    make_run(runs_dir, status="failed")
    assert resolve_run(runs_dir, str(first)).path == first
    assert resolve_run(runs_dir, first.name).path == first
    unique = next(
        first.name[:n] for n in range(1, len(first.name) + 1)
        if not second.name.startswith(first.name[:n])
    )
    assert resolve_run(runs_dir, unique).path == first
    assert resolve_run(runs_dir, "latest", "collect").path == second  # newest *completed*
    with pytest.raises(InputError, match="ambiguous"):
        resolve_run(runs_dir, first.name[:4])
    with pytest.raises(InputError, match="no run matches"):
        resolve_run(runs_dir, "nope")
    with pytest.raises(InputError, match="is a collect run; expected train-ac"):
        resolve_run(runs_dir, first.name, "train-ac")


def test_dead_running_run_is_stale(runs_dir: Path) -> None:
    path = make_run(runs_dir, status="running")
    info = json.loads((path / "run.json").read_text())
    assert display_status(info) == "running"  # without its folder: by pid, and this process is alive
    info["pid"] = 2**22 + 12345  # no such process
    write_json_atomic(path / "run.json", info)
    assert display_status(info) == "stale"


def test_a_run_is_live_while_its_lock_is_held(runs_dir: Path) -> None:
    run, lock = claim_run(runs_dir, "collect", {"seed": 0}, ["test"], 0)
    info = json.loads((run.path / "run.json").read_text())
    info["pid"] = 2**22 + 12345  # a pid says nothing: the lock decides
    assert display_status(info, run.path) == "running"
    assert "pid" in (run.path / "lock").read_text()  # the holder is named
    with pytest.raises(InputError, match="is being changed by pid"):
        RunLock(run.path).acquire(run.id)
    lock.release()
    assert display_status(info, run.path) == "stale"
    assert (run.path / "lock").read_text() == ""  # no stale holder is named after the release
    RunLock(run.path).acquire(run.id).release()


def test_unknown_format_is_refused(runs_dir: Path) -> None:
    path = make_run(runs_dir)
    info = json.loads((path / "run.json").read_text())
    info["format"] = 99
    write_json_atomic(path / "run.json", info)
    with pytest.raises(InputError, match="format 99"):
        resolve_run(runs_dir, path.name)


def test_runs_list_and_show_through_the_cli(segctl, runs_dir: Path) -> None:
    segctl("collect", "--set", "duration=1", check=True)
    stale = make_run(runs_dir, status="running")
    info = json.loads((stale / "run.json").read_text())
    info["pid"] = 2**22 + 12345
    write_json_atomic(stale / "run.json", info)
    listing = segctl("runs", "list", check=True).stdout
    assert "stale" in listing and "completed" in listing and "tracking_rms=" in listing
    shown = segctl("runs", "show", "latest", check=True).stdout
    assert "tracking_rms" in shown and "lineage" in shown and '"duration": 1' in shown
    missing = segctl("runs", "show", "zzz")
    assert missing.returncode == 2 and "no run matches 'zzz'" in missing.stderr
