"""Work on a pool of worker processes that stop with their command (`train-ac --seeds`, a sweep's hold-out).

Each worker is a spawned interpreter with a process group of its own, so a terminal's Ctrl-C reaches
it once, through the command: the command passes SIGINT or SIGTERM on to each worker exactly once
(a second signal inside a run's clean-up would garble it) and raises RunInterrupted once they have
ended. A worker that has had a signal takes no further work. A worker whose command was killed
outright interrupts its own work (segctl/parent_watch.py). A worker killed outright (the OOM killer)
fails the command with one line, not a BrokenProcessPool traceback.

The work itself installs the handlers that turn a signal into an interruption (runner.execute does);
between two pieces of work a signal only stops the worker taking more.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, NamedTuple

from segctl.errors import RunFailed, RunInterrupted
from segctl.parent_watch import watch_pool_worker
from segctl.threads import limited_threads

NOT_STARTED = "not started: the command was interrupted"

_stopping = threading.Event()
"""Set in a worker once a signal has reached it: it starts no further work."""
_idle = threading.Event()
"""Set in a worker while no work is in progress (what the parent watch waits for)."""


class PoolStops(NamedTuple):
    """What the command tells its user when the pool stops early (each says what to rerun)."""

    interrupted: str  # after "interrupted by SIGTERM: "
    worker_killed: str  # after "a worker process died abruptly (killed, or out of memory): "


def stop_taking_work() -> None:
    """In a worker: take no further work (its work was interrupted, and caught that itself)."""
    _stopping.set()


def _worker_started() -> None:
    """Each worker, once: a process group of its own, flag-only signal handlers between pieces of work,
    no progress bars (the command shows one), and a watch on its parent."""
    from segctl.progress import show_progress

    os.setpgrp()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: _stopping.set())
    show_progress(False)
    _idle.set()
    watch_pool_worker(_idle)


def _call(work: Callable[..., Any], arguments: tuple[Any, ...]) -> Any:
    """One piece of work in a worker; an interruption stops the worker taking more."""
    if _stopping.is_set():
        raise RunInterrupted(NOT_STARTED)
    _idle.clear()
    try:
        return work(*arguments)
    except KeyboardInterrupt:
        _stopping.set()
        raise RunInterrupted("interrupted") from None
    except RunInterrupted:
        _stopping.set()
        raise
    finally:
        _idle.set()


def run_on_workers(
    work: Callable[..., Any], arguments: Sequence[tuple[Any, ...]], workers: int, threads: int, stops: PoolStops,
    on_done: Callable[[int, Any], None] | None = None,
) -> list[Any]:
    """`work(*arguments[i])` for each i on `workers` spawned processes of `threads` threads each; the results
    in the order of `arguments`, `on_done(i, result)` as each ends. An error that `work` raises ends the
    command once the work in progress has ended (what has not started is dropped)."""
    from segctl.runner import interrupted_by

    with limited_threads(threads):  # the spawned interpreters read it before torch loads
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_worker_started)
    received: list[int] = []

    def stop(signum: int, frame: object) -> None:
        received.append(signum)
        if len(received) == 1:
            raise KeyboardInterrupt

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    results: dict[int, Any] = {}
    try:
        futures = {pool.submit(_call, work, item): index for index, item in enumerate(arguments)}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_EXCEPTION)
            for future in sorted(done, key=futures.__getitem__):
                results[futures[future]] = future.result()  # an error of the work: raised here
                if on_done is not None:
                    on_done(futures[future], results[futures[future]])
    except KeyboardInterrupt:
        signum = received[0] if received else signal.SIGINT
        for worker in multiprocessing.active_children():  # only this pool's workers: the command has no other
            os.kill(worker.pid, signum)
        pool.shutdown(wait=True, cancel_futures=True)  # each ends its work; a later signal is only remembered
        raise RunInterrupted(f"{interrupted_by(signum)}: {stops.interrupted}", interrupted_by(signum)) from None
    except BrokenProcessPool:  # a worker killed outright (the OOM killer, SIGKILL): the pool stops the others
        pool.shutdown(wait=True, cancel_futures=True)
        raise RunFailed(f"a worker process died abruptly (killed, or out of memory): {stops.worker_killed}") from None
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
    pool.shutdown(wait=True)
    return [results[index] for index in range(len(arguments))]
