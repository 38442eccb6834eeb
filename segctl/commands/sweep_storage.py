"""Where a sweep's study lives: an Optuna journal file in the sweep run, or a database.

The embedded default is Optuna's JournalStorage on `<sweep run>/journal.log` (file locks
make it safe for several processes on one machine). For many machines, any SQLAlchemy URL
Optuna's RDBStorage accepts (`postgresql://user:password@host/db`); such a storage is
checked before a run exists and must answer within its connect timeout. A database keeps
a heartbeat per trial, so a configuration whose machine died is retried (Optuna's
RetryFailedTrialCallback); on one machine the sweep itself re-queues its dead workers' trials.
"""

from __future__ import annotations

from typing import Any

from segctl.errors import InputError, shorten

JOURNAL = "journal.log"
CONNECT_TIMEOUT_S = 8


def redacted(url: str) -> str:
    """The URL with its password hidden (for messages and run files)."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # a malformed URL: show little of it
        return shorten(url.split("@")[-1], 60)


def storage_spec(url: str | None, journal_path: str | None) -> dict[str, Any]:
    return {"url": url, "journal": journal_path}


def open_storage(spec: dict[str, Any]) -> Any:
    """The Optuna storage of a spec; an unreachable or malformed database is an InputError naming it."""
    import optuna

    if spec.get("url") is None:
        from optuna.storages.journal import JournalFileBackend

        return optuna.storages.JournalStorage(JournalFileBackend(spec["journal"]))
    url = spec["url"]
    connect_args = {"connect_timeout": CONNECT_TIMEOUT_S} if url.startswith("postgresql") else {}
    try:
        return optuna.storages.RDBStorage(
            url, engine_kwargs={"connect_args": connect_args, "pool_pre_ping": True},
            heartbeat_interval=20, grace_period=90,
            heartbeat_stale_trial_callback=optuna.storages.RetryFailedTrialCallback(max_retry=3),
        )
    except Exception as error:  # sqlalchemy raises many kinds: a bad URL, a refused connection, a driver
        reason = shorten(str(error).splitlines()[0] if str(error) else type(error).__name__, 200, quote=False)
        raise InputError(f"cannot use the storage {redacted(url)}: {reason}") from None


def load_study(spec: dict[str, Any], name: str) -> Any:
    """An existing study (InputError if the storage holds none of that name)."""
    import optuna

    storage = open_storage(spec)
    try:
        return optuna.load_study(study_name=name, storage=storage)
    except KeyError:
        names = [s.study_name for s in optuna.get_all_study_summaries(storage)][:10]
        raise InputError(f"no study {shorten(name)} in {redacted(spec['url'] or spec['journal'])} "
                         f"(it holds: {', '.join(names) or 'none'})") from None
