"""Where a sweep's study lives: an Optuna journal file in the sweep run, or a database.

The embedded default is Optuna's JournalStorage on `<sweep run>/journal.log` (file locks
make it safe for several processes on one machine). For many machines, any SQLAlchemy URL
Optuna's RDBStorage accepts (`postgresql://user:password@host/db`); such a storage is
probed before a run exists (a connection only: nothing is written to it then) and must answer
within its connect timeout. On a database every running configuration records a heartbeat
(the worker's, sweep/workers.py), and one silent for `stale_seconds` is failed and queued again
(Optuna's RetryHeartbeatStaleTrialCallback), whichever machine notices; on one machine the sweep also
re-queues its dead workers' trials at once.

Outages: every storage call is retried with backoff for `storage_patience_seconds` before the
sweep fails with a message that names the storage (`patient`). A journal line torn by a full
disk is repaired before the journal is opened again (`repair_journal`).
"""

from __future__ import annotations

import errno
import json
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from segctl.errors import InputError, RunFailed, shorten

JOURNAL = "journal.log"
CONNECT_TIMEOUT_S = 5
"""A database silent this long is refused: with the command's start, the user hears within 10 s."""
JOURNAL_LINE_START = b'{"op_code":'
"""How Optuna's journal writes every operation (json.dumps of a dict whose first key is op_code)."""


def redacted(url: str) -> str:
    """The URL with its password hidden (for messages and run files)."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # a malformed URL: show little of it
        return shorten(url.split("@")[-1], 60)


def storage_spec(url: str | None, journal_path: str | None, heartbeat_seconds: int = 20, stale_seconds: int = 90,
                 patience_seconds: float = 120.0) -> dict[str, Any]:
    return {"url": url, "journal": journal_path, "heartbeat_seconds": heartbeat_seconds,
            "stale_seconds": stale_seconds, "patience_seconds": patience_seconds}


def _connect_args(url: str) -> dict[str, Any]:
    return {"connect_timeout": CONNECT_TIMEOUT_S} if url.startswith("postgresql") else {}


def _reason(error: BaseException) -> str:
    return shorten(str(error).splitlines()[0] if str(error) else type(error).__name__, 200, quote=False)


def probe_storage(url: str, must_hold_studies: bool = False) -> None:
    """InputError unless the database answers (and, if asked, already holds Optuna's tables).

    Only a connection and a look at the catalogue: no table and no sqlite file is created, so a
    command refused at this point has written nothing to the storage.
    """
    import sqlalchemy

    try:
        parsed = sqlalchemy.engine.make_url(url)
    except Exception as error:  # noqa: BLE001 - any malformed URL
        raise InputError(f"cannot use the storage {redacted(url)}: {_reason(error)}") from None
    if parsed.get_backend_name() == "sqlite" and parsed.database not in (None, "", ":memory:"):
        database = Path(parsed.database)
        if must_hold_studies and not database.is_file():
            raise InputError(f"no study database at {redacted(url)} (the file {database} does not exist)")
        if not database.parent.is_dir():
            raise InputError(f"cannot use the storage {redacted(url)}: the folder {database.parent} does not exist")
        if not must_hold_studies and not os.access(database if database.is_file() else database.parent, os.W_OK):
            raise InputError(f"cannot use the storage {redacted(url)}: "
                             f"{database if database.is_file() else database.parent} is read-only")
        if not database.is_file():
            return  # Optuna creates it when the sweep starts
    try:
        engine = sqlalchemy.create_engine(url, connect_args=_connect_args(url))
        try:
            with engine.connect():
                holds = sqlalchemy.inspect(engine).has_table("studies")
        finally:
            engine.dispose()
    except Exception as error:  # noqa: BLE001 - sqlalchemy raises many kinds: refused, driver, auth
        raise InputError(f"cannot use the storage {redacted(url)}: {_reason(error)}") from None
    if must_hold_studies and not holds:
        raise InputError(f"{redacted(url)} holds no Optuna study (no study tables)")


def open_storage(spec: dict[str, Any]) -> Any:
    """The Optuna storage of a spec, patient with outages; a malformed or unreachable one is an InputError."""
    import warnings

    import optuna

    # segctl's workers ask and tell and record the heartbeats themselves (workers.WorkerWatch)
    warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed to be used with Study.optimize")
    # heartbeats and their retry callback are Optuna's "experimental" features, chosen on purpose here
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    patience = float(spec.get("patience_seconds", 120.0))
    if spec.get("url") is None:
        from optuna.storages.journal import JournalFileBackend

        journal = spec["journal"]
        return patient(lambda: optuna.storages.JournalStorage(JournalFileBackend(journal)), journal, patience)
    url = spec["url"]

    def make() -> Any:
        return optuna.storages.RDBStorage(
            url, engine_kwargs={"connect_args": _connect_args(url), "pool_pre_ping": True},
            heartbeat_interval=int(spec.get("heartbeat_seconds", 20)), grace_period=int(spec.get("stale_seconds", 90)),
            heartbeat_stale_trial_callback=_retry_stale(max_retry=3),
        )

    try:
        return patient(make, redacted(url), patience)
    except StorageOutage:
        raise
    except Exception as error:  # sqlalchemy raises many kinds: a bad URL, a refused connection, a driver
        raise InputError(f"cannot use the storage {redacted(url)}: {_reason(error)}") from None


def _retry_stale(max_retry: int) -> Any:
    """Optuna's callback that queues a stale trial again: RetryHeartbeatStaleTrialCallback from 4.9 on
    (RetryFailedTrialCallback, its old name, warns there), the old one before."""
    import optuna

    callback = getattr(optuna.storages, "RetryHeartbeatStaleTrialCallback", None) or optuna.storages.RetryFailedTrialCallback
    return callback(max_retry=max_retry)


class StorageOutage(RunFailed):
    """The storage did not answer within the patience, or refused with a fault no wait mends (a
    read-only file, a missing database): the message names it and the error."""


PERMANENT = ("readonly database", "read-only file system", "unable to open database file", "permission denied",
             "file is not a database", "disk image is malformed", "does not exist", "authentication failed",
             "no such table")
"""What a database says of a fault that waiting does not mend (sqlite's and PostgreSQL's words): a
read-only file, a missing database or folder, refused rights, a damaged file."""


CONCURRENT_CREATION = ("pg_type_typname_nsp_index", "pg_class_relname_nsp_index", "already exists")
"""What PostgreSQL says when another connection created the same table a moment before."""


def permanent(error: BaseException) -> BaseException | None:
    """The error (or one it was raised from) in which a database or the file system reports a fault no
    retry can mend; None if there is none (Optuna's own KeyErrors, a missing study or trial, are not)."""
    import sqlite3

    import sqlalchemy.exc

    seen: BaseException | None = error
    while seen is not None:
        if isinstance(seen, OSError) and seen.errno in (errno.EROFS, errno.EACCES, errno.EPERM, errno.ENOENT):
            return seen
        from_database = isinstance(seen, (sqlalchemy.exc.DBAPIError, sqlite3.Error)) or (
            type(seen).__module__.startswith("psycopg"))
        if from_database and any(words in str(seen).lower() for words in PERMANENT):
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


def transient(error: BaseException) -> bool:
    """Whether an error (or one it was raised from) says the storage is unreachable for now: a
    permanent fault (`permanent`) never is, though sqlite reports both as OperationalError."""
    import sqlalchemy.exc

    if permanent(error) is not None:
        return False
    seen: BaseException | None = error
    while seen is not None:
        if isinstance(seen, (sqlalchemy.exc.OperationalError, sqlalchemy.exc.InterfaceError,
                             sqlalchemy.exc.DisconnectionError, sqlalchemy.exc.TimeoutError)):
            return True
        if isinstance(seen, sqlalchemy.exc.DBAPIError) and seen.connection_invalidated:
            return True
        # two machines creating Optuna's tables in an empty database at once: the later one's CREATE
        # collides with the earlier one's in PostgreSQL's catalogue (a duplicate type or relation name,
        # or a table "already exists"); a second try finds the tables made
        if isinstance(seen, (sqlalchemy.exc.IntegrityError, sqlalchemy.exc.ProgrammingError)) and any(
                words in str(seen) for words in CONCURRENT_CREATION):
            return True
        # (a full disk is not waited for: it stays full; the sweep stops and resumes once space is freed)
        if isinstance(seen, OSError) and seen.errno in (errno.EIO, errno.EAGAIN, errno.ESTALE, errno.ECONNREFUSED,
                                                        errno.ECONNRESET):
            return True
        if type(seen).__module__.startswith("psycopg") and type(seen).__name__ in ("OperationalError", "AdminShutdown"):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


_retrying = threading.local()  # a storage method that calls another retries once, at the outer call


def patient(make: Callable[[], Any], name: str, patience: float) -> Any:
    """A storage from `make()` whose every method retries transient errors for `patience` seconds.

    The methods are wrapped on the instance, so the storage keeps its class (Optuna checks
    isinstance for heartbeats) and a method calling another retries only at the outer call.
    """
    storage = retry(make, name, patience)()
    for attribute in dir(storage):
        if attribute.startswith("__") or attribute in ("remove_session",):
            continue
        method = getattr(type(storage), attribute, None)
        if callable(method) and not isinstance(method, type):
            setattr(storage, attribute, retry(getattr(storage, attribute), name, patience))
    return storage


def retry(function: Callable[..., Any], name: str, patience: float) -> Callable[..., Any]:
    def call(*args: Any, **kwargs: Any) -> Any:
        if getattr(_retrying, "active", False):
            return function(*args, **kwargs)
        deadline, delay = time.monotonic() + patience, 0.25
        _retrying.active = True
        try:
            while True:
                try:
                    return function(*args, **kwargs)
                except Exception as error:
                    fault = permanent(error)
                    if fault is not None:
                        raise StorageOutage(f"cannot use the storage {name}: {_reason(fault)}") from None
                    if not transient(error):
                        raise
                    if time.monotonic() + delay > deadline:
                        raise StorageOutage(f"the storage {name} has not answered for {patience:g} s "
                                            f"(storage_patience_seconds): {_reason(error)}") from None
                    time.sleep(delay)
                    delay = min(2 * delay, 5.0)
        finally:
            _retrying.active = False

    return call


def repair_journal(path: Path) -> int:
    """Mend lines of an Optuna journal torn by a failed write (a full disk); the number mended.

    A torn write leaves part of a line without its newline, and the next process's write is
    glued after it: such a line keeps its last complete operation, and a torn last line is
    dropped. The original is kept beside it as journal.log.torn-<time> when anything changed.
    """
    if not path.is_file():
        return 0
    content = path.read_bytes()
    lines = content.split(b"\n")
    tail = lines.pop()  # after the last newline: empty, or a torn last write
    mended, kept = int(bool(tail)), []
    for line in lines:
        try:
            json.loads(line)
            kept.append(line)
            continue
        except ValueError:
            pass
        mended += 1
        start = line.rfind(JOURNAL_LINE_START)
        while start > 0:
            try:
                json.loads(line[start:])
                kept.append(line[start:])
                break
            except ValueError:
                start = line.rfind(JOURNAL_LINE_START, 0, start)
    if not mended:
        return 0
    from segctl.files import write_bytes_atomic

    (path.parent / f"{path.name}.torn-{int(time.time())}").write_bytes(content)
    write_bytes_atomic(path, b"".join(line + b"\n" for line in kept))
    return mended


def load_study(spec: dict[str, Any], name: str) -> Any:
    """An existing study (InputError if the storage holds none of that name)."""
    import optuna

    if spec.get("url") is not None:
        probe_storage(spec["url"], must_hold_studies=True)
    storage = open_storage(spec)
    try:
        return optuna.load_study(study_name=name, storage=storage)
    except KeyError:
        names = [s.study_name for s in optuna.get_all_study_summaries(storage)][:10]
        raise InputError(f"no study {shorten(name)} in {redacted(spec['url'] or spec['journal'])} "
                         f"(it holds: {', '.join(names) or 'none'})") from None
