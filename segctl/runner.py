"""Run one command inside the store: claim a run, call its function, record how it ended.

Every command has one programmatic entry, `segctl.commands.<command>.prepare(...) ->
Plan`: it reads and checks every input (config, data files, models, checkpoints) and
estimates the memory the run needs, before anything is written. The CLI, the tests and
any other caller then hand the plan to `execute`, which claims the run (or takes the
lock of the run to resume), calls `run_<command>(config, run) -> summary`, and ends it
with a final status: completed, failed (with the error) or interrupted (Ctrl-C or
SIGTERM), with the files written so far readable. Only the process holding a run's lock
changes it; the lock is released when `execute` returns, or by the kernel on any death.
"""

from __future__ import annotations

import os
import signal
import socket
import sys
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from segctl.errors import InputError, RunInterrupted, SegctlError, StoreError
from segctl.files import describe_os_error, write_text_atomic
from segctl.memory import Need, check_memory
from segctl.runs import Run, RunLock, claim_run, now_utc, resolve_run


@dataclass
class Context:
    """Where runs go and how much memory one may take (bytes)."""

    root: Path
    memory_budget: float


@dataclass
class Plan:
    """A command ready to run: every input loaded and checked, nothing written yet."""

    command: str
    config: BaseModel
    function: Callable[[Any, Run], dict[str, Any]]
    parents: list[str] = field(default_factory=list)
    needs: list[Need] = field(default_factory=list)
    resume: Run | None = None
    lock: RunLock | None = None  # a resume holds its run's lock from prepare on

    def release(self) -> None:
        if self.lock is not None:
            self.lock.release()


def open_for_resume(root: Path, reference: str, command: str) -> tuple[Run, RunLock, dict[str, Any]]:
    """The one resume rule: the run, its lock (exit 2 if a live process holds it) and its info.

    Taking the lock first means no other process can change the run while its
    checkpoint, config and metrics are loaded and checked. A run marked running whose
    lock is free was left by a process that died: it may be resumed.
    """
    run = resolve_run(root, reference, command)
    lock = RunLock(run.path).acquire(run.id)
    try:
        info = run.info()
    except BaseException:
        lock.release()
        raise
    return run, lock, info


@contextmanager
def opened_for_resume(root: Path, reference: str, command: str) -> Iterator[tuple[Run, RunLock, dict[str, Any]]]:
    """`open_for_resume` around the block that checks what a resume reads: if the block raises,
    the lock is released (nothing was changed); otherwise the plan's run keeps holding it."""
    run, lock, info = open_for_resume(root, reference, command)
    try:
        yield run, lock, info
    except BaseException:
        lock.release()
        raise


def refuse_completed(run: Run, info: dict[str, Any], extension: str | None = None) -> None:
    """A completed run is not resumed (`extension` says what would extend it, if anything)."""
    if info.get("status") == "completed":
        how = f"; {extension}" if extension else ""
        raise InputError(f"run {run.id} is completed: nothing to resume{how}")


class Interrupted(Exception):
    """Raised in the main thread on SIGTERM, so a terminated run ends as interrupted."""


def interrupted_by(signum: int) -> str:
    """How a run's end names the signal that stopped it."""
    return f"interrupted by {signal.Signals(signum).name}"


@contextmanager
def _signals_as_interrupt(received: list[int]) -> Iterator[None]:
    """SIGINT and SIGTERM raise Interrupted and are remembered in `received`.

    Remembering matters: a signal that lands inside a compiled (numba) call can surface
    as a SystemError instead of the exception the handler raised, and one that lands in
    a callback (llvmlite's cache, a finaliser) is swallowed there: Python would print it
    as "Exception ignored" and carry on. Those are silenced here, and `check_interrupt`
    (called by long loops) and the end of the run raise what was swallowed. Once a signal has
    landed, an object it left half-built (llvmlite's PassBuilder, interrupted mid-compile) can
    fail in its finaliser up to the process's end: that is one line, not a traceback, and the
    hook stays for the interrupted process's teardown.
    """

    def handler(signum: int, frame: object) -> None:
        received.append(signum)
        raise Interrupted(interrupted_by(signum))

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    previous_hook = sys.unraisablehook
    sys.unraisablehook = _interrupt_aware_hook(received, previous_hook)
    _PENDING.append(received)
    try:
        yield
    finally:
        _PENDING.remove(received)
        if not received:
            sys.unraisablehook = previous_hook
        for sig, old in previous.items():
            signal.signal(sig, old)


def _interrupt_aware_hook(received: list[int], previous_hook: Callable[[Any], None]) -> Callable[[Any], None]:
    """An unraisablehook: Interrupted is silent, a finaliser's error after a signal is one line, the rest as before."""

    def hook(unraisable: Any) -> None:
        error = unraisable.exc_value
        if isinstance(error, Interrupted):
            return
        if received:
            where = getattr(unraisable.object, "__qualname__", type(unraisable.object).__name__)
            print(f"note: ignored while stopping: {type(error).__name__} in {where}: {error}", file=sys.stderr)
            return
        previous_hook(unraisable)

    return hook


_PENDING: list[list[int]] = []


@contextmanager
def _signals_deferred(received: list[int]) -> Iterator[None]:
    """SIGINT and SIGTERM are only remembered in `received` while a run's status is being written
    (its claim, its end): a Ctrl-C there must not leave a run that says "running" for ever."""
    previous = {sig: signal.signal(sig, lambda signum, frame: received.append(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def check_interrupt() -> None:
    """Raise Interrupted if a signal arrived that a callback swallowed (call it in long loops)."""
    for received in _PENDING:
        if received:
            raise Interrupted(interrupted_by(received[0]))


def execute(plan: Plan, context: Context) -> tuple[Run, dict[str, Any]]:
    """Check the plan's memory, claim its run (or continue the resumed one), run it, record the end."""
    received: list[int] = []
    try:
        check_memory(plan.needs, context.memory_budget)
        with _signals_deferred(received):
            run, lock = _start(plan, context)
    except BaseException:
        plan.release()
        raise
    try:
        if received:  # a signal while the run was being claimed: it ends before it starts
            reason = interrupted_by(received[0])
            run.finish("interrupted", error=reason)
            raise RunInterrupted(f"run {run.id} {reason}; its files so far are in {run.path}")
        return _run(plan, run)
    finally:
        lock.release()


def _start(plan: Plan, context: Context) -> tuple[Run, RunLock]:
    config = plan.config.model_dump(mode="json")
    if plan.resume is None:
        return claim_run(context.root, plan.command, config, sys.argv, getattr(plan.config, "seed", None), plan.parents)
    run, lock = plan.resume, plan.lock
    assert lock is not None, "a resume plan holds its run's lock"
    try:
        lock.announce()
        if config != run.config():  # an extension (a larger `trials`): the run's config says so from now on
            run.write_config(config)
        run.update_info(status="running", finished=None, error=None, argv=sys.argv, pid=os.getpid(),
                        host=socket.gethostname(), resumed=now_utc())
    except OSError as error:
        raise SegctlError(f"cannot resume run {run.id}: {describe_os_error(error)}") from None
    return run, lock


def _run(plan: Plan, run: Run) -> tuple[Run, dict[str, Any]]:
    config, function = plan.config, plan.function
    received: list[int] = []
    try:
        with _signals_as_interrupt(received):
            summary = function(config, run)
            check_interrupt()  # a signal swallowed on the way is still an interruption
    except BaseException as error:
        if received or isinstance(error, (KeyboardInterrupt, Interrupted, RunInterrupted)):
            reason = interrupted_by(received[0]) if received else "interrupted by the user"
            told = reason
            if isinstance(error, RunInterrupted):  # from the work (a pool that took the signal): it says how
                reason, told = error.reason or reason, str(error)
            run.finish("interrupted", error=reason)
            raise RunInterrupted(f"run {run.id} {told}; its files so far are in {run.path}", reason) from None
        if isinstance(error, SegctlError):
            run.finish("failed", error=str(error))
            raise
        if isinstance(error, OSError):  # disk full, read-only store: no traceback to write
            reason = describe_os_error(error)
            recorded = run.finish("failed", error=f"{type(error).__name__}: {reason}")
            note = "" if recorded else " (its status could not be written either)"
            raise StoreError(f"run {run.id} failed writing its files: {reason}{note}") from None
        if not isinstance(error, Exception):  # SystemExit and the like
            run.finish("failed", error=f"{type(error).__name__}")
            raise
        # an unexpected failure: keep the traceback in the run, show one line
        try:
            write_text_atomic(run.path / "error.txt", traceback.format_exc())
        except OSError:
            pass
        run.finish("failed", error=f"{type(error).__name__}: {error}")
        raise SegctlError(
            f"run {run.id} failed: {type(error).__name__}: {error} (traceback in {run.path / 'error.txt'})"
        ) from None
    late: list[int] = []
    with _signals_deferred(late):  # the work is done: record it whole, then let a late signal stop the caller
        try:
            run.write_summary(summary)
        except (OSError, ValueError, TypeError) as error:  # a full disk, or a non-finite figure
            reason = describe_os_error(error) if isinstance(error, OSError) else str(error)
            run.finish("failed", error=f"cannot write summary.json: {reason}")
            kind = StoreError if isinstance(error, OSError) else SegctlError
            raise kind(f"run {run.id} failed writing summary.json: {reason}") from None
        run.finish("completed")
    if late:
        raise RunInterrupted(f"{interrupted_by(late[0])} as run {run.id} completed; "
                             f"it is complete in {run.path}")
    return run, summary
