"""A command's inputs in the run store: a data file, a completed run, a usable run."""

from __future__ import annotations

from pathlib import Path

from segctl.errors import InputError
from segctl.files import path_exists
from segctl.runs import Run, resolve_run, run_problem


def data_file(root: Path, reference: str) -> tuple[Path, str | None]:
    """A data.h5 from a collect run reference, or a direct path to an HDF5 file (and the run's id)."""
    candidate = Path(reference)
    if candidate.suffix in (".h5", ".hdf5") or (path_exists(candidate) and not path_exists(candidate / "run.json")):
        return candidate, None  # read_data reports a missing or bad file
    run = usable_run(root, reference, "collect")
    require_completed(run)
    return run.artifact("data.h5"), run.id


def usable_run(root: Path, reference: str, command: str | tuple[str, ...] | None = None) -> Run:
    """A run whose run.json, config.json and summary.json are readable (InputError naming what is not)."""
    run = resolve_run(root, reference, command)
    problem = run_problem(run.path)
    if problem:
        raise InputError(f"run {run.id} is damaged: {problem}")
    return run


def require_completed(run: Run) -> None:
    status = run.info().get("status")
    if status != "completed":
        raise InputError(f"run {run.id} is {status}, not completed")
