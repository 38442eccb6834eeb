"""The run store: one directory per command invocation (architecture.md, "The run store").

    <root>/<command>/<UTC timestamp>-<short random>/
        run.json  config.json  metrics.jsonl  summary.json  artifacts...

Directories are claimed with an exclusive mkdir; rewritten files go through a temp file
and a rename, so a reader never sees half a file and a crash never loses a finished one.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import platform
import secrets
import shutil
import socket
import subprocess
import sys
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from segctl.errors import InputError, SegctlError

RUN_FORMAT = 1
"""Version of run.json's layout; readers refuse others."""

COMMANDS = ("collect", "train-sae", "train-ac", "evaluate", "report")
STATUSES = ("running", "completed", "failed", "interrupted")
_PACKAGES = ("numpy", "scipy", "numba", "h5py", "pydantic", "gymnasium", "torch", "typer", "rich")


def runs_root(runs_dir: Path | str | None = None) -> Path:
    """`--runs-dir`, else $SEGCTL_RUNS_DIR, else ./runs."""
    if runs_dir is not None:
        return Path(runs_dir)
    return Path(os.environ.get("SEGCTL_RUNS_DIR", "runs"))


def now_utc() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON to a temp file beside `path`, fsync it and rename it into place."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(3)}.tmp")
    with open(tmp, "w") as handle:
        json.dump(data, handle, indent=2, allow_nan=False, default=_json_default)
        handle.write("\n")
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def _json_default(value: Any) -> Any:
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def read_json(path: Path) -> Any:
    with open(path) as handle:
        return json.load(handle)


def _git_state() -> tuple[str | None, bool | None]:
    source = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=source, capture_output=True, text=True, timeout=5
        )
        if commit.returncode != 0:
            return None, None
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=source, capture_output=True, text=True, timeout=5,
        )
        return commit.stdout.strip(), bool(dirty.stdout.strip())
    except (OSError, subprocess.SubprocessError):
        return None, None


def _package_versions() -> dict[str, str | None]:
    versions: dict[str, str | None] = {}
    for name in _PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def _segctl_version() -> str:
    try:
        return metadata.version("segctl")
    except metadata.PackageNotFoundError:
        return "unknown"


@dataclass
class Run:
    """A claimed run directory and the files in it."""

    path: Path

    @property
    def id(self) -> str:
        return self.path.name

    @property
    def command(self) -> str:
        return self.path.parent.name

    def artifact(self, name: str) -> Path:
        return self.path / name

    def info(self) -> dict[str, Any]:
        return load_run_info(self.path)

    def config(self) -> dict[str, Any]:
        return read_json(self.path / "config.json")

    def summary(self) -> dict[str, Any] | None:
        path = self.path / "summary.json"
        return read_json(path) if path.exists() else None

    def log_metrics(self, record: dict[str, Any]) -> None:
        """Append one JSON line to metrics.jsonl and flush it to disk."""
        line = json.dumps(record, allow_nan=False, default=_json_default)
        with open(self.path / "metrics.jsonl", "a") as handle:
            handle.write(line + "\n")
            handle.flush()
            os.fsync(handle.fileno())

    def metrics(self) -> list[dict[str, Any]]:
        """The metrics lines; a torn last line (a killed writer) is dropped."""
        path = self.path / "metrics.jsonl"
        if not path.exists():
            return []
        records = []
        for line in path.read_text().splitlines():
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError:
                break
        return records

    def keep_metrics(self, count: int) -> None:
        """Keep only the first `count` metrics lines (on resume: those up to the checkpoint)."""
        kept = self.metrics()[:count]
        tmp = self.path / ".metrics.jsonl.tmp"
        tmp.write_text("".join(json.dumps(r, allow_nan=False, default=_json_default) + "\n" for r in kept))
        tmp.replace(self.path / "metrics.jsonl")

    def write_summary(self, summary: dict[str, Any]) -> None:
        write_json_atomic(self.path / "summary.json", summary)

    def update_info(self, **changes: Any) -> None:
        info = self.info()
        info.update(changes)
        write_json_atomic(self.path / "run.json", info)

    def finish(self, status: str, error: str | None = None) -> bool:
        """Record the final status (completed, failed or interrupted); False if it could not be written."""
        try:
            self.update_info(status=status, finished=now_utc(), error=error)
        except OSError:
            return False
        return True


def claim_run(
    root: Path,
    command: str,
    config: dict[str, Any],
    argv: list[str],
    seed: int | None,
    parents: list[str] | None = None,
) -> Run:
    """Create a fresh run directory with run.json (status running) and config.json."""
    parent_dir = root / command
    try:
        parent_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise InputError(f"cannot create the runs directory {parent_dir}: {error.strerror}") from None
    for _ in range(100):
        stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%S.%f")[:-3]  # ms: ids sort by time
        path = parent_dir / f"{stamp}-{secrets.token_hex(3)}"
        try:
            path.mkdir()  # exclusive: fails if another process took the name
            break
        except FileExistsError:
            continue
        except OSError as error:
            raise InputError(f"cannot create a run in {parent_dir}: {error.strerror}") from None
    else:
        raise InputError(f"could not claim a run directory in {parent_dir}")
    commit, dirty = _git_state()
    info = {
        "format": RUN_FORMAT,
        "id": path.name,
        "command": command,
        "argv": argv,
        "status": "running",
        "started": now_utc(),
        "finished": None,
        "error": None,
        "segctl_version": _segctl_version(),
        "git_commit": commit,
        "git_dirty": dirty,
        "python": sys.version.split()[0],
        "packages": _package_versions(),
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "pid": os.getpid(),
        "seed": seed,
        "parents": parents or [],
    }
    # Fill a hidden staging folder, then rename it onto the (empty) claimed one: readers
    # see an empty folder (skipped) or a complete run, never half of one.
    staging = parent_dir / f".{path.name}.staging"
    try:
        staging.mkdir()
        write_json_atomic(staging / "config.json", config)
        write_json_atomic(staging / "run.json", info)
        os.replace(staging, path)
    except OSError as error:  # a full disk or a read-only store: leave nothing half-made
        shutil.rmtree(staging, ignore_errors=True)
        shutil.rmtree(path, ignore_errors=True)
        raise SegctlError(f"cannot write a run in {parent_dir}: {error.strerror or error}") from None
    return Run(path)


def load_run_info(path: Path) -> dict[str, Any]:
    """run.json of a run directory, refusing unknown formats."""
    file = path / "run.json"
    try:
        info = read_json(file)
    except FileNotFoundError:
        raise InputError(f"{path} is not a segctl run (no run.json)") from None
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise InputError(f"{file} is corrupt (not JSON)") from None
    if not isinstance(info, dict) or info.get("format") != RUN_FORMAT:
        found = info.get("format") if isinstance(info, dict) else None
        raise InputError(f"{file} has run format {found!r}; this segctl reads format {RUN_FORMAT}")
    return info


def is_stale(info: dict[str, Any]) -> bool:
    """A run still marked running whose process is gone (on this host)."""
    if info.get("status") != "running" or info.get("host") != socket.gethostname():
        return False
    pid = info.get("pid")
    if not isinstance(pid, int):
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return _is_zombie(pid)


def _is_zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[-1].startswith("Z")
    except OSError:
        return False


def display_status(info: dict[str, Any]) -> str:
    return "stale" if is_stale(info) else str(info.get("status"))


def iter_run_dirs(root: Path, command: str | None = None) -> list[Path]:
    """Run directories of one command (or all), oldest first by id."""
    commands = [command] if command else COMMANDS
    found: list[Path] = []
    for name in commands:
        folder = root / name
        if folder.is_dir():
            found.extend(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".") and not _being_claimed(p))
    return sorted(found, key=lambda p: p.name)


def _being_claimed(path: Path) -> bool:
    """An empty run folder: claimed by a process that is still writing its first files."""
    if (path / "run.json").exists():
        return False
    try:
        return not any(path.iterdir())
    except OSError:
        return False


def resolve_run(root: Path, reference: str, command: str | tuple[str, ...] | None = None) -> Run:
    """A run from a path, an id, a unique id prefix, or `latest` (newest completed run).

    `command` restricts which kind of run is acceptable; a run of another kind is an error.
    """
    wanted = (command,) if isinstance(command, str) else command
    candidate = Path(reference)
    if reference != "latest" and (candidate / "run.json").exists():
        run = Run(candidate)
    elif reference == "latest":
        candidates = [p for name in (wanted or COMMANDS) for p in iter_run_dirs(root, name)]
        completed = sorted(
            (p for p in candidates if _safe_status(p) == "completed"), key=lambda p: p.name
        )
        if not completed:
            kind = " or ".join(wanted) if wanted else "any"
            raise InputError(f"no completed {kind} run in {root}")
        run = Run(completed[-1])
    else:
        matches = [p for p in iter_run_dirs(root) if p.name.startswith(reference)]
        exact = [p for p in matches if p.name == reference]
        if exact:
            matches = exact
        if not matches:
            raise InputError(f"no run matches {reference!r} (looked in {root})")
        if len(matches) > 1:
            names = ", ".join(f"{p.parent.name}/{p.name}" for p in matches[:5])
            raise InputError(f"run reference {reference!r} is ambiguous: {names}")
        run = Run(matches[0])
    info = run.info()
    if wanted and info.get("command") not in wanted:
        raise InputError(
            f"run {run.id} is a {info.get('command')} run; expected {' or '.join(wanted)}"
        )
    return run


def _safe_status(path: Path) -> str | None:
    try:
        return load_run_info(path).get("status")
    except InputError:
        return None
