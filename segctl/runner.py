"""Run one command inside the store: claim a run, call its function, record how it ended.

A command function is `run_<command>(config, run) -> summary`. Whatever happens inside
it, the run ends with a final status: completed, failed (with the error) or interrupted
(Ctrl-C or SIGTERM), and the files written so far stay readable.
"""

from __future__ import annotations

import signal
import sys
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from segctl.errors import SegctlError
from segctl.runs import Run, claim_run


class Interrupted(Exception):
    """Raised in the main thread on SIGTERM, so a terminated run ends as interrupted."""


@contextmanager
def _signals_as_interrupt(received: list[int]) -> Iterator[None]:
    """SIGINT and SIGTERM raise Interrupted and are remembered in `received`.

    Remembering matters: a signal that lands inside a compiled (numba) call can surface
    as a SystemError instead of the exception the handler raised.
    """

    def handler(signum: int, frame: object) -> None:
        received.append(signum)
        raise Interrupted(f"interrupted by {signal.Signals(signum).name}")

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def execute(
    command: str,
    config: BaseModel,
    function: Callable[[Any, Run], dict[str, Any]],
    root: Path,
    parents: list[str] | None = None,
    run: Run | None = None,
) -> tuple[Run, dict[str, Any]]:
    """Claim a run (or continue `run`), run `function(config, run)`, write summary and status."""
    seed = getattr(config, "seed", None)
    if run is None:
        run = claim_run(
            root, command, config.model_dump(mode="json"), sys.argv, seed, parents
        )
    else:
        run.update_info(status="running", finished=None, error=None, argv=sys.argv)
    received: list[int] = []
    try:
        with _signals_as_interrupt(received):
            summary = function(config, run)
    except BaseException as error:
        if received or isinstance(error, (KeyboardInterrupt, Interrupted)):
            reason = f"interrupted by {signal.Signals(received[0]).name}" if received else "interrupted by the user"
            run.finish("interrupted", error=reason)
            raise SegctlError(f"run {run.id} {reason}; its files so far are in {run.path}") from None
        if isinstance(error, SegctlError):
            run.finish("failed", error=str(error))
            raise
        if isinstance(error, OSError):  # disk full, read-only store: no traceback to write
            recorded = run.finish("failed", error=f"{type(error).__name__}: {error}")
            note = "" if recorded else " (its status could not be written either)"
            raise SegctlError(f"run {run.id} failed writing its files: {error.strerror or error}{note}") from None
        if not isinstance(error, Exception):  # SystemExit and the like
            run.finish("failed", error=f"{type(error).__name__}")
            raise
        # an unexpected failure: keep the traceback in the run, show one line
        try:
            (run.path / "error.txt").write_text(traceback.format_exc())
        except OSError:
            pass
        run.finish("failed", error=f"{type(error).__name__}: {error}")
        raise SegctlError(
            f"run {run.id} failed: {type(error).__name__}: {error} (traceback in {run.path / 'error.txt'})"
        ) from None
    try:
        run.write_summary(summary)
    except OSError as error:
        run.finish("failed", error=f"cannot write summary.json: {error}")
        raise SegctlError(f"run {run.id} failed writing summary.json: {error.strerror or error}") from None
    run.finish("completed")
    return run, summary
