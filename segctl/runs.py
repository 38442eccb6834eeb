"""The run store: one directory per command invocation (architecture.md, "The run store").

    <root>/<command>/<UTC timestamp>-<short random>/
        run.json  config.json  metrics.jsonl  summary.json  artifacts...

Directories are claimed with an exclusive mkdir; rewritten files go through a temp file
and a rename, so a reader never sees half a file and a crash never loses a finished one.
"""

from __future__ import annotations

import datetime as dt
import fcntl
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

from segctl import cpu_profile
from segctl.errors import InputError, StoreError, shorten
from segctl.files import (
    append_line,
    describe_os_error,
    json_line,
    path_exists,
    read_json,
    replace_durably,
    short_path,
    sync_file,
    write_json_atomic,
    write_text_atomic,
)

RUN_FORMAT = 1
"""Version of run.json's layout; readers refuse others."""

COMMANDS = ("collect", "train-sae", "train-ac", "evaluate", "report", "sweep")
STATUSES = ("running", "completed", "failed", "interrupted")
_PACKAGES = ("numpy", "scipy", "numba", "h5py", "pydantic", "gymnasium", "torch", "typer", "rich")


def runs_root(runs_dir: Path | str | None = None) -> Path:
    """`--runs-dir`, else $SEGCTL_RUNS_DIR, else ./runs."""
    if runs_dir is not None and str(runs_dir) != "":
        return Path(runs_dir)
    return Path(os.environ.get("SEGCTL_RUNS_DIR", "").strip() or "runs")  # set but empty: the default


def now_utc() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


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

    def preset(self) -> str | None:
        """The file name of the preset the run was started from (`--config`, as run.json's argv has it)."""
        argv = self.info().get("argv") or []
        return Path(str(argv[argv.index("--config") + 1])).name if "--config" in argv[:-1] else None

    def artifact(self, name: str) -> Path:
        return self.path / name

    def info(self) -> dict[str, Any]:
        return load_run_info(self.path)

    def config(self) -> dict[str, Any]:
        return read_json(self.path / "config.json", f"config.json of run {self.id}:")

    def write_config(self, config: dict[str, Any]) -> None:
        write_json_atomic(self.path / "config.json", config)

    def summary(self) -> dict[str, Any] | None:
        path = self.path / "summary.json"
        return read_json(path, f"summary.json of run {self.id}:") if path_exists(path) else None

    def log_metrics(self, record: dict[str, Any], durable: bool = True) -> None:
        """Append one JSON line to metrics.jsonl, flushed (and, if `durable`, fsynced)."""
        append_line(self.path / "metrics.jsonl", json_line(record), durable)

    def sync_metrics(self) -> None:
        """fsync metrics.jsonl: lines logged without `durable` reach the disk before a checkpoint."""
        if path_exists(self.path / "metrics.jsonl"):
            sync_file(self.path / "metrics.jsonl")

    def metrics(self) -> list[dict[str, Any]]:
        """The metrics records up to the first that is not one (a torn last line, garbage)."""
        path = self.path / "metrics.jsonl"
        try:
            raw = path.read_bytes()
        except FileNotFoundError:
            return []
        except OSError as error:
            raise InputError(f"cannot read metrics.jsonl of run {self.id}: {describe_os_error(error)}") from None
        records = []
        for line in raw.split(b"\n"):
            try:
                record = json.loads(line.decode())
            except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
                break
            if not isinstance(record, dict):
                break
            records.append(record)
        return records

    def keep_metrics(self, count: int) -> None:
        """Keep only the first `count` metrics lines (on resume: those up to the checkpoint)."""
        kept = self.metrics()[:count]
        write_text_atomic(self.path / "metrics.jsonl", "".join(json_line(r) + "\n" for r in kept))

    def write_summary(self, summary: dict[str, Any]) -> None:
        write_json_atomic(self.path / "summary.json", summary)

    def update_info(self, **changes: Any) -> None:
        info = self.info()
        info.update(changes)
        write_json_atomic(self.path / "run.json", info)

    def finish(self, status: str, error: str | None = None) -> bool:
        """Record the final status (completed, failed or interrupted); False if it could not be written.

        A completed run also records the size of each of its artifacts, so a later truncated or
        deleted artifact shows the run as damaged (`run_problem`), and `latest` passes it by.
        """
        try:
            extra = {"artifacts": self.artifact_sizes()} if status == "completed" else {}
            self.update_info(status=status, finished=now_utc(), error=error, **extra)
        except (OSError, InputError):
            return False
        return True


    def artifact_sizes(self) -> dict[str, int]:
        """Bytes of each artifact: the run's files but its own records and hidden temp files."""
        own = {"run.json", "config.json", "metrics.jsonl", "summary.json", LOCK_FILE}
        return {p.name: p.stat().st_size for p in sorted(self.path.iterdir())
                if p.is_file() and p.name not in own and not p.name.startswith(".")}


LOCK_FILE = "lock"


class RunLock:
    """An OS lock (flock) on a run's lock file: only its holder may change the run.

    The kernel drops the lock when the holding process dies, however it dies, so a lock
    that can be taken means nobody is changing the run (unlike a pid, which is reused).
    """

    def __init__(self, directory: Path):
        self.directory = directory
        self._fd: int | None = None
        self._announced = False

    def acquire(self, run_id: str) -> RunLock:
        """Take the lock or refuse (InputError naming the holder); writes nothing yet."""
        fd = os.open(self.directory / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another segctl process (preparing a resume)"
            os.close(fd)
            raise InputError(f"run {run_id} is being changed by {holder}; wait for it to end or stop it") from None
        self._fd = fd
        return self

    def announce(self) -> None:
        """Write who holds the lock, once the run is really being changed (a refused resume changes nothing)."""
        if self._fd is not None:
            os.ftruncate(self._fd, 0)
            os.pwrite(self._fd, f"pid {os.getpid()} on {socket.gethostname()} since {now_utc()}".encode(), 0)
            self._announced = True

    def release(self) -> None:
        if self._fd is not None:
            if self._announced:
                try:
                    os.ftruncate(self._fd, 0)  # no stale holder is named after this
                except OSError:
                    pass
            os.close(self._fd)  # closing drops the flock
            self._fd = None


def lock_held(directory: Path) -> bool | None:
    """Whether a live process holds the run's lock (None: the run has no lock file)."""
    try:
        fd = os.open(directory / LOCK_FILE, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def claim_run(
    root: Path,
    command: str,
    config: dict[str, Any],
    argv: list[str],
    seed: int | None,
    parents: list[str] | None = None,
) -> tuple[Run, RunLock]:
    """Create a fresh run directory with run.json (status running), config.json and its held lock."""
    parent_dir = root / command
    try:
        parent_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise InputError(f"cannot create the runs directory {short_path(parent_dir)}: {error.strerror}") from None
    for _ in range(100):
        stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%S.%f")[:-3]  # ms: ids sort by time
        path = parent_dir / f"{stamp}-{secrets.token_hex(3)}"
        try:
            path.mkdir()  # exclusive: fails if another process took the name
            break
        except FileExistsError:
            continue
        except OSError as error:
            raise InputError(f"cannot create a run in {short_path(parent_dir)}: {error.strerror}") from None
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
        "cpu": cpu_profile.current(),  # why another machine's numbers may differ (docs/reproducibility.md)
        "pid": os.getpid(),
        "seed": seed,
        "parents": parents or [],
    }
    # Fill a hidden staging folder, then rename it onto the (empty) claimed one: readers
    # see an empty folder (skipped) or a complete run, never half of one.
    # The lock is taken in the staging folder and moves with it: the run is never visible unlocked.
    staging = parent_dir / f".{path.name}.staging"
    lock = RunLock(staging)
    try:
        staging.mkdir()
        lock.acquire(path.name).announce()
        write_json_atomic(staging / "config.json", config)
        write_json_atomic(staging / "run.json", info)
        replace_durably(staging, path)
    except OSError as error:  # a full disk or a read-only store: leave nothing half-made
        lock.release()
        shutil.rmtree(staging, ignore_errors=True)
        shutil.rmtree(path, ignore_errors=True)
        raise StoreError(f"cannot write a run in {parent_dir}: {describe_os_error(error)}") from None
    lock.directory = path
    return Run(path), lock


_INFO_TYPES: dict[str, tuple[type, ...]] = {
    "id": (str,), "command": (str,), "status": (str,), "started": (str,), "host": (str,), "pid": (int,),
    "parents": (list,), "argv": (list,), "finished": (str, type(None)), "error": (str, type(None)),
    "seed": (int, type(None)),
}


def load_run_info(path: Path) -> dict[str, Any]:
    """run.json of a run directory, checked field by field; anything else is an InputError saying what."""
    file = path / "run.json"
    if not path_exists(file):
        raise InputError(f"{path} is not a segctl run (no run.json)")
    info = read_json(file, "run file")
    if info.get("format") != RUN_FORMAT:
        raise InputError(f"{file} has run format {info.get('format')!r}; this segctl reads format {RUN_FORMAT}")
    for key, types in _INFO_TYPES.items():
        if key in info and (not isinstance(info[key], types) or isinstance(info[key], bool)):
            raise InputError(f"{file} is damaged: {key!r} is {type(info[key]).__name__}, expected {types[0].__name__}")
    if info.get("status") not in STATUSES:
        raise InputError(f"{file} is damaged: status {str(info.get('status'))[:40]!r} is none of {', '.join(STATUSES)}")
    if not all(isinstance(parent, str) for parent in info.get("parents", [])):
        raise InputError(f"{file} is damaged: parents must be run ids")
    return info


def run_problem(path: Path) -> str | None:
    """Why a run directory cannot be used (its run.json, config.json or summary.json), or None."""
    try:
        info = load_run_info(path)
        Run(path).config()
        if info["status"] == "completed" and Run(path).summary() is None:
            return "completed but summary.json is missing"
        Run(path).summary()
    except InputError as error:
        return str(error)
    return None


def artifact_problem(path: Path) -> str | None:
    """Which artifact of a completed run is missing or no longer the size it was written with, or None.

    A cheap look (no file is read), for choosing `latest`; a named run's artifacts are checked by
    their readers, which say what exactly is wrong.
    """
    try:
        recorded = load_run_info(path).get("artifacts") or {}
    except InputError as error:
        return str(error)
    for name, size in recorded.items() if isinstance(recorded, dict) else ():
        try:
            found = (path / str(name)).stat().st_size
        except OSError:
            return f"its artifact {name} is missing"
        if found != size:
            return f"its artifact {name} has {found} bytes, not the {size} it was written with"
    return None


def is_stale(info: dict[str, Any], path: Path | None = None) -> bool:
    """A run still marked running whose process is gone (on this host): its lock is free."""
    if info.get("status") != "running" or info.get("host") != socket.gethostname():
        return False
    held = lock_held(path) if path is not None else None
    if held is not None:
        return not held
    pid = info.get("pid")
    return not isinstance(pid, int) or not process_alive(pid)


def process_alive(pid: int) -> bool:
    """Whether process `pid` of this host runs (a zombie, dead but not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return not _is_zombie(pid)


def _is_zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[-1].startswith("Z")
    except OSError:
        return False


def display_status(info: dict[str, Any], path: Path | None = None) -> str:
    return "stale" if is_stale(info, path) else str(info.get("status"))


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
    if reference != "latest" and path_exists(candidate / "run.json"):
        run = Run(candidate)
    elif reference == "latest":
        candidates = sorted((p for name in (wanted or COMMANDS) for p in iter_run_dirs(root, name)), key=lambda p: p.name)
        # newest first; a damaged run is skipped, never chosen and never fatal
        usable = (p for p in reversed(candidates)
                  if _safe_status(p) == "completed" and run_problem(p) is None and artifact_problem(p) is None)
        newest = next(usable, None)
        if newest is None:
            kind = " or ".join(wanted) if wanted else "any"
            raise InputError(f"no completed {kind} run in {root}")
        run = Run(newest)
    else:
        matches = [p for p in iter_run_dirs(root) if p.name.startswith(reference)]
        exact = [p for p in matches if p.name == reference]
        if exact:
            matches = exact
        if not matches:
            raise InputError(f"no run matches {shorten(reference)} (looked in {root})")
        if len(matches) > 1:
            names = ", ".join(f"{p.parent.name}/{p.name}" for p in matches[:5])
            raise InputError(f"run reference {shorten(reference)} is ambiguous: {names}")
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
